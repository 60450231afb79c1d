"""The kitchen world: grid motion, pick and place, visibility and cached rendering.

The discrete state (pose on the 0.25 m grid, held object, placed objects) is the truth and
every transition is plain Python; PyBullet (:mod:`icl_sim_node.core.scene`) only draws a state.
Frames and visibility are computed once per state and cached, so stepping through states seen
before costs no rendering at all.
"""
from __future__ import annotations

import math
import random
from collections import OrderedDict
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Generic, Hashable, Sequence, TypeVar

import numpy as np

from icl_instruction_node.core.catalogue import PICKABLE, RECEPTACLES, place_relation

from icl_sim_node.core.layouts import HEADING_STEPS, LAYOUTS, Cell, Layout, get_layout
from icl_sim_node.core.objects import PLATE_HEIGHT, SEG_NAMES, SURFACE_HEIGHTS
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
    """The five primitive actions (ids fixed by DESIGN.md)."""

    FORWARD = 0
    LEFT = 1
    RIGHT = 2
    PICK = 3
    PLACE = 4


#: Action id -> lower-case name ("forward", "left", "right", "pick", "place").
ACTION_NAMES: dict[int, str] = {a.value: a.name.lower() for a in Action}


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
    """The whole discrete state: robot pose, held object, and ``(object, receptacle)`` placements
    (sorted)."""

    pose: Pose
    held: str | None = None
    placed: tuple[tuple[str, str], ...] = ()

    def receptacle_of(self, item: str) -> str | None:
        """Where ``item`` has been placed, or None."""
        return next((receptacle for placed, receptacle in self.placed if placed == item), None)


