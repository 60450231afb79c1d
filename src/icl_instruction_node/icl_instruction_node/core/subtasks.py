"""Subtasks as objects, one class per verb (in the style of BabyAI's verifiers).

Each class owns its verb's rules: what it accepts (checked by the constructor), when a world
state satisfies it (:meth:`Subtask.verify`), its canonical clause (:meth:`Subtask.surface`),
the action ids it needs beyond motion (:attr:`Subtask.actions`), object substitution
(:meth:`Subtask.retarget`) and its JSON form ``{"verb", "object", "receptacle", "relation"}``
(DESIGN.md). A class registers itself under its ``verb`` in :data:`SUBTASK_TYPES`, which
:meth:`Subtask.from_dict` reads, so adding a verb = one class here + its words in the parser.

Action ids are DESIGN.md's, named by the sim's ``icl_sim_node.core.world.Action`` (this package
sits below the sim and does not import it): 0 forward, 1 left, 2 right, 3 pick up, 4 place.
"""
from __future__ import annotations

import dataclasses
import reprlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from icl_common.core.log_text import clip
from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE, RECEPTACLES, place_relation

#: DESIGN.md's motion ids (forward, left, right): every plan may use them.
MOTION_ACTIONS: frozenset[int] = frozenset({0, 1, 2})
#: DESIGN.md's gripper ids.
PICK_UP_ACTION, PLACE_ACTION = 3, 4
RELATIONS: tuple[str, ...] = ("in", "on")
#: JSON fields besides ``verb`` and ``object``; a verb without them must leave them null.
OPTIONAL_FIELDS: tuple[str, ...] = ("receptacle", "relation")


def _quoted(value: Any) -> str:
    """``value`` as an error message quotes it: abbreviated (reprlib), escaped, at most 80 characters."""
    return clip(reprlib.repr(value), 80)


class InstructionError(ValueError):
    """An instruction or plan the world cannot carry out; the message names the bad part."""


class WorldView(Protocol):
    """What a subtask asks the world (``icl_sim_node.core.world.KitchenWorld`` is one)."""

    def visible(self, state: Any) -> Mapping[str, Any]:
        """The objects in view in ``state``, by name."""

    def in_reach(self, name: str, state: Any) -> bool:
        """Whether object ``name`` is within reach in ``state``."""


class StateView(Protocol):
    """What a subtask reads of a world state (``icl_sim_node.core.world.WorldState`` is one)."""

    @property
    def held(self) -> str | None:
        """The object in hand, or None."""

    def receptacle_of(self, item: str) -> str | None:
        """Where ``item`` has been placed, or None."""


#: Verb -> its subtask class, in definition order (filled as the classes are defined).
SUBTASK_TYPES: dict[str, type[Subtask]] = {}


