"""The PyBullet side of the world: builds a layout's bodies and renders camera frames.

PyBullet (DIRECT, ER_TINY_RENDERER) is used only to draw; the grid pose is the truth and no
physics runs. Bodies are visual-only multibodies; the segmentation mask is mapped from body
ids to the catalogue's segmentation ids of :mod:`icl_sim_node.core.objects`. Each look an object
can show (a door, lit burners, a filled cup, ...) is a body of its own, carrying the object's
segmentation id, built the first time a frame's looks name it and kept out of sight (at
``HIDDEN``) while they do not: unbuilt looks cost no rendering time.

PyBullet itself is imported when a scene first uses it (``pybullet``, a lazy module), not with this
module: a program that only imports the world (``icl <command> --help``, the parser, the CLI)
stays quick and prints no PyBullet banner.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from types import ModuleType
from typing import AbstractSet, Any, Mapping

import numpy as np

from icl_sim_node.core.layout_grid import WALL, Layout, Rect
from icl_sim_node.core.objects import (
    BACKGROUND_SEG_ID, CELL_SIZE, FLOOR_RGBA, FRONTED, ROBOT_RGBA, SEG_IDS, WALL_HEIGHT, WALL_RGBA,
    Part, furniture_parts, furniture_state_parts, item_parts, item_state_parts, state_tags,
)

#: Camera height above the floor (metres), downward pitch and vertical field of view (degrees).
CAMERA_HEIGHT = 0.9
CAMERA_PITCH_DEG = -20.0
FOV_DEG = 75.0
NEAR, FAR = 0.05, 12.0
LIGHT_DIRECTION = (0.4, 0.3, 1.0)
#: Where hidden bodies (the held object's spot in the room) are moved: far below the floor.
HIDDEN = (0.0, 0.0, -50.0)
#: Where the held object is shown in the camera frame: metres ahead, and angle below the axis.
HELD_DISTANCE, HELD_ANGLE_DEG = 0.42, 20.0
#: Thickness of the tinted skin on each room-facing face of a wall block that faces several sides.
WALL_SKIN = 0.004

Position = tuple[float, float, float]
#: The look tags of each object in a frame (``world.looks``); objects with none may be left out.
Looks = Mapping[str, AbstractSet[str]]


class _LazyModule:
    """A module imported at its first attribute access (``pybullet.connect`` imports PyBullet)."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attribute: str) -> Any:
        if self._module is None:
            self._module = importlib.import_module(self._name)
        return getattr(self._module, attribute)


#: PyBullet, imported when a scene first uses it.
pybullet: Any = _LazyModule("pybullet")
#: The geometry names of :class:`~icl_sim_node.core.objects.Part` -> PyBullet's shape constants.
_GEOMETRY = {"box": "GEOM_BOX", "cylinder": "GEOM_CYLINDER", "sphere": "GEOM_SPHERE"}


def cell_centre(cell: tuple[int, int]) -> tuple[float, float]:
    """Metric (x, y) of a grid cell's centre."""
    return (cell[0] + 0.5) * CELL_SIZE, (cell[1] + 0.5) * CELL_SIZE


def rect_bounds(rect: Rect) -> tuple[float, float, float, float]:
    """Metric ``(xmin, ymin, xmax, ymax)`` of a block of cells."""
    x0, y0, x1, y1 = rect
    return x0 * CELL_SIZE, y0 * CELL_SIZE, (x1 + 1) * CELL_SIZE, (y1 + 1) * CELL_SIZE


def _visual_body(client: int, parts: tuple[Part, ...], position: Position) -> int:
    shape = pybullet.createVisualShapeArray(
        shapeTypes=[getattr(pybullet, _GEOMETRY[p.geometry]) for p in parts],
        halfExtents=[list(p.size) if p.geometry == "box" else [0, 0, 0] for p in parts],
        radii=[p.size[0] if p.geometry != "box" else 0 for p in parts],
        lengths=[p.size[1] if p.geometry == "cylinder" else 0 for p in parts],
        visualFramePositions=[list(p.offset) for p in parts],
        rgbaColors=[list(p.rgba) for p in parts],
        physicsClientId=client,
    )
    return pybullet.createMultiBody(baseVisualShapeIndex=shape, basePosition=list(position), physicsClientId=client)


