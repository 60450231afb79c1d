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

from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Mapping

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