@dataclass(frozen=True)
class Subtask(ABC):
    """One step of a plan; the subclasses are the verbs (see the module docstring)."""

    object: str

    verb: ClassVar[str]
    #: What the verb accepts as its object.
    allowed_objects: ClassVar[tuple[str, ...]] = ALL_OBJECTS
    #: Action ids the subtask needs beyond :data:`MOTION_ACTIONS`.
    actions: ClassVar[frozenset[int]] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        SUBTASK_TYPES[cls.verb] = cls

    def __post_init__(self) -> None:
        if self.object not in self.allowed_objects:
            raise InstructionError(f"unsupported object {_quoted(self.object)} for {self.verb!r}; "
                                   f"supported: {', '.join(self.allowed_objects)}")

    @abstractmethod
    def verify(self, world: WorldView, state: StateView) -> bool:
        """Whether ``state`` of ``world`` satisfies the subtask."""

    @abstractmethod
    def surface(self, previous: Subtask | None) -> str:
        """The canonical clause of the subtask after ``previous`` (None: it comes first)."""

    @property
    def names(self) -> tuple[str, ...]:
        """Every object the subtask names (the world must have each)."""
        return (self.object,)

    @property
    def referent(self) -> str | None:
        """What "it" means in the clause after this one's surface (None: that clause names its object)."""
        return self.object

    @property
    def picks(self) -> frozenset[str]:
        """Objects the subtask picks up."""
        return frozenset()

    @property
    def places(self) -> frozenset[tuple[str, str]]:
        """``(object, receptacle)`` placements the subtask makes."""
        return frozenset()

    def retarget(self, old: str, new: str) -> Subtask:
        """The subtask with object ``old`` replaced by ``new`` (itself when it does not name ``old``)."""
        return dataclasses.replace(self, object=new) if self.object == old else self

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able form of DESIGN.md (null for the fields the verb has not)."""
        return {"verb": self.verb, **dict.fromkeys(OPTIONAL_FIELDS), **vars(self)}  # vars: the fields, fast

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> Subtask:
        """The subtask of a JSON-able form, by its verb; bad fields raise :class:`InstructionError`."""
        try:
            kind = SUBTASK_TYPES.get(data["verb"])
            if kind is None:
                raise InstructionError(f"unsupported verb {_quoted(data['verb'])}; "
                                       f"supported: {', '.join(SUBTASK_TYPES)}")
            own = [field.name for field in dataclasses.fields(kind)]
            if any(data.get(name) is not None for name in OPTIONAL_FIELDS if name not in own):
                raise InstructionError(f"verb {kind.verb!r} takes no receptacle or relation")
            return kind(data["object"], *(data.get(name) for name in own[1:]))
        except (KeyError, TypeError) as error:
            raise InstructionError(f"malformed subtask {_quoted(data)}: {error}") from None


@dataclass(frozen=True)
class Find(Subtask):
    """``find X``: X is in view (or held)."""

    verb: ClassVar[str] = "find"

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.held == self.object or world.visible(state).get(self.object) is not None

    def surface(self, previous: Subtask | None) -> str:
        return f"find the {self.object}"


@dataclass(frozen=True)
class Pick(Subtask):
    """``pick X``: the robot holds X; picking up anything the plan does not pick fails it."""

    verb: ClassVar[str] = "pick"
    allowed_objects: ClassVar[tuple[str, ...]] = PICKABLE
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION})

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.held == self.object

    def surface(self, previous: Subtask | None) -> str:
        """"take it" right after a clause about the same object, else "take the X"."""
        return "take it" if previous is not None and previous.referent == self.object else f"take the {self.object}"

    @property
    def picks(self) -> frozenset[str]:
        return frozenset({self.object})


@dataclass(frozen=True)
class Goto(Subtask):
    """``go to X``: X is in view and within reach, so that a following place can succeed (or X is held)."""

    verb: ClassVar[str] = "goto"

    def verify(self, world: WorldView, state: StateView) -> bool:
        if state.held == self.object:
            return True
        return world.visible(state).get(self.object) is not None and world.in_reach(self.object, state)

    def surface(self, previous: Subtask | None) -> str:
        return f"go to the {self.object}"


@dataclass(frozen=True)
class Place(Subtask):
    """``place X in/on R``: X has been placed on R; any other placement fails the plan."""

    receptacle: str
    relation: str

    verb: ClassVar[str] = "place"
    allowed_objects: ClassVar[tuple[str, ...]] = PICKABLE
    actions: ClassVar[frozenset[int]] = frozenset({PLACE_ACTION})

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.receptacle not in RECEPTACLES:
            raise InstructionError(f"unsupported receptacle {_quoted(self.receptacle)}; "
                                   f"supported: {', '.join(RECEPTACLES)}")
        if self.relation not in RELATIONS:
            raise InstructionError(f"unsupported relation {_quoted(self.relation)}; "
                                   f"supported: {', '.join(RELATIONS)}")

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.receptacle_of(self.object) == self.receptacle

    def surface(self, previous: Subtask | None) -> str:
        """"place the X inside" / "place the X on it" right after a clause about R, else
        "place the X in/on the R"."""
        if previous is not None and previous.referent == self.receptacle:
            return f"place the {self.object} inside" if self.relation == "in" else f"place the {self.object} on it"
        return f"place the {self.object} {self.relation} the {self.receptacle}"

    @property
    def names(self) -> tuple[str, ...]:
        return (self.object, self.receptacle)

    @property
    def referent(self) -> str | None:
        return None  # "it" after a place clause may mean either the object or the receptacle

    @property
    def places(self) -> frozenset[tuple[str, str]]:
        return frozenset({(self.object, self.receptacle)})

    def retarget(self, old: str, new: str) -> Subtask:
        """Object and receptacle substitution; a new receptacle takes its catalogue relation."""
        moved = super().retarget(old, new)
        if self.receptacle != old:
            return moved
        relation = place_relation(new) if new in RECEPTACLES else self.relation  # else the constructor names it
        return dataclasses.replace(moved, receptacle=new, relation=relation)
