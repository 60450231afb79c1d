"""The names of every object the kitchen world has, and what can be done with each.

This is the one list the parser checks instructions against and the world builds its scene
from (the world owns appearance and placement, keyed by these names). The paper's 9 objects and
7 receptacles come first, in their original order, so that their segmentation ids (catalogue
order) are those of every model trained before the Table I objects were added.
"""
from __future__ import annotations

#: The paper's 9 pickable objects (the objects experiment, Figs. 8-9).
PAPER_PICKABLE: tuple[str, ...] = ("bowl", "bread", "vase", "apple", "potato", "ladle", "mug", "cup", "kettle")
#: Receptacles of the paper's kitchen.
PAPER_RECEPTACLES: tuple[str, ...] = ("fridge", "table", "countertop", "sink", "shelf", "stove", "plate")
#: Objects Table I adds that the robot can pick up.
TABLE1_PICKABLE: tuple[str, ...] = ("pot", "milk carton", "cereal box")
#: Receptacles Table I adds.
TABLE1_RECEPTACLES: tuple[str, ...] = ("cabinet", "cutting board", "fruit bowl", "coffee machine")

#: Objects the robot can pick up.
PICKABLE: tuple[str, ...] = PAPER_PICKABLE + TABLE1_PICKABLE
#: Objects something can be placed in, on or under.
RECEPTACLES: tuple[str, ...] = PAPER_RECEPTACLES + TABLE1_RECEPTACLES
#: Every object; any of them can be a find or go-to target. Segmentation ids follow this order.
ALL_OBJECTS: tuple[str, ...] = PAPER_PICKABLE + PAPER_RECEPTACLES + TABLE1_PICKABLE + TABLE1_RECEPTACLES
#: Receptacles things go *inside*; the coffee machine takes "under"; all others take "on".
INSIDE_RECEPTACLES: frozenset[str] = frozenset({"fridge", "cabinet", "fruit bowl"})
UNDER_RECEPTACLES: frozenset[str] = frozenset({"coffee machine"})
#: The paper's 3-object experiment.
PAPER_OBJECTS: tuple[str, ...] = ("bowl", "bread", "vase")

# --- object states (in the spirit of AI2-THOR's) -------------------------------------------
#: Things with a door: open / closed. What is inside a closed one cannot be seen or reached.
OPENABLE: tuple[str, ...] = ("fridge", "cabinet")
#: Things that switch on and off.
TOGGLEABLE: tuple[str, ...] = ("stove", "sink", "coffee machine")
#: Containers filled with water at a running sink.
FILLABLE: tuple[str, ...] = ("cup", "mug", "pot")
#: Containers that never run out, and what they pour.
#: What the running sink gives: a filled fillable holds it.
WATER = "water"
SOURCES: dict[str, str] = {"kettle": WATER, "cereal box": "cereal", "milk carton": "milk"}
#: What a pour can come from: the sources and the fillable containers (water).
POUR_SOURCES: tuple[str, ...] = (*SOURCES, *FILLABLE)
#: What can be poured.
SUBSTANCES: tuple[str, ...] = (WATER, "cereal", "milk")
#: Where a pour can go: the fillable containers and the bowl.
POUR_TARGETS: tuple[str, ...] = FILLABLE + ("bowl",)
#: Objects washed clean at a running sink.
WASHABLE: tuple[str, ...] = ("apple", "potato", "bowl", "mug", "cup", "ladle", "pot")
#: The toggleable that fills and washes.
WATER_TAP = "sink"
#: Receptacles too small for most things: all they may hold (any pickable object fits the others).
HOLDS_ONLY: dict[str, tuple[str, ...]] = {"fruit bowl": ("apple", "potato"), "coffee machine": ("cup", "mug")}


def can_hold(receptacle: str, item: str) -> bool:
    """Whether ``item`` may be placed in, on or under ``receptacle`` (:data:`HOLDS_ONLY`)."""
    return item in HOLDS_ONLY.get(receptacle, (item,))


def place_relation(receptacle: str) -> str:
    """Return ``"in"``, ``"on"`` or ``"under"``: how an object is placed on ``receptacle``."""
    if receptacle not in RECEPTACLES:
        raise ValueError(f"unknown receptacle {receptacle!r}; supported: {', '.join(RECEPTACLES)}")
    if receptacle in INSIDE_RECEPTACLES:
        return "in"
    return "under" if receptacle in UNDER_RECEPTACLES else "on"


def pour_substance(source: str) -> str:
    """What pouring from ``source`` pours: a source's own substance, water from a fillable."""
    if source in SOURCES:
        return SOURCES[source]
    if source in FILLABLE:
        return WATER
    raise ValueError(f"nothing pours from {source!r}; sources: {', '.join(POUR_SOURCES)}")


def default_source(substance: str) -> str:
    """The source a pour of ``substance`` comes from when nothing holding it is in hand."""
    for source, poured in SOURCES.items():
        if poured == substance:
            return source
    raise ValueError(f"unknown substance {substance!r}; supported: {', '.join(SUBSTANCES)}")
