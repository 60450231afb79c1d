"""Kitchen layouts: a floor plan drawn in text on the 0.25 m grid, plus where each item stands.

Legend of the plan (top row = north): ``#`` wall, ``.`` floor, ``F`` fridge, ``T`` table,
``C`` countertop, ``S`` sink, ``O`` stove, ``H`` shelf, ``K`` cabinet. Items (pickable objects
and the item receptacles: plate, cutting board, fruit bowl, coffee machine) are given as
``(column, row)`` of the picture and must stand on a furniture cell that has a top (table,
countertop, sink, stove or shelf); a pickable object may instead start inside or on a receptacle
(``item_containers``: the apple in the fruit bowl, the milk carton in the fridge). Grid cells are
``(x, y)`` with ``x`` = column and ``y`` counted from the bottom row, so heading 1 (+y) is "up"
in the picture.
"""
from __future__ import annotations

import collections
import functools
import re
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Mapping, Sequence

from icl_instruction_node.core.catalogue import HOLDS_ONLY, PICKABLE, RECEPTACLES, can_hold

from icl_sim_node.core.objects import FURNITURE, ITEM_RECEPTACLES, ITEM_SURFACES, ITEMS

Cell = tuple[int, int]
#: A block of cells ``(x0, y0, x1, y1)``, both ends included.
Rect = tuple[int, int, int, int]

LEGEND: dict[str, str] = {
    "F": "fridge", "T": "table", "C": "countertop", "S": "sink", "O": "stove", "H": "shelf", "K": "cabinet",
}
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
    """One kitchen: its floor plan, the cell of every item that stands on its own, as drawn in the
    plan, and the receptacle each other item starts inside or on (``item_containers``)."""

    name: str
    plan: tuple[str, ...]
    items: Mapping[str, Cell] = field(default_factory=dict)
    item_containers: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", MappingProxyType(dict(self.items)))
        object.__setattr__(self, "item_containers", MappingProxyType(dict(self.item_containers)))
        widths = {len(row) for row in self.plan}
        if len(widths) != 1:
            raise ValueError(f"layout {self.name!r}: rows of unequal width {sorted(widths)}")
        allowed = set(LEGEND) | {WALL, FLOOR}
        for row in self.plan:
            bad = set(row) - allowed
            if bad:
                raise ValueError(f"layout {self.name!r}: unknown plan symbol(s) {sorted(bad)}; allowed: {sorted(allowed)}")
        for item, (column, row) in self.items.items():
            if item not in ITEMS:
                raise ValueError(f"layout {self.name!r}: unknown item {item!r}; supported: {', '.join(ITEMS)}")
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
        for item, container in self.item_containers.items():
            self._check_container(item, container)

    def _check_container(self, item: str, container: str) -> None:
        """A ValueError unless pickable ``item`` (with no cell of its own) can start in ``container``,
        a receptacle of this layout that holds such things."""
        where = f"layout {self.name!r}: item {item!r}"
        if item not in PICKABLE:
            raise ValueError(f"{where} cannot start inside another object: it is not pickable; "
                             f"pickable: {', '.join(PICKABLE)}")
        if item in self.items:
            raise ValueError(f"{where} both stands at {self.items[item]} and starts in the {container}")
        if container not in RECEPTACLES:
            raise ValueError(f"{where} cannot start in {container!r}: not a receptacle; receptacles: {', '.join(RECEPTACLES)}")
        if container not in self.furniture and container not in self.items:
            raise ValueError(f"{where} starts in the {container}, which the layout does not have")
        if not can_hold(container, item):
            raise ValueError(f"{where} cannot start in the {container}; it holds {', '.join(HOLDS_ONLY[container])}")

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
    def _own_cells(self) -> dict[str, Cell]:
        """Grid cell of each item that stands on its own."""
        return {item: self.to_cell(*position) for item, position in self.items.items()}

    @cached_property
    def item_cells(self) -> dict[str, Cell]:
        """Grid cell of each item: its own, or for one that starts in a receptacle the receptacle's
        (an item receptacle's cell, a furniture piece's place cell)."""
        contained = {item: self._own_cells.get(container) or self.place_cell(container)
                     for item, container in self.item_containers.items()}
        return {**self._own_cells, **contained}

    @cached_property
    def objects(self) -> tuple[str, ...]:
        """Catalogue objects present in this layout, in catalogue order."""
        present = set(self.furniture) | set(self.items) | set(self.item_containers)
        return tuple(name for name in PICKABLE + RECEPTACLES if name in present)

    def furniture_at(self, cell: Cell) -> str | None:
        """The furniture piece covering ``cell``, or None."""
        return LEGEND.get(self.symbol(cell))

    def facing(self, rect: Rect) -> int:
        """Heading the front of the block ``rect`` looks along (an openable's open side, the coffee
        machine's spout): the side with most free floor next to it, ties broken towards the middle
        of the room."""
        x0, y0, x1, y1 = rect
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

    def item_facing(self, item: str) -> int:
        """Heading the front of an item that stands on its own looks along (:meth:`facing` of its cell)."""
        x, y = self._own_cells[item]
        return self.facing((x, y, x, y))

    def place_cell(self, receptacle: str) -> Cell:
        """The cell where objects placed on ``receptacle`` go: an item receptacle's own cell,
        otherwise the first cell of its footprint (by y, then x) that no item stands on."""
        if receptacle in ITEM_RECEPTACLES:
            return self._own_cells[receptacle]
        cells = [(x, y) for x0, y0, x1, y1 in self.furniture[receptacle] for y in range(y0, y1 + 1) for x in range(x0, x1 + 1)]
        taken = set(self._own_cells.values())
        free = sorted((c for c in cells if c not in taken), key=lambda c: (c[1], c[0]))
        return free[0] if free else sorted(cells, key=lambda c: (c[1], c[0]))[0]


