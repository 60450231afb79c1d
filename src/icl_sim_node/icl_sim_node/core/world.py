"""The kitchen world: grid motion, pick and place, Table I's interactions, visibility and cached
rendering.

The discrete state (pose on the 0.25 m grid, held object, placed objects, which doors are shut,
what is switched on, what holds what, what is dirty) is the truth and every transition is plain
Python; PyBullet (:mod:`icl_sim_node.core.scene`) only draws a state. Every interaction acts on
the nearest visible object within reach that it applies to (:meth:`KitchenWorld.transition`);
when there is none it fails with a reason and changes nothing. Frames and visibility are computed
once per state and cached, so stepping through states seen before costs no rendering at all.
"""
from __future__ import annotations

import math
import random
import threading
from collections import OrderedDict
from dataclasses import dataclass, replace
from enum import IntEnum
from typing import Any, Callable, Collection, Generic, Hashable, Sequence, TypeVar

import numpy as np

from icl_instruction_node.core.catalogue import (
    FILLABLE, OPENABLE, PICKABLE, POUR_SOURCES, POUR_TARGETS, RECEPTACLES, SOURCES, SUBSTANCES, TOGGLEABLE, WASHABLE,
    WATER, WATER_TAP, can_hold, place_relation,
)

from icl_sim_node.core.layout_grid import HEADING_STEPS, Cell, Layout
from icl_sim_node.core.layouts import LAYOUTS, get_layout
from icl_sim_node.core.objects import CLOSED, DIRTY, ITEM_RECEPTACLES, ON, SEG_NAMES, SURFACE_HEIGHTS, place_offset
from icl_sim_node.core.scene import Position, Scene, cell_centre, rect_bounds

#: AI2-THOR's visibilityDistance: an object further than this is never visible (metres).
VISIBILITY_DISTANCE = 1.5
#: How near an object must be to pick it up or place something on it (metres).
REACH_DISTANCE = 1.0
#: Share of the image an object must cover to be visible.
MIN_PIXEL_FRACTION = 0.01
#: Side of the segmentation render visibility is measured on, whatever the camera image size.
VISIBILITY_RESOLUTION = 64
VISIBILITY_CACHE_SIZE = 200_000
#: Offsets (metres) of successive objects placed on one receptacle.
SLOT_OFFSETS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.07, 0.0), (-0.07, 0.0), (0.0, 0.07), (0.0, -0.07))
HEADING_NAMES: tuple[str, ...] = ("east", "north", "west", "south")


class Action(IntEnum):
    """The primitive actions: DESIGN.md's five (ids 0-4), then Table I's interactions, appended.

    The agent's actions are 0..9; CLOSE and SWITCH_OFF exist for the sim node's services
    (``open`` / ``toggle`` with ``data: false``), and no plan needs them.
    """

    FORWARD = 0
    LEFT = 1
    RIGHT = 2
    PICK = 3
    PLACE = 4
    OPEN = 5
    SWITCH_ON = 6
    FILL = 7
    POUR = 8
    WASH = 9
    CLOSE = 10
    SWITCH_OFF = 11


#: Action id -> lower-case name ("forward", "left", "right", "pick", "place").
ACTION_NAMES: dict[int, str] = {a.value: a.name.lower() for a in Action}
#: The agent's actions are ids 0..N_AGENT_ACTIONS-1 (CLOSE and SWITCH_OFF are the services' own).
N_AGENT_ACTIONS = Action.WASH + 1


#: The camera image sizes the world renders (pixels per side, both ends included).
IMAGE_SIZE_RANGE: tuple[int, int] = (16, 1024)


def check_action(action: int | np.integer | np.ndarray, n_actions: int = len(Action)) -> int:
    """``action`` (an int, a numpy integer or a 0-d integer array) as an int if it is one of the
    first ``n_actions`` actions, else ValueError."""
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action[()]
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)) or not 0 <= action < n_actions:
        allowed = ", ".join(f"{value} {ACTION_NAMES[value]}" for value in range(n_actions))
        raise ValueError(f"action {action!r} is not allowed; allowed: {allowed}")
    return int(action)


