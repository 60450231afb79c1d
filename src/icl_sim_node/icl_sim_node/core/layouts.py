"""The kitchen layouts by name: the drawn ones (``kitchen``, ``galley``, ``island``, ``tiny``), the
generated ``gen:SEED`` ones (:mod:`icl_sim_node.core.layout_gen`), and lists of them.

A layout is a :class:`~icl_sim_node.core.layout_grid.Layout`: a floor plan drawn in text on the
0.25 m grid, plus where each item stands.
"""
from __future__ import annotations

import collections
import functools
import re
from typing import Sequence

from icl_sim_node.core.layout_gen import generate
from icl_sim_node.core.layout_grid import FULL_KITCHEN_CONTAINERS, Cell, Layout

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