#: Where the items of the full kitchens start that have no cell of their own.
FULL_KITCHEN_CONTAINERS: dict[str, str] = {"apple": "fruit bowl", "milk carton": "fridge"}


def _kitchen(name: str, plan: str, items: dict[str, Cell], item_containers: dict[str, str] | None = None) -> Layout:
    return Layout(name, tuple(plan.split()), items, item_containers or {})


#: The paper's kitchen: bowl on the countertop, bread on the table, vase on the shelf, a fridge;
#: and Table I's objects: a cabinet in the counter run, the pot on the stove, the coffee machine
#: and the cutting board on the countertop, the fruit bowl (with the apple) on the table, the
#: cereal box on the shelf and the milk carton in the fridge.
KITCHEN = _kitchen(
    "kitchen",
    """
    ##################
    #CCCSSKKOOOCCCCFF#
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
     "cup": (10, 7), "fruit bowl": (8, 6), "mug": (10, 6), "plate": (11, 6), "pot": (9, 1), "cutting board": (3, 1),
     "coffee machine": (13, 1), "cereal box": (1, 4)},
    FULL_KITCHEN_CONTAINERS,
)
#: Fridge, cabinet and counters along the north wall, a square table mid-room, a shelf and a south counter.
GALLEY = _kitchen(
    "galley",
    """
    ##################
    #FFCKKCCSSCCOOOCC#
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
    {"kettle": (12, 1), "ladle": (9, 1), "bread": (7, 5), "fruit bowl": (8, 5), "cup": (9, 6), "potato": (7, 7),
     "plate": (9, 7), "vase": (2, 12), "mug": (4, 12), "bowl": (3, 16), "pot": (13, 1), "coffee machine": (11, 1),
     "cutting board": (6, 16), "cereal box": (3, 12)},
    FULL_KITCHEN_CONTAINERS,
)
#: A kitchen island in the middle, the fridge on the west wall, the table in the south-east.
ISLAND = _kitchen(
    "island",
    """
    ##################
    #HHH....CCOOOSSKK#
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
     "fruit bowl": (13, 10), "potato": (14, 11), "cup": (12, 11), "plate": (14, 10), "pot": (10, 1),
     "coffee machine": (9, 1), "cutting board": (7, 7), "cereal box": (3, 1)},
    FULL_KITCHEN_CONTAINERS,
)
#: A small room for quick training tests: bread, bowl, vase, apple and the paper's receptacles.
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

#: Every drawn layout by name.
LAYOUTS: dict[str, Layout] = {layout.name: layout for layout in (KITCHEN, GALLEY, ISLAND, TINY)}
#: The full kitchens (every catalogue object present), the ones chosen by seed.
KITCHEN_LAYOUTS: tuple[str, ...] = ("kitchen", "galley", "island")

#: A generated kitchen is called ``gen:SEED`` (:mod:`icl_sim_node.core.layout_gen`); in a list of
#: layouts ``gen:A-B`` stands for ``gen:A`` .. ``gen:B``, both included.
GEN_PREFIX = "gen:"
#: Largest seed of a generated kitchen (seeds are ints in 0..MAX_GEN_SEED, written without
#: leading zeros, so that each kitchen has one name).
MAX_GEN_SEED = 2**31 - 1
#: Most seeds one ``gen:A-B`` range may name.
MAX_GEN_RANGE = 1000
#: Seeds to train on and seeds held out for evaluation: disjoint, and fixed for good.
GEN_TRAIN_SEEDS = range(0, 1000)
GEN_HELDOUT_SEEDS = range(1000, 2000)
_KNOWN = f"{', '.join(LAYOUTS)} or gen:SEED (SEED an int in 0..{MAX_GEN_SEED})"


def _gen_seed(text: str, name: str) -> int:
    """The seed ``text`` of the layout (or range) ``name``, else a ValueError naming both."""
    if not text:
        raise ValueError(f"layout {name!r} has no seed; write gen:SEED, SEED an int in 0..{MAX_GEN_SEED}")
    if not re.fullmatch(r"0|[1-9][0-9]*", text) or int(text) > MAX_GEN_SEED:
        raise ValueError(f"layout {name!r}: seed {text!r} is not allowed; allowed: an int in 0..{MAX_GEN_SEED} "
                         "without leading zeros")
    return int(text)


@functools.lru_cache(maxsize=4096)
def _generated(seed: int) -> Layout:
    from icl_sim_node.core.layout_gen import generate  # it builds on this module

    return generate(seed)


def get_layout(name_or_seed: str | int) -> Layout:
    """The layout called ``name_or_seed`` (a drawn one, or ``gen:SEED`` generated), or for an int
    the full kitchen ``seed % 3``."""
    if isinstance(name_or_seed, bool) or not isinstance(name_or_seed, (str, int)):
        raise ValueError(f"layout must be a name or an int seed, got {name_or_seed!r}; known: {_KNOWN}")
    if isinstance(name_or_seed, int):
        return LAYOUTS[KITCHEN_LAYOUTS[name_or_seed % len(KITCHEN_LAYOUTS)]]
    if name_or_seed.startswith(GEN_PREFIX):
        seed = name_or_seed[len(GEN_PREFIX):]
        if "-" in seed.lstrip("-"):
            raise ValueError(f"layout {name_or_seed!r} is a range; one layout is gen:SEED (ranges gen:A-B are "
                             "taken where a list of layouts is)")
        return _generated(_gen_seed(seed, name_or_seed))
    if name_or_seed not in LAYOUTS:
        raise ValueError(f"unknown layout {name_or_seed!r}; known: {_KNOWN}")
    return LAYOUTS[name_or_seed]


def _expand(name: str) -> list[str]:
    """One list entry: a layout name, or the names of the range ``gen:A-B``."""
    if not name.startswith(GEN_PREFIX):
        return [get_layout(name).name]
    seeds = name[len(GEN_PREFIX):]
    if "-" not in seeds.lstrip("-"):
        return [f"{GEN_PREFIX}{_gen_seed(seeds, name)}"]
    dash = seeds.index("-", 1)  # a leading "-" belongs to the first seed (and is refused there)
    first, last = _gen_seed(seeds[:dash], name), _gen_seed(seeds[dash + 1:], name)
    if first > last:
        raise ValueError(f"layout range {name!r} is reversed ({first} > {last}); write gen:{last}-{first}")
    if last - first + 1 > MAX_GEN_RANGE:
        raise ValueError(f"layout range {name!r} names {last - first + 1} seeds; at most {MAX_GEN_RANGE}")
    return [f"{GEN_PREFIX}{seed}" for seed in range(first, last + 1)]


def parse_layouts(spec: str | Sequence[str]) -> tuple[str, ...]:
    """The layout names of a list: comma-separated entries (in one string or several), each a
    layout name, ``gen:SEED`` or ``gen:A-B`` (A..B, both included, at most MAX_GEN_RANGE seeds).

    ``parse_layouts("kitchen,gen:0-2") == ("kitchen", "gen:0", "gen:1", "gen:2")``. Names are
    checked, not built (``get_layout`` builds them). An empty entry, a bad seed, a reversed or
    too long range, or a layout named twice is a ``ValueError`` naming it.
    """
    entries = [spec] if isinstance(spec, str) else list(spec)
    names: list[str] = []
    for entry in entries:
        if not isinstance(entry, str):
            raise ValueError(f"layout list entries must be strings, got {entry!r}")
        for name in entry.split(","):
            if not name.strip():
                raise ValueError(f"empty layout name in {entry!r}; known: {_KNOWN}")
            names += _expand(name.strip())
    if not names:
        raise ValueError(f"no layouts given; known: {_KNOWN}")
    twice = sorted(name for name, count in collections.Counter(names).items() if count > 1)
    if twice:
        raise ValueError(f"layout(s) {', '.join(twice)} given more than once")
    return tuple(names)
