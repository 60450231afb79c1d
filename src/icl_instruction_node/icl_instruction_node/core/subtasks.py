"""Subtasks as objects, one class per verb (in the style of BabyAI's verifiers).

Each class owns its verb's rules: what it accepts (checked by the constructor), when a world
state satisfies it (:meth:`Subtask.verify`), its canonical clause (:meth:`Subtask.surface`),
the action ids it needs beyond motion (:attr:`Subtask.actions`), object substitution
(:meth:`Subtask.retarget`) and its JSON form ``{"verb", "object", "receptacle", "relation"}``
(DESIGN.md). A class registers itself under its ``verb`` in :data:`SUBTASK_TYPES`, which
:meth:`Subtask.from_dict` reads, so adding a verb = one class here + its words in the parser.

Action ids are DESIGN.md's, named by the sim's ``icl_sim_node.core.world.Action`` (this package
sits below the sim and does not import it): 0 forward, 1 left, 2 right, 3 pick up, 4 place,
5 open, 6 switch on, 7 fill, 8 pour, 9 wash. What each verb accepts comes from the catalogue's
tables (``OPENABLE``, ``TOGGLEABLE``, ``FILLABLE``, ...), never from copies of them.
"""
from __future__ import annotations

import dataclasses
import reprlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from icl_common.core.log_text import clip
from icl_instruction_node.core.catalogue import (
    ALL_OBJECTS,
    FILLABLE,
    HOLDS_ONLY,
    OPENABLE,
    PICKABLE,
    POUR_SOURCES,
    POUR_TARGETS,
    RECEPTACLES,
    TOGGLEABLE,
    WASHABLE,
    WATER,
    WATER_TAP,
    can_hold,
    default_source,
    place_relation,
    pour_substance,
)

#: DESIGN.md's motion ids (forward, left, right): every plan may use them.
MOTION_ACTIONS: frozenset[int] = frozenset({0, 1, 2})
#: DESIGN.md's gripper ids.
PICK_UP_ACTION, PLACE_ACTION = 3, 4
#: DESIGN.md's object-state ids (Table I).
OPEN_ACTION, SWITCH_ON_ACTION, FILL_ACTION, POUR_ACTION, WASH_ACTION = 5, 6, 7, 8, 9
RELATIONS: tuple[str, ...] = ("in", "on", "under")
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

    def is_open(self, name: str) -> bool:
        """Whether openable ``name`` is open."""

    def is_on(self, name: str) -> bool:
        """Whether toggleable ``name`` is switched on."""

    def contents_of(self, container: str) -> str | None:
        """The substance in ``container``, or None when it is empty."""

    def is_dirty(self, name: str) -> bool:
        """Whether ``name`` is dirty."""


