"""Kitchen layouts: a floor plan drawn in text on the 0.25 m grid, plus where each item stands.

Legend of the plan (top row = north): ``#`` wall, ``.`` floor, ``F`` fridge, ``T`` table,
``C`` countertop, ``S`` sink, ``O`` stove, ``H`` shelf. Items (pickable objects and the plate)
are given as ``(column, row)`` of the picture and must stand on a furniture cell that has a top
(table, countertop, sink, stove or shelf). Grid cells are ``(x, y)`` with ``x`` = column and
``y`` counted from the bottom row, so heading 1 (+y) is "up" in the picture.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Mapping

from icl_instruction_node.core.catalogue import PICKABLE, RECEPTACLES

from icl_sim_node.core.objects import FURNITURE, ITEM_SURFACES

Cell = tuple[int, int]
#: A block of cells ``(x0, y0, x1, y1)``, both ends included.
Rect = tuple[int, int, int, int]

LEGEND: dict[str, str] = {"F": "fridge", "T": "table", "C": "countertop", "S": "sink", "O": "stove", "H": "shelf"}
WALL, FLOOR = "#", "."
#: Unit step per heading 0..3: east (+x), north (+y), west (-x), south (-y).
HEADING_STEPS: tuple[Cell, ...] = ((1, 0), (0, 1), (-1, 0), (0, -1))


def rectangles(cells: set[Cell]) -> tuple[Rect, ...]:
    """Cover ``cells`` with few rectangles: runs along x, merged with equal runs in the next rows."""
    runs: list[Rect] = []
    for y in sorted({c[1] for c in cells}):
        xs = sorted(c[0] for c in cells if c[1] == y)
        start = previous = xs[0]
        for x in xs[1:]:
            if x != previous + 1:
                runs.append((start, y, previous, y))
                start = x
            previous = x
        runs.append((start, y, previous, y))
    merged: list[Rect] = []
    for x0, y, x1, _ in runs:
        above = next((r for r in merged if r[0] == x0 and r[2] == x1 and r[3] == y - 1), None)
        if above is None:
            merged.append((x0, y, x1, y))
        else:
            merged[merged.index(above)] = (x0, above[1], x1, y)
    return tuple(merged)


@dataclass(frozen=True)
class Layout:
    """One kitchen: its floor plan and the cell of every item, as drawn in the plan."""

    name: str
    plan: tuple[str, ...]
    items: Mapping[str, Cell] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", MappingProxyType(dict(self.items)))
        widths = {len(row) for row in self.plan}
        if len(widths) != 1:
            raise ValueError(f"layout {self.name!r}: rows of unequal width {sorted(widths)}")
        allowed = set(LEGEND) | {WALL, FLOOR}
        for row in self.plan:
            bad = set(row) - allowed
            if bad:
                raise ValueError(f"layout {self.name!r}: unknown plan symbol(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        for item, (column, row) in self.items.items():
            if item not in PICKABLE + ("plate",):
                raise ValueError(f"layout {self.name!r}: unknown item {item!r}; supported: {', '.join(PICKABLE + ('plate',))}")
            under = LEGEND.get(self.plan[row][column], self.plan[row][column])
            if under not in ITEM_SURFACES:
                raise ValueError(
                    f"layout {self.name!r}: item {item!r} at ({column}, {row}) stands on {under!r}; "
                    f"allowed: {', '.join(ITEM_SURFACES)}"
                )
        if len(set(self.items.values())) != len(self.items):
            raise ValueError(f"layout {self.name!r}: two items share a cell")
        if "fridge" in self.furniture and len(self.furniture["fridge"]) != 1:
            raise ValueError(f"layout {self.name!r}: the fridge must be one rectangle")

    @property
    def width(self) -> int:
        """Number of grid columns (x)."""
        return len(self.plan[0])

    @property
    def height(self) -> int:
        """Number of grid rows (y)."""
        return len(self.plan)

    def symbol(self, cell: Cell) -> str:
        """The plan symbol at grid cell ``(x, y)`` (outside the plan counts as wall)."""
        x, y = cell
        if not (0 <= x < self.width and 0 <= y < self.height):
            return WALL
        return self.plan[self.height - 1 - y][x]

    def to_cell(self, column: int, row: int) -> Cell:
        """Grid cell of a ``(column, row)`` position in the drawn plan."""
        return column, self.height - 1 - row

    @cached_property
    def free_cells(self) -> tuple[Cell, ...]:
        """Floor cells, sorted by (x, y)."""
        return tuple(sorted((x, y) for x in range(self.width) for y in range(self.height) if self.symbol((x, y)) == FLOOR))

    @cached_property
    def furniture(self) -> dict[str, tuple[Rect, ...]]:
        """Footprint rectangles of each furniture piece present."""
        cells: dict[str, set[Cell]] = {}
        for x in range(self.width):
            for y in range(self.height):
                name = LEGEND.get(self.symbol((x, y)))
                if name is not None:
                    cells.setdefault(name, set()).add((x, y))
        return {name: rectangles(cells[name]) for name in FURNITURE if name in cells}

    @cached_property
    def walls(self) -> tuple[Rect, ...]:
        """Rectangles covering the wall cells."""
        return rectangles({(x, y) for x in range(self.width) for y in range(self.height) if self.symbol((x, y)) == WALL})

    @cached_property
    def item_cells(self) -> dict[str, Cell]:
        """Grid cell of each item."""
        return {item: self.to_cell(*position) for item, position in self.items.items()}

    @cached_property
    def objects(self) -> tuple[str, ...]:
        """Catalogue objects present in this layout, in catalogue order."""
        present = set(self.furniture) | set(self.items)
        return tuple(name for name in PICKABLE + RECEPTACLES if name in present)

    def furniture_at(self, cell: Cell) -> str | None:
        """The furniture piece covering ``cell``, or None."""
        return LEGEND.get(self.symbol(cell))

    @cached_property
    def fridge_facing(self) -> int:
        """Heading the fridge's open front looks along: the side with most free floor next to it,
        ties broken towards the middle of the room."""
        (x0, y0, x1, y1), = self.furniture["fridge"]
        centre = ((x0 + x1) / 2, (y0 + y1) / 2)
        middle = ((self.width - 1) / 2, (self.height - 1) / 2)
        sides = {
            0: [(x1 + 1, y) for y in range(y0, y1 + 1)],
            1: [(x, y1 + 1) for x in range(x0, x1 + 1)],
            2: [(x0 - 1, y) for y in range(y0, y1 + 1)],
            3: [(x, y0 - 1) for x in range(x0, x1 + 1)],
        }

        def score(heading: int) -> tuple[int, float]:
            free = sum(self.symbol(cell) == FLOOR for cell in sides[heading])
            dx, dy = HEADING_STEPS[heading]
            return free, dx * (middle[0] - centre[0]) + dy * (middle[1] - centre[1])

        return max(sides, key=score)

    def place_cell(self, receptacle: str) -> Cell:
        """The cell where objects placed on ``receptacle`` go: the plate's own cell, otherwise the
        first cell of its footprint (by y, then x) that holds no item."""
        if receptacle == "plate":
            return self.item_cells["plate"]
        cells = [(x, y) for x0, y0, x1, y1 in self.furniture[receptacle] for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]
        taken = set(self.item_cells.values())
        free = sorted((c for c in cells if c not in taken), key=lambda c: (c[1], c[0]))
        return free[0] if free else sorted(cells, key=lambda c: (c[1], c[0]))[0]


def _kitchen(name: str, plan: str, items: dict[str, Cell]) -> Layout:
    return Layout(name, tuple(plan.split()), items)


#: The paper's kitchen: bowl on the countertop, bread on the table, vase on the shelf, a fridge.
KITCHEN = _kitchen(
    "kitchen",
    """
    ##################
    #CCCSSCCOOCCCCCFF#
    #..............FF#
    #................#
    #H...............#
    #H...............#
    #H......TTTT.....#
    #H......TTTT.....#
    #H...............#
    #................#
    #................#
    #................#
    #................#
    #................#
    #................#
    #................#
    #................#
    ##################
    """,
    {"bowl": (2, 1), "ladle": (11, 1), "kettle": (8, 1), "vase": (1, 6), "bread": (8, 7), "potato": (9, 7),
     "cup": (10, 7), "apple": (8, 6), "mug": (10, 6), "plate": (11, 6)},
)
#: Fridge and counters along the north wall, a square table mid-room, a shelf and a south counter.
GALLEY = _kitchen(
    "galley",
    """
    ##################
    #FFCCCCCSSCCOOCCC#
    #FF..............#
    #................#
    #................#
    #......TTT.......#
    #......TTT.......#
    #......TTT.......#
    #................#
    #................#
    #................#
    #................#
    #HHHH............#
    #................#
    #................#
    #................#
    #CCCCCCCC........#
    ##################
    """,
    {"kettle": (12, 1), "ladle": (9, 1), "bread": (7, 5), "apple": (8, 5), "cup": (9, 6), "potato": (7, 7),
     "plate": (9, 7), "vase": (2, 12), "mug": (4, 12), "bowl": (3, 16)},
)
#: A kitchen island in the middle, the fridge on the west wall, the table in the south-east.
ISLAND = _kitchen(
    "island",
    """
    ##################
    #HHH....CCOOCSSCC#
    #................#
    #................#
    #................#
    #FF..............#
    #FF....CCCC......#
    #......CCCC......#
    #................#
    #................#
    #...........TTT..#
    #...........TTT..#
    #................#
    #................#
    #................#
    #................#
    #................#
    ##################
    """,
    {"vase": (2, 1), "kettle": (11, 1), "bowl": (8, 6), "ladle": (10, 7), "mug": (9, 6), "bread": (12, 10),
     "apple": (13, 10), "potato": (14, 11), "cup": (12, 11), "plate": (14, 10)},
)
#: A small room for quick training tests: bread, bowl, vase, apple, every receptacle.
TINY = _kitchen(
    "tiny",
    """
    #########
    #CCSO.FF#
    #.....FF#
    #.......#
    #H......#
    #H..TTT.#
    #.......#
    #.......#
    #########
    """,
    {"bowl": (1, 1), "vase": (1, 4), "bread": (4, 5), "apple": (2, 1), "plate": (5, 5)},
)

#: Every layout by name.
LAYOUTS: dict[str, Layout] = {layout.name: layout for layout in (KITCHEN, GALLEY, ISLAND, TINY)}
#: The full kitchens (every catalogue object present), the ones chosen by seed.
KITCHEN_LAYOUTS: tuple[str, ...] = ("kitchen", "galley", "island")


def get_layout(name_or_seed: str | int) -> Layout:
    """The layout called ``name_or_seed``, or for an int the full kitchen ``seed % 3``."""
    if isinstance(name_or_seed, bool) or not isinstance(name_or_seed, (str, int)):
        raise ValueError(f"layout must be a name or an int seed, got {name_or_seed!r}; known: {', '.join(LAYOUTS)}")
    if isinstance(name_or_seed, int):
        return LAYOUTS[KITCHEN_LAYOUTS[name_or_seed % len(KITCHEN_LAYOUTS)]]
    if name_or_seed not in LAYOUTS:
        raise ValueError(f"unknown layout {name_or_seed!r}; known: {', '.join(LAYOUTS)}")
    return LAYOUTS[name_or_seed]