@dataclass(frozen=True, order=True)
class Pose:
    """A grid cell ``(x, y)`` and a heading: 0 east (+x), 1 north (+y), 2 west, 3 south."""

    x: int
    y: int
    heading: int

    def __post_init__(self) -> None:
        if self.heading not in (0, 1, 2, 3):
            raise ValueError(f"heading {self.heading!r} is not allowed; allowed: 0 east, 1 north, 2 west, 3 south")

    @property
    def cell(self) -> Cell:
        """The grid cell."""
        return self.x, self.y

    def ahead(self) -> Cell:
        """The cell one step forward."""
        dx, dy = HEADING_STEPS[self.heading]
        return self.x + dx, self.y + dy

    def turned(self, quarter_turns: int) -> "Pose":
        """The pose rotated by ``quarter_turns`` x 90° counter-clockwise (left)."""
        return Pose(self.x, self.y, (self.heading + quarter_turns) % 4)

    def to_dict(self) -> dict[str, int]:
        """``{"x", "y", "heading"}``."""
        return {"x": self.x, "y": self.y, "heading": self.heading}


@dataclass(frozen=True)
class WorldState:
    """The whole discrete state: robot pose, held object, ``(object, receptacle)`` placements and
    the object states (every tuple sorted).

    The defaults are the layout's look: every door open (the paper's open-fronted fridge),
    everything switched off, every fillable empty (sources never run out), everything clean.
    """

    pose: Pose
    held: str | None = None
    placed: tuple[tuple[str, str], ...] = ()
    closed: tuple[str, ...] = ()  # openables whose door is shut
    switched_on: tuple[str, ...] = ()  # toggleables that are on
    contents: tuple[tuple[str, str], ...] = ()  # (container, substance) of filled containers
    dirty: tuple[str, ...] = ()  # washable objects that are dirty

    def receptacle_of(self, item: str) -> str | None:
        """Where ``item`` has been placed, or None."""
        return next((receptacle for placed, receptacle in self.placed if placed == item), None)

    def is_open(self, name: str) -> bool:
        """Whether openable ``name`` is open (anything else counts as open: it has no door)."""
        return name not in self.closed

    def is_on(self, name: str) -> bool:
        """Whether toggleable ``name`` is switched on."""
        return name in self.switched_on

    def contents_of(self, container: str) -> str | None:
        """What ``container`` holds (a filled container's substance; not a source's supply), or None."""
        return next((substance for held, substance in self.contents if held == container), None)

    def is_dirty(self, name: str) -> bool:
        """Whether ``name`` is dirty."""
        return name in self.dirty


def looks(state: WorldState) -> dict[str, frozenset[str]]:
    """The state tags the scene draws, per object that has any: "closed" (a shut openable), "on"
    (a toggleable switched on), the substance a filled container holds ("water", "cereal",
    "milk") and "dirty"."""
    tags: dict[str, set[str]] = {}
    for name, tag in ([(name, CLOSED) for name in state.closed] + [(name, ON) for name in state.switched_on]
                      + list(state.contents) + [(name, DIRTY) for name in state.dirty]):
        tags.setdefault(name, set()).add(tag)
    return {name: frozenset(found) for name, found in tags.items()}


def sight(state: WorldState) -> WorldState:
    """The part of ``state`` that visibility depends on: pose, held object, placements and shut
    doors (what moves or hides objects). Switches, contents and dirt only mark an object, so the
    segmentation visibility is measured on leaves them out, and a state that differs from another
    only in them sees the same objects."""
    if state.switched_on or state.contents or state.dirty:
        return WorldState(state.pose, state.held, state.placed, state.closed)
    return state


@dataclass(frozen=True)
class StepOutcome:
    """What one action did: ``event`` is moved, blocked, turned, picked, placed, opened, closed,
    switched_on, switched_off, filled, poured, washed or failed (with a ``reason``), or masked (the
    episode core's no-op for an action the running plan does not use, with a ``reason``).
    ``object`` is what was acted on; ``receptacle`` where it was placed, the pour's target or the
    sink."""

    action: int
    event: str
    object: str | None = None
    receptacle: str | None = None
    relation: str | None = None
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"action": self.action, "event": self.event, "object": self.object, "receptacle": self.receptacle,
                "relation": self.relation, "reason": self.reason}


@dataclass(frozen=True)
class VisibleObject:
    """A visible object: share of the (visibility) image it covers, horizontal distance from the
    robot to its nearest point (metres), and its mask centroid ``(u, v)`` in 0..1 (u right, v down)."""

    name: str
    pixel_fraction: float
    distance: float
    centroid: tuple[float, float]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"name": self.name, "pixel_fraction": round(self.pixel_fraction, 5), "distance": round(self.distance, 4),
                "centroid": [round(self.centroid[0], 4), round(self.centroid[1], 4)]}


