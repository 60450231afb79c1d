"""The names of every object the kitchen world has, and what can be done with each.

This is the one list the parser checks instructions against and the world builds its scene
from (the world owns appearance and placement, keyed by these names).
"""
from __future__ import annotations

#: Objects the robot can pick up (the paper's 9 objects: bowl, bread, vase, ... ).
PICKABLE: tuple[str, ...] = ("bowl", "bread", "vase", "apple", "potato", "ladle", "mug", "cup", "kettle")
#: Objects something can be placed in or on.
RECEPTACLES: tuple[str, ...] = ("fridge", "table", "countertop", "sink", "shelf", "stove", "plate")
#: Every object; any of them can be a find or go-to target.
ALL_OBJECTS: tuple[str, ...] = PICKABLE + RECEPTACLES
#: Receptacles things go *inside*; all others take "on".
INSIDE_RECEPTACLES: frozenset[str] = frozenset({"fridge"})
#: The paper's 3-object experiment.
PAPER_OBJECTS: tuple[str, ...] = ("bowl", "bread", "vase")


def place_relation(receptacle: str) -> str:
    """Return ``"in"`` or ``"on"``: how an object is placed on ``receptacle``."""
    if receptacle not in RECEPTACLES:
        raise ValueError(f"unknown receptacle {receptacle!r}; supported: {', '.join(RECEPTACLES)}")
    return "in" if receptacle in INSIDE_RECEPTACLES else "on"