@dataclass(frozen=True)
class StepOutcome:
    """What one action did: ``event`` is moved, blocked, turned, picked, placed or failed."""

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
    """A dict that keeps its ``capacity`` most recently used entries (0 keeps none)."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._entries: OrderedDict[K, V] = OrderedDict()

    def get(self, key: K) -> V | None:
        """The entry for ``key`` (now most recent), or None."""
        value = self._entries.get(key)
        if value is not None:
            self._entries.move_to_end(key)
        return value

    def put(self, key: K, value: V) -> None:
        """Store ``value`` under ``key``, dropping the least recently used entry when full."""
        if self.capacity == 0:
            return
        self._entries[key] = value
        self._entries.move_to_end(key)
        if len(self._entries) > self.capacity:
            self._entries.popitem(last=False)

    def __len__(self) -> int:
        return len(self._entries)


def _point_to_rect(x: float, y: float, bounds: tuple[float, float, float, float]) -> float:
    xmin, ymin, xmax, ymax = bounds
    return math.hypot(max(xmin - x, 0.0, x - xmax), max(ymin - y, 0.0, y - ymax))


class KitchenWorld:
    """One kitchen layout: discrete robot state, actions, visibility and cached rendering."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self.layout: Layout = get_layout(self.config.layout)
        self._free = frozenset(self.layout.free_cells)
        self._homes: dict[str, Position] = {
            item: (*cell_centre(cell), SURFACE_HEIGHTS[self.layout.furniture_at(cell)])
            for item, cell in self.layout.item_cells.items()
        }
        self.scene = Scene(self.layout, self._homes)
        self._frames: LRUCache[WorldState, tuple[np.ndarray, np.ndarray]] = LRUCache(self.config.render_cache_size)
        self._visibility: LRUCache[WorldState, dict[str, VisibleObject]] = LRUCache(VISIBILITY_CACHE_SIZE)
        self._rng = random.Random(self.config.seed)
        self._state = self.reset()

    # --- the grid -------------------------------------------------------------------------
    def free_cells(self) -> list[Cell]:
        """Every floor cell the robot can stand on, sorted."""
        return list(self.layout.free_cells)

    def free_poses(self) -> list[Pose]:
        """Every pose the robot can take: each free cell with each of the four headings."""
        return [Pose(x, y, heading) for x, y in self.layout.free_cells for heading in range(4)]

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
        at home. ``seed`` reseeds the world's random generator first."""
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
        """Jump to ``state`` (its cell must be free and its objects in this layout)."""
        self._check_free(state.pose.cell)
        if state.held is not None and state.held not in PICKABLE:
            raise ValueError(f"held object {state.held!r} is not pickable; allowed: {', '.join(PICKABLE)}")
        for name in ([state.held] if state.held else []) + [name for pair in state.placed for name in pair]:
            self.check_object(name)
        self._state = state

    def step(self, action: int) -> StepOutcome:
        """Carry out one action (0 forward, 1 left, 2 right, 3 pick up, 4 place)."""
        self._state, outcome = self.transition(self._state, action)
        return outcome

    def transition(self, state: WorldState, action: int) -> tuple[WorldState, StepOutcome]:
        """The state after ``action`` in ``state``, and what happened (pure: changes nothing)."""
        action = check_action(action)
        if action == Action.FORWARD:
            ahead = state.pose.ahead()
            if ahead not in self._free:
                blocker = self.layout.furniture_at(ahead) or "wall"
                return state, StepOutcome(action, "blocked", reason=f"{blocker} ahead")
            return WorldState(Pose(*ahead, state.pose.heading), state.held, state.placed), StepOutcome(action, "moved")
        if action in (Action.LEFT, Action.RIGHT):
            pose = state.pose.turned(1 if action == Action.LEFT else -1)
            return WorldState(pose, state.held, state.placed), StepOutcome(action, "turned")
        if action == Action.PICK:
            return self._pick(state)
        return self._place(state)

    def _pick(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        if state.held is not None:
            return state, StepOutcome(Action.PICK, "failed", reason=f"hand full (holding {state.held})")
        reachable = [v for v in self.visible(state).values() if v.name in PICKABLE and v.distance <= REACH_DISTANCE]
        if not reachable:
            return state, StepOutcome(Action.PICK, "failed", reason=f"no pickable object visible within {REACH_DISTANCE} m")
        item = min(reachable, key=lambda v: (v.distance, -v.pixel_fraction, v.name)).name
        placed = tuple(pair for pair in state.placed if pair[0] != item)
        return WorldState(state.pose, item, placed), StepOutcome(Action.PICK, "picked", object=item)

    def _place(self, state: WorldState) -> tuple[WorldState, StepOutcome]:
        if state.held is None:
            return state, StepOutcome(Action.PLACE, "failed", reason="hand empty")
        reachable = [v.name for v in self.visible(state).values() if v.name in RECEPTACLES and v.distance <= REACH_DISTANCE]
        if not reachable:
            return state, StepOutcome(Action.PLACE, "failed", reason=f"no receptacle visible within {REACH_DISTANCE} m")
        x, y = cell_centre(state.pose.cell)
        receptacle = min(reachable, key=lambda r: (math.dist((x, y), self._place_spot(r)[:2]), r))
        placed = tuple(sorted(state.placed + ((state.held, receptacle),)))
        outcome = StepOutcome(Action.PLACE, "placed", object=state.held, receptacle=receptacle, relation=place_relation(receptacle))
        return WorldState(state.pose, None, placed), outcome

    # --- where things are -----------------------------------------------------------------
    def _place_spot(self, receptacle: str) -> Position:
        if receptacle == "fridge":
            (rect,) = self.layout.furniture["fridge"]
            xmin, ymin, xmax, ymax = rect_bounds(rect)
            return (xmin + xmax) / 2, (ymin + ymax) / 2, SURFACE_HEIGHTS["fridge"]
        if receptacle == "plate":
            x, y, z = self._homes["plate"]
            return x, y, z + PLATE_HEIGHT
        cell = self.layout.place_cell(receptacle)
        return (*cell_centre(cell), SURFACE_HEIGHTS[receptacle])

    def item_positions(self, state: WorldState) -> dict[str, Position | None]:
        """Where each item stands in ``state`` (None while held)."""
        positions: dict[str, Position | None] = dict(self._homes)
        positions.update({state.held: None} if state.held else {})
        for receptacle in {r for _, r in state.placed}:
            on_it = sorted(item for item, r in state.placed if r == receptacle)
            x, y, z = self._place_spot(receptacle)
            for slot, item in enumerate(on_it):
                dx, dy = SLOT_OFFSETS[slot % len(SLOT_OFFSETS)]
                positions[item] = (x + dx, y + dy, z + 0.12 * (slot // len(SLOT_OFFSETS)))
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
        """The visible objects of ``state`` by name (held object excluded), cached per state."""
        state = state or self._state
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
                                 held=state.held if show_held else None)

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
        """How many camera frames and visibility measurements are cached."""
        return {"frames": len(self._frames), "visibility": len(self._visibility)}

    def render_state(self, state: WorldState | Sequence) -> np.ndarray:
        """The camera frame of any state (a :class:`WorldState`, or a :meth:`state_key`, also
        after a JSON round trip) without going there."""
        return self._frame(state if isinstance(state, WorldState) else self.state_from_key(state))[0]

    # --- keys and ground truth ------------------------------------------------------------
    def state_key(self, state: WorldState | None = None) -> tuple:
        """Hashable key of a discrete state: ``(layout, x, y, heading, held or "", placed)``."""
        state = state or self._state
        pose = state.pose
        return self.layout.name, pose.x, pose.y, pose.heading, state.held or "", state.placed

    def state_from_key(self, key: Sequence) -> WorldState:
        """The state a :meth:`state_key` stands for (checked against this world)."""
        try:
            layout, x, y, heading, held, placed = key
            state = WorldState(Pose(int(x), int(y), int(heading)), held or None, tuple((str(a), str(b)) for a, b in placed))
        except (TypeError, ValueError) as error:
            raise ValueError(f"malformed state key {key!r}: {error}; expected (layout, x, y, heading, held, placed)") from None
        if layout != self.layout.name:
            raise ValueError(f"state key of layout {layout!r} given to a world of layout {self.layout.name!r}")
        self._check_free(state.pose.cell)
        return state

    def ground_truth(self, state: WorldState | None = None) -> dict[str, Any]:
        """JSON-able truth of a state: pose, held object, placements, visible objects (with pixel
        share, distance and centroid) and which of them are within reach."""
        state = state or self._state
        visible = self.visible(state)
        return {
            "layout": self.layout.name,
            "pose": state.pose.to_dict(),
            "position_m": list(cell_centre(state.pose.cell)),
            "heading_name": HEADING_NAMES[state.pose.heading],
            "held": state.held,
            "placed": [{"object": o, "receptacle": r, "relation": place_relation(r)} for o, r in state.placed],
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