@dataclass(frozen=True)
class WorldConfig:
    """Settings of one world (its defaults are the sim node's ROS parameter defaults).

    ``render_cache_size`` is how many camera frames are kept (0 renders every frame anew).
    """

    layout: str = "kitchen"
    image_size: int = 128
    seed: int = 0
    render_cache_size: int = 1024

    def __post_init__(self) -> None:
        if not isinstance(self.layout, str):
            raise ValueError(f"layout must be a name, got {self.layout!r}; known: {', '.join(LAYOUTS)}")
        get_layout(self.layout)
        low, high = IMAGE_SIZE_RANGE
        if not isinstance(self.image_size, int) or not low <= self.image_size <= high:
            raise ValueError(f"image_size {self.image_size!r} is not allowed; allowed: an int in {low}..{high}")
        if not isinstance(self.render_cache_size, int) or self.render_cache_size < 0:
            raise ValueError(f"render_cache_size {self.render_cache_size!r} is not allowed; allowed: an int >= 0")


K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class LRUCache(Generic[K, V]):
    """A dict that keeps its ``capacity`` most recently used entries (0 keeps none); thread-safe
    (the visibility caches are shared by every world of a layout in the process)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._entries: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        """The entry for ``key`` (now most recent), or None."""
        with self._lock:
            value = self._entries.get(key)
            if value is not None:
                self._entries.move_to_end(key)
            return value

    def put(self, key: K, value: V) -> None:
        """Store ``value`` under ``key``, dropping the least recently used entry when full."""
        if self.capacity == 0:
            return
        with self._lock:
            self._entries[key] = value
            self._entries.move_to_end(key)
            if len(self._entries) > self.capacity:
                self._entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self._entries)


#: Layouts whose visibility caches a process keeps (the most recently used; a world holds its own
#: layout's cache while it lives).
SHARED_VISIBILITY_LAYOUTS = 64
#: Layout name -> the visibility of each sighted state measured in this process. It depends on the
#: layout and the state only, so every world of a layout shares it: measuring renders an image, and
#: the oracle's searches, evaluations and tests build many worlds of the same layouts.
_SHARED_VISIBILITY: LRUCache[str, LRUCache[WorldState, dict[str, VisibleObject]]] = LRUCache(SHARED_VISIBILITY_LAYOUTS)
_SHARED_VISIBILITY_LOCK = threading.Lock()


def shared_visibility(layout: str) -> LRUCache[WorldState, dict[str, VisibleObject]]:
    """The process's visibility cache of ``layout`` (made on first use)."""
    with _SHARED_VISIBILITY_LOCK:
        cache = _SHARED_VISIBILITY.get(layout)
        if cache is None:
            cache = LRUCache(VISIBILITY_CACHE_SIZE)
            _SHARED_VISIBILITY.put(layout, cache)
        return cache


@dataclass(frozen=True)
class FlagChange:
    """What one of the actions that open, close or switch does: it adds its target to (``sets``)
    or removes it from the WorldState field ``field``, whose names have the flag."""

    field: str
    names: tuple[str, ...]  # the objects it applies to
    sets: bool
    event: str
    done_word: str  # what an object already in the wanted state is: "the fridge is already open"
    kind: str  # what the objects do: "nothing that opens (fridge, cabinet) visible within 1.0 m"


FLAG_CHANGES: dict[int, FlagChange] = {
    Action.OPEN: FlagChange("closed", OPENABLE, False, "opened", "open", "opens"),
    Action.CLOSE: FlagChange("closed", OPENABLE, True, "closed", "closed", "closes"),
    Action.SWITCH_ON: FlagChange("switched_on", TOGGLEABLE, True, "switched_on", "on", "switches on"),
    Action.SWITCH_OFF: FlagChange("switched_on", TOGGLEABLE, False, "switched_off", "off", "switches off"),
}
#: The fields of a :meth:`KitchenWorld.state_key`; keys written before Table I have the first six.
STATE_KEY_FIELDS: tuple[str, ...] = ("layout", "x", "y", "heading", "held", "placed",
                                     "closed", "switched_on", "contents", "dirty")
PAPER_STATE_KEY_LENGTH = 6


def _failed(action: int, reason: str) -> StepOutcome:
    return StepOutcome(action, "failed", reason=reason)