def _box(rgba: tuple[float, ...], bounds: tuple[float, float, float, float], z0: float, z1: float) -> tuple[Part, ...]:
    xmin, ymin, xmax, ymax = bounds
    return (Part("box", ((xmax - xmin) / 2, (ymax - ymin) / 2, (z1 - z0) / 2), (0, 0, (z0 + z1) / 2), rgba),)


def camera_matrices(x: float, y: float, heading: int) -> tuple[list[float], list[float]]:
    """View and projection matrices of the robot camera at metric (x, y) facing ``heading``."""
    yaw = heading * math.pi / 2
    pitch = math.radians(CAMERA_PITCH_DEG)
    eye = [x, y, CAMERA_HEIGHT]
    target = [x + math.cos(yaw) * math.cos(pitch), y + math.sin(yaw) * math.cos(pitch), CAMERA_HEIGHT + math.sin(pitch)]
    view = pybullet.computeViewMatrix(eye, target, [0, 0, 1])
    projection = pybullet.computeProjectionMatrixFOV(FOV_DEG, 1.0, NEAR, FAR)
    return view, projection


def _capture(client: int, size: int, view: list[float], projection: list[float]) -> tuple[np.ndarray, np.ndarray]:
    _, _, rgba, _, seg = pybullet.getCameraImage(
        size, size, view, projection, renderer=pybullet.ER_TINY_RENDERER, shadow=0,
        lightDirection=list(LIGHT_DIRECTION), physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(size, size, 4)[:, :, :3]
    return np.ascontiguousarray(rgb), np.asarray(seg, dtype=np.int64).reshape(size, size)


class HeldSprites:
    """Pictures of each item as held in front of the camera, drawn over the frame (cached).

    Rendered once per (item, look tags, size) in a PyBullet client of their own, so that the held
    object is never hidden by furniture the robot stands next to.
    """

    def __init__(self) -> None:
        self._client: int | None = None
        self._bodies: dict[tuple[str, frozenset[str]], int] = {}
        self._sprites: dict[tuple[str, frozenset[str], int], tuple[np.ndarray, np.ndarray]] = {}

    def get(self, item: str, size: int, tags: AbstractSet[str] = frozenset()) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb, mask)`` of ``item`` held, showing the looks ``tags``, at ``size`` x ``size``."""
        look = (item, frozenset(tags))
        key = (*look, size)
        if key not in self._sprites:
            if self._client is None:
                self._client = pybullet.connect(pybullet.DIRECT)
            if look not in self._bodies:
                parts = item_parts(item) + tuple(part for tag in sorted(look[1]) for part in item_state_parts(item, tag))
                self._bodies[look] = _visual_body(self._client, parts, self._held_position())
            for shown, body in self._bodies.items():
                position = self._held_position() if shown == look else HIDDEN
                pybullet.resetBasePositionAndOrientation(body, position, (0, 0, 0, 1), physicsClientId=self._client)
            rgb, seg = _capture(self._client, size, *camera_matrices(0.0, 0.0, 0))
            self._sprites[key] = (rgb, seg == self._bodies[look])
        return self._sprites[key]

    @staticmethod
    def _held_position() -> Position:
        """Base of a held item: ``HELD_DISTANCE`` ahead, ``HELD_ANGLE_DEG`` below the camera axis."""
        drop = HELD_DISTANCE * math.tan(math.radians(HELD_ANGLE_DEG - CAMERA_PITCH_DEG))
        return HELD_DISTANCE, 0.0, CAMERA_HEIGHT - drop - 0.06

    def close(self) -> None:
        """Disconnect the sprite client."""
        if self._client is not None:
            pybullet.disconnect(self._client)
            self._client = None


def _wall_parts(layout: Layout, rect: Rect) -> tuple[Part, ...]:
    """A wall block, tinted by the side of the room it stands on (the side its room-facing face
    looks away from: a wall with the room to its south is the north wall). A block facing the
    room on several sides (the corner an L-shaped room loses) is grey, with a tinted skin
    (``WALL_SKIN`` thick, just outside) on each of those faces."""
    x0, y0, x1, y1 = rect
    faces = {  # wall side name -> the cells beyond that face
        "north": [(x, y0 - 1) for x in range(x0, x1 + 1)], "south": [(x, y1 + 1) for x in range(x0, x1 + 1)],
        "east": [(x0 - 1, y) for y in range(y0, y1 + 1)], "west": [(x1 + 1, y) for y in range(y0, y1 + 1)],
    }
    room_sides = [side for side, cells in faces.items() if any(layout.symbol(cell) != WALL for cell in cells)]
    bounds = rect_bounds(rect)
    half = ((bounds[2] - bounds[0]) / 2, (bounds[3] - bounds[1]) / 2)
    if len(room_sides) == 1:
        return _box(WALL_RGBA[room_sides[0]], (-half[0], -half[1], half[0], half[1]), 0.0, WALL_HEIGHT)
    z = WALL_HEIGHT / 2
    skins = {
        "north": Part("box", (half[0], WALL_SKIN / 2, z), (0, -half[1] - WALL_SKIN / 2, z), WALL_RGBA["north"]),
        "south": Part("box", (half[0], WALL_SKIN / 2, z), (0, half[1] + WALL_SKIN / 2, z), WALL_RGBA["south"]),
        "east": Part("box", (WALL_SKIN / 2, half[1], z), (-half[0] - WALL_SKIN / 2, 0, z), WALL_RGBA["east"]),
        "west": Part("box", (WALL_SKIN / 2, half[1], z), (half[0] + WALL_SKIN / 2, 0, z), WALL_RGBA["west"]),
    }
    inner = _box(WALL_RGBA["inner"], (-half[0], -half[1], half[0], half[1]), 0.0, WALL_HEIGHT)
    return inner + tuple(skins[side] for side in room_sides)


@dataclass
class _LookBody:
    """One look of one object: its parts on a furniture block, or on an item it follows around."""

    parts: tuple[Part, ...]
    fixed: Position | None  # a furniture block's base; None: the item's current position
    body: int = -1  # not built yet
    at: Position = HIDDEN


class Scene:
    """A layout built in its own PyBullet DIRECT client."""

    def __init__(self, layout: Layout, item_positions: Mapping[str, Position]) -> None:
        self.layout = layout
        self.client = pybullet.connect(pybullet.DIRECT)
        self._item_bodies: dict[str, int] = {}
        self._item_at: dict[str, Position] = {}
        self._looks: dict[tuple[str, str], list[_LookBody]] = {}
        seg_of_body: dict[int, int] = {}
        self._build_room()
        for name, rects in layout.furniture.items():
            for rect in rects:
                facing = layout.facing(rect) if name in FRONTED else 0
                xmin, ymin, xmax, ymax = rect_bounds(rect)
                half, base = ((xmax - xmin) / 2, (ymax - ymin) / 2), ((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0)
                seg_of_body[_visual_body(self.client, furniture_parts(name, *half, facing), base)] = SEG_IDS[name]
                for tag in state_tags(name):
                    look = _LookBody(furniture_state_parts(name, tag, *half, facing), base)
                    self._looks.setdefault((name, tag), []).append(look)
        for name, position in item_positions.items():
            facing = layout.item_facing(name) if name in FRONTED else 0
            body = _visual_body(self.client, item_parts(name, facing), position)
            self._item_bodies[name], self._item_at[name] = body, position
            seg_of_body[body] = SEG_IDS[name]
            for tag in state_tags(name):
                self._looks[(name, tag)] = [_LookBody(item_state_parts(name, tag, facing), None)]
        self._robot = _visual_body(self.client, (
            Part("cylinder", (0.1, 0.6), (0, 0, 0.3), ROBOT_RGBA),
            Part("box", (0.04, 0.05, 0.04), (-0.07, 0, CAMERA_HEIGHT), ROBOT_RGBA),
        ), (0.0, 0.0, 0.0))
        count = pybullet.getNumBodies(physicsClientId=self.client)
        self._seg_lookup = np.full(count + 1, BACKGROUND_SEG_ID, dtype=np.uint8)
        for body, seg_id in seg_of_body.items():
            self._seg_lookup[body + 1] = seg_id
        self._sprites = HeldSprites()

    def _build_room(self) -> None:
        layout = self.layout
        floor = rect_bounds((0, 0, layout.width - 1, layout.height - 1))
        _visual_body(self.client, _box(FLOOR_RGBA, floor, -0.02, 0.0), ((floor[0] + floor[2]) / 2, (floor[1] + floor[3]) / 2, 0))
        for rect in layout.walls:
            bounds = rect_bounds(rect)
            centre = ((bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2, 0.0)
            _visual_body(self.client, _wall_parts(layout, rect), centre)

    def render(self, x: float, y: float, heading: int, items: Mapping[str, Position | None], size: int,
               held: str | None = None, looks: Looks | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb uint8 HxWx3, seg uint8 HxW)`` from the robot camera at metric (x, y, heading).

        ``items`` gives each item's position (None = not in the room, e.g. while held); ``held``,
        if given, is drawn in the lower part of the frame, over everything; ``looks`` gives the
        look tags each object shows (:func:`icl_sim_node.core.objects.state_tags`; none: every
        object as built). An object or tag this scene cannot show is a ValueError naming it.
        """
        looks = looks or {}
        self._check_looks(looks)
        pybullet.resetBasePositionAndOrientation(self._robot, (x, y, 0.0), pybullet.getQuaternionFromEuler(
            (0, 0, heading * math.pi / 2)), physicsClientId=self.client)
        for name, position in items.items():
            target = HIDDEN if position is None else position
            if self._item_at[name] != target:
                self._put(self._item_bodies[name], target)
                self._item_at[name] = target
        for (name, tag), bodies in self._looks.items():
            shown = tag in looks.get(name, ())
            for look in bodies:
                if shown and look.body < 0:
                    self._build_look(name, look)
                target = (self._item_at[name] if look.fixed is None else look.fixed) if shown else HIDDEN
                if look.body >= 0 and look.at != target:
                    self._put(look.body, target)
                    look.at = target
        rgb, raw = _capture(self.client, size, *camera_matrices(x, y, heading))
        seg = self._seg_lookup[raw + 1]
        if held is not None:
            sprite, mask = self._sprites.get(held, size, looks.get(held, frozenset()))
            rgb[mask] = sprite[mask]
            seg[mask] = SEG_IDS[held]
        return rgb, seg

    def _build_look(self, name: str, look: _LookBody) -> None:
        """Build the body of one look of ``name`` (out of sight), segmented as ``name``."""
        look.body = _visual_body(self.client, look.parts, HIDDEN)
        if look.body + 1 >= self._seg_lookup.size:
            grown = np.full(2 * (look.body + 2), BACKGROUND_SEG_ID, dtype=np.uint8)
            grown[:self._seg_lookup.size] = self._seg_lookup
            self._seg_lookup = grown
        self._seg_lookup[look.body + 1] = SEG_IDS[name]

    def _put(self, body: int, position: Position) -> None:
        pybullet.resetBasePositionAndOrientation(body, position, (0, 0, 0, 1), physicsClientId=self.client)

    def _check_looks(self, looks: Looks) -> None:
        """A ValueError unless every object of ``looks`` is in this scene and can show its tags."""
        for name, tags in looks.items():
            if name not in self.layout.objects:
                raise ValueError(f"looks name {name!r}, which layout {self.layout.name!r} does not have; "
                                 f"present: {', '.join(self.layout.objects)}")
            if isinstance(tags, str) or not isinstance(tags, AbstractSet):
                raise ValueError(f"the looks of the {name} must be a set of tags, got {tags!r}")
            unknown = sorted(set(tags) - set(state_tags(name)))
            if unknown:
                raise ValueError(f"the {name} has no look {unknown[0]!r}; its looks: {', '.join(state_tags(name)) or 'none'}")

    def close(self) -> None:
        """Disconnect the PyBullet clients."""
        if self.client >= 0:
            pybullet.disconnect(self.client)
            self.client = -1
        self._sprites.close()