def place_relations(receptacle: str) -> tuple[str, ...]:
    """The relations a place on ``receptacle`` may say: "under" for an under-receptacle (only),
    "in" or "on" for the others (recorded as written: "put the cup in the sink")."""
    return ("under",) if place_relation(receptacle) == "under" else ("in", "on")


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
        if "verb" in vars(cls):  # a verb's class, not a shared base
            SUBTASK_TYPES[cls.verb] = cls

    def __post_init__(self) -> None:
        if self.object not in self.allowed_objects:
            raise InstructionError(f"unsupported object {_quoted(self.object)} for {self.verb!r}; "
                                   f"supported: {', '.join(self.allowed_objects)}")

    def _check_field(self, name: str, allowed: tuple[str, ...]) -> None:
        """Refuse field ``name`` unless its value is one of ``allowed``, naming the field and value."""
        value = getattr(self, name)
        if value not in allowed:
            raise InstructionError(f"unsupported {name} {_quoted(value)} for {self.verb!r}; "
                                   f"supported: {', '.join(allowed)}")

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

    @property
    def pours(self) -> frozenset[tuple[str, str]]:
        """``(source, target)`` pours the subtask makes."""
        return frozenset()

    @property
    def opens(self) -> frozenset[str]:
        """Objects the subtask opens."""
        return frozenset()

    @property
    def washes(self) -> frozenset[str]:
        """Objects the subtask washes."""
        return frozenset()

    def retarget(self, old: str, new: str) -> Subtask:
        """The subtask with ``old`` replaced by ``new`` as its object and as its receptacle (itself
        when it names ``old`` in neither); one it cannot take raises :class:`InstructionError`."""
        changes = self._retarget_changes(old, new)
        return dataclasses.replace(self, **changes) if changes else self

    def _retarget_changes(self, old: str, new: str) -> dict[str, str]:
        """The fields :meth:`retarget` changes."""
        return {name: new for name in ("object", "receptacle") if getattr(self, name, None) == old}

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
            lacking = [name for name in OPTIONAL_FIELDS if name not in own]
            if any(data.get(name) is not None for name in lacking):
                raise InstructionError(f"verb {kind.verb!r} takes no {' or '.join(lacking)}")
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
        return "take it" if _follows(previous, self.object) else f"take the {self.object}"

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
    """``place X in/on/under R``: X has been placed on R; any other placement fails the plan.

    Placing X needs X in hand, so a place picks X (the parser lets "find a mug, place it under
    the coffee machine" pick the mug up on the way, Table I #8)."""

    receptacle: str
    relation: str

    verb: ClassVar[str] = "place"
    allowed_objects: ClassVar[tuple[str, ...]] = PICKABLE
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION, PLACE_ACTION})

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_field("receptacle", RECEPTACLES)
        self._check_field("relation", place_relations(self.receptacle))
        if not can_hold(self.receptacle, self.object):
            raise InstructionError(f"the {self.receptacle} cannot hold the {self.object}; it holds "
                                   f"{', '.join(HOLDS_ONLY[self.receptacle])}")

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.receptacle_of(self.object) == self.receptacle

    def surface(self, previous: Subtask | None) -> str:
        """"place the X inside" / "place the X on it" / "place the X under it" right after a clause
        about R, else "place the X in/on/under the R"."""
        if _follows(previous, self.receptacle):
            return f"place the {self.object} " + ("inside" if self.relation == "in" else f"{self.relation} it")
        return f"place the {self.object} {self.relation} the {self.receptacle}"

    @property
    def names(self) -> tuple[str, ...]:
        return (self.object, self.receptacle)

    @property
    def referent(self) -> str | None:
        return None  # "it" after a place clause may mean either the object or the receptacle

    @property
    def picks(self) -> frozenset[str]:
        return frozenset({self.object})

    @property
    def places(self) -> frozenset[tuple[str, str]]:
        return frozenset({(self.object, self.receptacle)})

    def _retarget_changes(self, old: str, new: str) -> dict[str, str]:
        """Object and receptacle substitution; a new receptacle takes its catalogue relation."""
        changes = super()._retarget_changes(old, new)
        if "receptacle" in changes and new in RECEPTACLES:  # else the constructor names it
            changes["relation"] = place_relation(new)
        return changes


@dataclass(frozen=True)
class Open(Subtask):
    """``open X``: openable X is open."""

    verb: ClassVar[str] = "open"
    allowed_objects: ClassVar[tuple[str, ...]] = OPENABLE
    actions: ClassVar[frozenset[int]] = frozenset({OPEN_ACTION})

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.is_open(self.object)

    def surface(self, previous: Subtask | None) -> str:
        return "open it" if _follows(previous, self.object) else f"open the {self.object}"

    @property
    def opens(self) -> frozenset[str]:
        return frozenset({self.object})


@dataclass(frozen=True)
class SwitchOn(Subtask):
    """``turn on X``: toggleable X is on."""

    verb: ClassVar[str] = "switch_on"
    allowed_objects: ClassVar[tuple[str, ...]] = TOGGLEABLE
    actions: ClassVar[frozenset[int]] = frozenset({SWITCH_ON_ACTION})

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.is_on(self.object)

    def surface(self, previous: Subtask | None) -> str:
        return "turn it on" if _follows(previous, self.object) else f"turn on the {self.object}"


@dataclass(frozen=True)
class _AtTheTap(Subtask):
    """What is done to the object in hand at the running sink (fill, wash): it picks the object up."""

    receptacle: str = WATER_TAP

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_field("receptacle", (WATER_TAP,))

    @property
    def picks(self) -> frozenset[str]:
        return frozenset({self.object})