def _closest(seen: VisibleObject) -> tuple[float, float, str]:
    """Nearest first; then the larger in view; then by name."""
    return seen.distance, -seen.pixel_fraction, seen.name


def _check_names(field: str, names: Sequence[str], allowed: Collection[str]) -> None:
    """A ValueError naming the entries of state field ``field`` that are not ``allowed``, or a
    field that is not sorted without repeats."""
    bad = [name for name in names if name not in allowed]
    if bad:
        raise ValueError(f"{field} names {', '.join(map(repr, bad))}, which it cannot hold; allowed: {', '.join(allowed)}")
    if list(names) != sorted(set(names)):
        raise ValueError(f"{field} {tuple(names)!r} must be sorted, each name once")


def _names(value: Any) -> tuple[str, ...]:
    """A state key's list of names as a tuple (a bare string is not a list of names)."""
    if isinstance(value, str):
        raise ValueError(f"{value!r} is not a list of names")
    return tuple(str(name) for name in value)


def _pairs(value: Any) -> tuple[tuple[str, str], ...]:
    """A state key's list of ``(name, name)`` pairs as a tuple of tuples."""
    if isinstance(value, str):
        raise ValueError(f"{value!r} is not a list of pairs")
    return tuple((str(a), str(b)) for a, b in value)


def _point_to_rect(x: float, y: float, bounds: tuple[float, float, float, float]) -> float:
    xmin, ymin, xmax, ymax = bounds
    return math.hypot(max(xmin - x, 0.0, x - xmax), max(ymin - y, 0.0, y - ymax))