@dataclass(frozen=True)
class Fill(_AtTheTap):
    """``fill X with water``: fillable X holds water (filled at the running sink, X in hand)."""

    verb: ClassVar[str] = "fill"
    allowed_objects: ClassVar[tuple[str, ...]] = FILLABLE
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION, SWITCH_ON_ACTION, FILL_ACTION})

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.contents_of(self.object) == WATER

    def surface(self, previous: Subtask | None) -> str:
        return f"fill {_it_or_the(previous, self.object)} with water"


@dataclass(frozen=True)
class Pour(Subtask):
    """``pour water into T``: target T holds what source X (the object) pours; pouring into
    any other target fails the plan."""

    receptacle: str
    relation: str = "in"

    verb: ClassVar[str] = "pour"
    allowed_objects: ClassVar[tuple[str, ...]] = POUR_SOURCES
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION, POUR_ACTION})

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_field("receptacle", tuple(target for target in POUR_TARGETS if target != self.object))
        self._check_field("relation", ("in",))

    @property
    def substance(self) -> str:
        """What the pour pours."""
        return pour_substance(self.object)

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.contents_of(self.receptacle) == self.substance

    def surface(self, previous: Subtask | None) -> str:
        """"pour water into the pot" / "pour water into it" (right after a clause about the target),
        with "from the X" when X is not the substance's default source ("pour water from the cup")."""
        source = "" if default_source(self.substance) == self.object else f" from the {self.object}"
        target = "it" if _follows(previous, self.receptacle) else f"the {self.receptacle}"
        return f"pour {self.substance}{source} into {target}"

    @property
    def names(self) -> tuple[str, ...]:
        return (self.object, self.receptacle)

    @property
    def referent(self) -> str | None:
        return self.receptacle

    @property
    def picks(self) -> frozenset[str]:
        return frozenset({self.object})

    @property
    def pours(self) -> frozenset[tuple[str, str]]:
        return frozenset({(self.object, self.receptacle)})


@dataclass(frozen=True)
class Wash(_AtTheTap):
    """``wash X in the sink``: X is clean (washed at the running sink, X in hand)."""

    verb: ClassVar[str] = "wash"
    allowed_objects: ClassVar[tuple[str, ...]] = WASHABLE
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION, SWITCH_ON_ACTION, WASH_ACTION})

    def verify(self, world: WorldView, state: StateView) -> bool:
        return not state.is_dirty(self.object)

    def surface(self, previous: Subtask | None) -> str:
        return f"wash {_it_or_the(previous, self.object)} in the {self.receptacle}"

    @property
    def washes(self) -> frozenset[str]:
        return frozenset({self.object})


@dataclass(frozen=True)
class TakeOut(Subtask):
    """``take X out of R``: X, inside openable R, is in hand."""

    receptacle: str

    verb: ClassVar[str] = "take_out"
    allowed_objects: ClassVar[tuple[str, ...]] = PICKABLE
    actions: ClassVar[frozenset[int]] = frozenset({PICK_UP_ACTION})

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_field("receptacle", OPENABLE)

    def verify(self, world: WorldView, state: StateView) -> bool:
        return state.held == self.object

    def surface(self, previous: Subtask | None) -> str:
        """"take it out" right after a clause about X, else "take the X out of the R"."""
        if _follows(previous, self.object):
            return "take it out"
        return f"take the {self.object} out of the {self.receptacle}"

    @property
    def names(self) -> tuple[str, ...]:
        return (self.object, self.receptacle)

    @property
    def picks(self) -> frozenset[str]:
        return frozenset({self.object})


def _follows(previous: Subtask | None, name: str) -> bool:
    """Whether the clause before (``previous``) is about ``name``, so that "it" means ``name``."""
    return previous is not None and previous.referent == name


def _it_or_the(previous: Subtask | None, name: str) -> str:
    """"it" right after a clause about ``name``, else "the <name>"."""
    return "it" if _follows(previous, name) else f"the {name}"