class KitchenWorld:
    """One kitchen layout: discrete robot state, actions, visibility and cached rendering."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self.layout: Layout = get_layout(self.config.layout)
        self._free = frozenset(self.layout.free_cells)
        self._free_poses = tuple(Pose(x, y, heading) for x, y in self.layout.free_cells for heading in range(4))
        self._homes: dict[str, Position] = {
            item: (*cell_centre(cell), SURFACE_HEIGHTS[self.layout.furniture_at(cell)])
            for item, cell in self.layout.item_cells.items() if item not in self.layout.item_containers
        }
        self._spots = {name: self._place_spot(name) for name in RECEPTACLES if name in self.layout.objects}
        self._residents: dict[str, tuple[str, ...]] = {}  # receptacle -> the items that start in or on it
        for item, container in self.layout.item_containers.items():
            self._residents[container] = (*self._residents.get(container, ()), item)
            self._homes[item] = self._slot(container, len(self._residents[container]) - 1)
        self.scene = Scene(self.layout, self._homes)
        self._frames: LRUCache[WorldState, tuple[np.ndarray, np.ndarray]] = LRUCache(self.config.render_cache_size)
        self._visibility = shared_visibility(self.config.layout)
        self._rng = random.Random(self.config.seed)
        self._acts: dict[int, Callable[[WorldState], tuple[WorldState, StepOutcome]]] = {
            Action.PICK: self._pick, Action.PLACE: self._place, Action.FILL: self._fill, Action.POUR: self._pour,
            Action.WASH: self._wash,
        }
        self._state = self.reset()

    # --- the grid -------------------------------------------------------------------------
    def free_cells(self) -> list[Cell]:
        """Every floor cell the robot can stand on, sorted."""
        return list(self.layout.free_cells)

    def free_poses(self) -> list[Pose]:
        """Every pose the robot can take: each free cell with each of the four headings."""
        return list(self._free_poses)

    @property
    def objects(self) -> tuple[str, ...]:
        """The catalogue objects present in this layout."""
        return self.layout.objects

    def check_object(self, name: str) -> str:
        """``name`` if this layout has that object, else ValueError listing the ones it has."""
        if name not in self.layout.objects:
            raise ValueError(f"unknown object {name!r} in layout {self.layout.name!r}; present: {', '.join(self.layout.objects)}")
        return name

    # --- episodes -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, start_pose: Pose | tuple[int, int, int] | None = None) -> WorldState:
        """Start an episode at ``start_pose`` (default: a random free pose), hand empty, every item
        at home, every object in the layout's look. ``seed`` reseeds the world's random generator
        first."""
        if seed is not None:
            self._rng = random.Random(seed)
        if start_pose is None:
            pose = self._rng.choice(self.free_poses())
        else:
            pose = start_pose if isinstance(start_pose, Pose) else Pose(*start_pose)
            self._check_free(pose.cell, "start cell")
        self._state = WorldState(pose)
        return self._state

    def _check_free(self, cell: Cell, label: str = "cell") -> None:
        if cell not in self._free:
            what = self.layout.furniture_at(cell) or "wall"
            raise ValueError(f"{label} {cell} is not free (it is {what}); free cells: {self.free_cells()}")

    @property
    def state(self) -> WorldState:
        """The current discrete state."""
        return self._state

    def set_state(self, state: WorldState) -> None:
        """Jump to ``state`` (checked by :meth:`check_state`)."""
        self._state = self.check_state(state)

    def check_state(self, state: WorldState) -> WorldState:
        """``state`` if this world can be in it (its cell free, every object it names in this
        layout and of the kind its field takes, every tuple sorted), else a ValueError naming
        the bad part."""
        self._check_free(state.pose.cell)
        if state.held is not None and state.held not in PICKABLE:
            raise ValueError(f"held object {state.held!r} is not pickable; allowed: {', '.join(PICKABLE)}")
        _check_names("closed", state.closed, OPENABLE)
        _check_names("switched_on", state.switched_on, TOGGLEABLE)
        _check_names("contents", [container for container, _ in state.contents], POUR_TARGETS)
        _check_names("dirty", state.dirty, WASHABLE)
        unknown = sorted({substance for _, substance in state.contents} - set(SUBSTANCES))
        if unknown:
            raise ValueError(f"contents name unknown substance(s) {', '.join(map(repr, unknown))}; "
                             f"supported: {', '.join(SUBSTANCES)}")
        for name in ([state.held] if state.held else []) + [name for pair in state.placed for name in pair]:
            self.check_object(name)
        for name in (*state.closed, *state.switched_on, *(container for container, _ in state.contents), *state.dirty):
            self.check_object(name)
        return state

    def step(self, action: int) -> StepOutcome:
        """Carry out one action (an :class:`Action` id) and say what it did."""
        self._state, outcome = self.transition(self._state, action)
        return outcome

    def transition(self, state: WorldState, action: int) -> tuple[WorldState, StepOutcome]:
        """The state after ``action`` in ``state``, and what happened (pure: changes nothing).

        Each interaction acts on the nearest visible object within reach it applies to: pick up
        a pickable, place the held object on a receptacle (not into a shut one), open / close
        an openable that is closed / open, switch a toggleable on / off, fill the held
        fillable at the running sink, pour what the held object holds (a source never runs out;
        a filled container empties) into an empty container, wash the held object at the
        running sink. A failure changes nothing.
        """
        action = check_action(action)
        if action == Action.FORWARD:
            ahead = state.pose.ahead()
            if ahead not in self._free:
                blocker = self.layout.furniture_at(ahead) or "wall"
                return state, StepOutcome(action, "blocked", reason=f"{blocker} ahead")
            return replace(state, pose=Pose(*ahead, state.pose.heading)), StepOutcome(action, "moved")
        if action in (Action.LEFT, Action.RIGHT):
            pose = state.pose.turned(1 if action == Action.LEFT else -1)
            return replace(state, pose=pose), StepOutcome(action, "turned")
        if action in FLAG_CHANGES:
            return self._change_flag(state, action)
        return self._acts[action](state)

    def _nearest(self, state: WorldState, names: Collection[str],
                 rank: Callable[[VisibleObject], Any] = _closest) -> str | None:
        """The first by ``rank`` (default: the nearest) of the objects named in ``names`` that are
        visible and within reach in ``state`` (never the held one: it is not in view), or None."""
        reachable = [seen for name, seen in self.visible(state).items() if name in names and seen.distance <= REACH_DISTANCE]
        return min(reachable, key=rank).name if reachable else None

    def _pick(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        if state.held is not None:
            return state, _failed(Action.PICK, f"hand full (holding {state.held})")
        item = self._nearest(state, PICKABLE)
        if item is None:
            return state, _failed(Action.PICK, f"no pickable object visible within {REACH_DISTANCE} m")
        placed = tuple(pair for pair in state.placed if pair[0] != item)
        return replace(state, held=item, placed=placed), StepOutcome(Action.PICK, "picked", object=item)

    def _place(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        if state.held is None:
            return state, _failed(Action.PLACE, "hand empty")
        x, y = cell_centre(state.pose.cell)
        receptacle = self._nearest(state, RECEPTACLES,
                                   rank=lambda seen: (math.dist((x, y), self._spots[seen.name][:2]), seen.name))
        if receptacle is None:
            return state, _failed(Action.PLACE, f"no receptacle visible within {REACH_DISTANCE} m")
        if not state.is_open(receptacle):
            return state, _failed(Action.PLACE, f"the {receptacle} is closed")
        if not can_hold(receptacle, state.held):
            return state, _failed(Action.PLACE, f"the {receptacle} cannot hold the {state.held}")
        placed = tuple(sorted(state.placed + ((state.held, receptacle),)))
        outcome = StepOutcome(Action.PLACE, "placed", object=state.held, receptacle=receptacle, relation=place_relation(receptacle))
        return replace(state, held=None, placed=placed), outcome

    def _change_flag(self, state: WorldState, action: int) -> tuple[WorldState, StepOutcome]:
        change = FLAG_CHANGES[action]
        flagged: tuple[str, ...] = getattr(state, change.field)
        target = self._nearest(state, [name for name in change.names if (name in flagged) != change.sets])
        if target is None:
            present = self._nearest(state, change.names)
            return state, _failed(action, f"the {present} is already {change.done_word}" if present else
                                  f"nothing that {change.kind} ({', '.join(change.names)}) visible within {REACH_DISTANCE} m")
        names = sorted({*flagged, target} if change.sets else set(flagged) - {target})
        return replace(state, **{change.field: tuple(names)}), StepOutcome(action, change.event, object=target)

    def _holding(self, state: WorldState, action: int, allowed: Collection[str], cannot: str) -> StepOutcome | None:
        """The failure of an action on the held object when the hand is empty or holds something
        not in ``allowed`` (``cannot``: "cannot be filled"), else None."""
        if state.held is None:
            return _failed(action, "hand empty")
        return None if state.held in allowed else _failed(action, f"the {state.held} {cannot}")

    def _at_running_sink(self, state: WorldState, action: int) -> StepOutcome | None:
        """The failure of an action that needs running water when no sink is in reach or it is
        off, else None."""
        if self._nearest(state, (WATER_TAP,)) is None:
            return _failed(action, f"no {WATER_TAP} within reach")
        return None if state.is_on(WATER_TAP) else _failed(action, f"the {WATER_TAP} is off")

    def _fill(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        failure = self._holding(state, Action.FILL, FILLABLE, "cannot be filled")
        if failure is None and state.contents_of(state.held) is not None:
            failure = _failed(Action.FILL, f"the {state.held} is already full")
        failure = failure or self._at_running_sink(state, Action.FILL)
        if failure is not None:
            return state, failure
        contents = tuple(sorted(state.contents + ((state.held, WATER),)))
        return replace(state, contents=contents), StepOutcome(Action.FILL, "filled", object=state.held, receptacle=WATER_TAP)

    def _pour(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        failure = self._holding(state, Action.POUR, POUR_SOURCES, "does not pour")
        if failure is not None:
            return state, failure
        source = state.held
        substance = SOURCES.get(source) or state.contents_of(source)
        if substance is None:
            return state, _failed(Action.POUR, f"the {source} is empty")
        target = self._nearest(state, [name for name in POUR_TARGETS if state.contents_of(name) is None])
        if target is None:
            full = self._nearest(state, POUR_TARGETS)
            return state, _failed(Action.POUR, f"the {full} is full" if full else "no container within reach")
        kept = tuple(pair for pair in state.contents if pair[0] != source)  # a source's own supply is not in contents
        outcome = StepOutcome(Action.POUR, "poured", object=source, receptacle=target, relation="in")
        return replace(state, contents=tuple(sorted(kept + ((target, substance),)))), outcome

    def _wash(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        failure = self._holding(state, Action.WASH, WASHABLE, "cannot be washed") or self._at_running_sink(state, Action.WASH)
        if failure is not None:
            return state, failure
        dirty = tuple(name for name in state.dirty if name != state.held)
        return replace(state, dirty=dirty), StepOutcome(Action.WASH, "washed", object=state.held, receptacle=WATER_TAP)

    # --- where things are -----------------------------------------------------------------
    def _place_spot(self, receptacle: str) -> Position:
        """Where the first object placed on ``receptacle`` goes: an item receptacle's own spot
        (:func:`~icl_sim_node.core.objects.place_offset`), the middle of the inner shelf of
        furniture things go in (fridge, cabinet), else the centre of its place cell's top."""
        if receptacle in ITEM_RECEPTACLES:
            x, y, z = self._homes[receptacle]
            dx, dy, dz = place_offset(receptacle, self.layout.item_facing(receptacle))
            return x + dx, y + dy, z + dz
        if place_relation(receptacle) == "in":
            xmin, ymin, xmax, ymax = rect_bounds(self.layout.furniture[receptacle][0])
            return (xmin + xmax) / 2, (ymin + ymax) / 2, SURFACE_HEIGHTS[receptacle]
        cell = self.layout.place_cell(receptacle)
        return (*cell_centre(cell), SURFACE_HEIGHTS[receptacle])

    def _slot(self, receptacle: str, slot: int) -> Position:
        """Where the ``slot``-th object in or on ``receptacle`` stands."""
        x, y, z = self._spots[receptacle]
        dx, dy = SLOT_OFFSETS[slot % len(SLOT_OFFSETS)]
        return x + dx, y + dy, z + 0.12 * (slot // len(SLOT_OFFSETS))

    def item_positions(self, state: WorldState) -> dict[str, Position | None]:
        """Where each item stands in ``state`` (None while held). On a receptacle the items that
        start there and are still at home keep the first slots; placed items follow, sorted."""
        positions: dict[str, Position | None] = dict(self._homes)
        positions.update({state.held: None} if state.held else {})
        for receptacle in {r for _, r in state.placed}:
            at_home = [item for item in self._residents.get(receptacle, ())
                       if item != state.held and state.receptacle_of(item) is None]
            placed = sorted(item for item, r in state.placed if r == receptacle)
            for slot, item in enumerate(at_home + placed):
                positions[item] = self._slot(receptacle, slot)
        return positions

    def distance(self, name: str, state: WorldState | None = None) -> float:
        """Horizontal distance (metres) from the robot to the nearest point of ``name`` (0 if held)."""
        state = state or self._state
        x, y = cell_centre(state.pose.cell)
        if name in self.layout.furniture:
            return min(_point_to_rect(x, y, rect_bounds(rect)) for rect in self.layout.furniture[name])
        position = self.item_positions(state).get(self.check_object(name))
        return 0.0 if position is None else math.hypot(position[0] - x, position[1] - y)

    # --- seeing ---------------------------------------------------------------------------
    def visible(self, state: WorldState | None = None) -> dict[str, VisibleObject]:
        """The visible objects of ``state`` by name (held object excluded), cached per
        :func:`sight` of the state."""
        state = sight(state or self._state)
        found = self._visibility.get(state)
        if found is None:
            found = self._measure_visibility(state)
            self._visibility.put(state, found)
        return found

    def _measure_visibility(self, state: WorldState) -> dict[str, VisibleObject]:
        size = VISIBILITY_RESOLUTION
        _, seg = self._draw(state, size, show_held=False)
        flat = seg.ravel().astype(np.int64)
        counts = np.bincount(flat, minlength=len(SEG_NAMES) + 1)
        columns, rows = np.meshgrid(np.arange(size), np.arange(size))
        sum_u = np.bincount(flat, weights=columns.ravel(), minlength=counts.size)
        sum_v = np.bincount(flat, weights=rows.ravel(), minlength=counts.size)
        found: dict[str, VisibleObject] = {}
        for seg_id in np.flatnonzero(counts[1:]) + 1:
            fraction = counts[seg_id] / flat.size
            name = SEG_NAMES[int(seg_id)]
            if fraction < MIN_PIXEL_FRACTION:
                continue
            distance = self.distance(name, state)
            if distance <= VISIBILITY_DISTANCE:
                centroid = ((sum_u[seg_id] / counts[seg_id] + 0.5) / size, (sum_v[seg_id] / counts[seg_id] + 0.5) / size)
                found[name] = VisibleObject(name, float(fraction), distance, (float(centroid[0]), float(centroid[1])))
        return dict(sorted(found.items()))

    def visible_objects(self, state: WorldState | None = None) -> list[str]:
        """Names of the visible objects, sorted."""
        return list(self.visible(state))

    def in_reach(self, name: str, state: WorldState | None = None) -> bool:
        """Whether ``name`` is visible and within reach (1.0 m)."""
        seen = self.visible(state).get(self.check_object(name))
        return seen is not None and seen.distance <= REACH_DISTANCE

    # --- rendering ------------------------------------------------------------------------
    def _draw(self, state: WorldState, size: int, show_held: bool) -> tuple[np.ndarray, np.ndarray]:
        x, y = cell_centre(state.pose.cell)
        return self.scene.render(x, y, state.pose.heading, self.item_positions(state), size,
                                 held=state.held if show_held else None, looks=looks(state))

    def _frame(self, state: WorldState) -> tuple[np.ndarray, np.ndarray]:
        frame = self._frames.get(state)
        if frame is None:
            rgb, seg = self._draw(state, self.config.image_size, show_held=True)
            rgb.flags.writeable = seg.flags.writeable = False
            frame = (rgb, seg)
            self._frames.put(state, frame)
        return frame

    def render(self) -> np.ndarray:
        """The camera frame of the current state: read-only uint8 H x W x 3 (cached per state)."""
        return self._frame(self._state)[0]

    def segmentation(self) -> np.ndarray:
        """Segmentation ids (:data:`icl_sim_node.core.objects.SEG_IDS`, 0 = background) of the current
        frame: read-only uint8 H x W, the held object included."""
        return self._frame(self._state)[1]

    def cache_info(self) -> dict[str, int]:
        """How many camera frames this world caches, and visibility measurements its layout's
        shared cache holds (every world of the layout in the process adds to it)."""
        return {"frames": len(self._frames), "visibility": len(self._visibility)}

    def render_state(self, state: WorldState | Sequence) -> np.ndarray:
        """The camera frame of any state (a :class:`WorldState`, or a :meth:`state_key`, also
        after a JSON round trip) without going there."""
        return self._frame(state if isinstance(state, WorldState) else self.state_from_key(state))[0]

    # --- keys and ground truth ------------------------------------------------------------
    def state_key(self, state: WorldState | None = None) -> tuple:
        """Hashable key of a discrete state: its :data:`STATE_KEY_FIELDS`, ``(layout, x, y,
        heading, held or "", placed, closed, switched_on, contents, dirty)``."""
        state = state or self._state
        pose = state.pose
        return (self.layout.name, pose.x, pose.y, pose.heading, state.held or "", state.placed,
                state.closed, state.switched_on, state.contents, state.dirty)

    def state_from_key(self, key: Sequence) -> WorldState:
        """The state a :meth:`state_key` stands for (checked against this world); a key of the
        first six fields only (written before Table I) has the layout's look."""
        try:
            if len(key) not in (PAPER_STATE_KEY_LENGTH, len(STATE_KEY_FIELDS)):
                raise ValueError(f"{len(key)} fields")
            layout, x, y, heading, held, placed, *states = key
            closed, switched_on, contents, dirty = states or ((), (), (), ())
            state = WorldState(Pose(int(x), int(y), int(heading)), held or None, _pairs(placed), _names(closed),
                               _names(switched_on), _pairs(contents), _names(dirty))
        except (TypeError, ValueError) as error:
            raise ValueError(f"malformed state key {key!r}: {error}; expected ({', '.join(STATE_KEY_FIELDS)}) "
                             f"or its first {PAPER_STATE_KEY_LENGTH}") from None
        if layout != self.layout.name:
            raise ValueError(f"state key of layout {layout!r} given to a world of layout {self.layout.name!r}")
        return self.check_state(state)

    def ground_truth(self, state: WorldState | None = None) -> dict[str, Any]:
        """JSON-able truth of a state: pose, held object, placements, the object states (closed,
        switched on, contents, dirty), visible objects (with pixel share, distance and centroid)
        and which of them are within reach."""
        state = state or self._state
        visible = self.visible(state)
        return {
            "layout": self.layout.name,
            "pose": state.pose.to_dict(),
            "position_m": list(cell_centre(state.pose.cell)),
            "heading_name": HEADING_NAMES[state.pose.heading],
            "held": state.held,
            "placed": [{"object": o, "receptacle": r, "relation": place_relation(r)} for o, r in state.placed],
            "closed": list(state.closed),
            "switched_on": list(state.switched_on),
            "contents": [{"container": c, "substance": s} for c, s in state.contents],
            "dirty": list(state.dirty),
            "visible": [v.to_dict() for v in visible.values()],
            "in_reach": [name for name, v in visible.items() if v.distance <= REACH_DISTANCE],
        }

    def close(self) -> None:
        """Release the PyBullet clients."""
        self.scene.close()

    def __enter__(self) -> "KitchenWorld":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
