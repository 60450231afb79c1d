"""What every catalogue object looks like: its shape (visual parts), colour and segmentation id.

Names come from :mod:`icl_instruction_node.core.catalogue`; this module only adds appearance.
Small (pickable) objects and the plate have a fixed shape; furniture is built to fit the
footprint its layout gives it. All parts are given in metres, relative to the object's base:
the centre of the surface it stands on (small objects) or of its floor footprint (furniture).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE, RECEPTACLES

#: Side of one grid cell (the robot's forward step), metres.
CELL_SIZE = 0.25
#: Segmentation id of everything that is not a catalogue object (floor, walls, robot, sky).
BACKGROUND_SEG_ID = 0
#: Segmentation id per catalogue object: 1..16 in catalogue order.
SEG_IDS: dict[str, int] = {name: index + 1 for index, name in enumerate(ALL_OBJECTS)}
#: Catalogue name per segmentation id (the inverse of :data:`SEG_IDS`).
SEG_NAMES: dict[int, str] = {seg_id: name for name, seg_id in SEG_IDS.items()}

#: Height of the surface objects stand on, per furniture piece (metres above the floor).
SURFACE_HEIGHTS: dict[str, float] = {
    "table": 0.75,
    "countertop": 0.85,
    "sink": 0.85,
    "stove": 0.85,
    "shelf": 0.7,
    "fridge": 0.56,  # the inner shelf a placed object rests on
}
#: Furniture whose top can hold an item (the fridge holds things only inside).
ITEM_SURFACES: tuple[str, ...] = ("table", "countertop", "sink", "stove", "shelf")
#: Height of the plate's top above the surface it stands on.
PLATE_HEIGHT = 0.02
FRIDGE_HEIGHT = 1.5
WALL_HEIGHT = 1.2
FLOOR_RGBA = (0.78, 0.74, 0.68, 1.0)
#: Wall colour by side of the room, so that the robot can tell which way it faces.
WALL_RGBA: dict[str, tuple[float, float, float, float]] = {
    "north": (0.93, 0.90, 0.80, 1.0),
    "south": (0.80, 0.88, 0.93, 1.0),
    "east": (0.90, 0.82, 0.86, 1.0),
    "west": (0.83, 0.92, 0.82, 1.0),
    "inner": (0.85, 0.85, 0.85, 1.0),
}
ROBOT_RGBA = (0.25, 0.3, 0.35, 1.0)

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class Part:
    """One primitive visual shape of an object.

    ``size`` is ``(hx, hy, hz)`` half extents for a box, ``(radius, height)`` for a cylinder
    and ``(radius,)`` for a sphere; ``offset`` is the part's centre relative to the object's base.
    """

    geometry: str
    size: tuple[float, ...]
    offset: tuple[float, float, float]
    rgba: RGBA

    def turned(self, quarter_turns: int) -> "Part":
        """The part rotated about the vertical axis through the base by ``quarter_turns`` x 90°."""
        angle = quarter_turns * math.pi / 2
        x, y, z = self.offset
        cos, sin = round(math.cos(angle)), round(math.sin(angle))
        offset = (x * cos - y * sin, x * sin + y * cos, z)
        size = self.size
        if self.geometry == "box" and quarter_turns % 2:
            size = (size[1], size[0], size[2])
        return replace(self, offset=offset, size=size)


#: The main colour of each object (used for the top-down map too); all distinct.
COLOURS: dict[str, RGBA] = {
    "bowl": (0.15, 0.4, 0.95, 1.0),
    "bread": (0.85, 0.6, 0.3, 1.0),
    "vase": (0.6, 0.2, 0.75, 1.0),
    "apple": (0.9, 0.08, 0.08, 1.0),
    "potato": (0.45, 0.33, 0.12, 1.0),
    "ladle": (0.72, 0.74, 0.8, 1.0),
    "mug": (1.0, 0.85, 0.05, 1.0),
    "cup": (0.1, 0.8, 0.35, 1.0),
    "kettle": (1.0, 0.45, 0.05, 1.0),
    "fridge": (0.9, 0.95, 1.0, 1.0),
    "table": (0.55, 0.33, 0.15, 1.0),
    "countertop": (0.62, 0.6, 0.55, 1.0),
    "sink": (0.2, 0.65, 0.75, 1.0),
    "shelf": (0.32, 0.18, 0.08, 1.0),
    "stove": (0.12, 0.12, 0.12, 1.0),
    "plate": (0.98, 0.97, 0.92, 1.0),
}


def _shade(rgba: RGBA, factor: float) -> RGBA:
    return (rgba[0] * factor, rgba[1] * factor, rgba[2] * factor, rgba[3])


def _small_object_parts(name: str) -> tuple[Part, ...]:
    colour = COLOURS[name]
    dark = _shade(colour, 0.7)
    shapes: dict[str, tuple[Part, ...]] = {
        "bowl": (Part("cylinder", (0.1, 0.06), (0, 0, 0.03), colour), Part("cylinder", (0.08, 0.01), (0, 0, 0.056), dark)),
        "bread": (Part("box", (0.11, 0.055, 0.045), (0, 0, 0.045), colour), Part("box", (0.1, 0.045, 0.01), (0, 0, 0.09), dark)),
        "vase": (Part("cylinder", (0.06, 0.18), (0, 0, 0.09), colour), Part("cylinder", (0.035, 0.1), (0, 0, 0.22), dark)),
        "apple": (Part("sphere", (0.06,), (0, 0, 0.06), colour), Part("cylinder", (0.008, 0.03), (0, 0, 0.125), (0.3, 0.2, 0.05, 1.0))),
        "potato": (Part("sphere", (0.05,), (-0.03, 0, 0.05), colour), Part("sphere", (0.045,), (0.035, 0.01, 0.045), dark)),
        "ladle": (Part("box", (0.12, 0.015, 0.012), (0.04, 0, 0.05), colour), Part("sphere", (0.045,), (-0.09, 0, 0.045), dark)),
        "mug": (Part("cylinder", (0.05, 0.11), (0, 0, 0.055), colour), Part("box", (0.015, 0.025, 0.035), (0.06, 0, 0.06), dark)),
        "cup": (Part("cylinder", (0.035, 0.14), (0, 0, 0.07), colour), Part("cylinder", (0.042, 0.02), (0, 0, 0.13), dark)),
        "kettle": (
            Part("cylinder", (0.08, 0.15), (0, 0, 0.075), colour),
            Part("box", (0.05, 0.012, 0.012), (0.1, 0, 0.1), dark),
            Part("cylinder", (0.03, 0.03), (0, 0, 0.165), dark),
        ),
        "plate": (Part("cylinder", (0.11, PLATE_HEIGHT), (0, 0, PLATE_HEIGHT / 2), colour),),
    }
    return shapes[name]


def _table(hx: float, hy: float) -> tuple[Part, ...]:
    colour = COLOURS["table"]
    top = SURFACE_HEIGHTS["table"]
    legs = tuple(
        Part("cylinder", (0.025, top - 0.05), (sx * (hx - 0.05), sy * (hy - 0.05), (top - 0.05) / 2), _shade(colour, 0.6))
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    return (Part("box", (hx, hy, 0.025), (0, 0, top - 0.025), colour),) + legs


def _cabinet(name: str, hx: float, hy: float) -> tuple[Part, ...]:
    """A box cabinet of the furniture's surface height with a slab top of its own colour."""
    top = SURFACE_HEIGHTS[name]
    body = Part("box", (hx, hy, (top - 0.03) / 2), (0, 0, (top - 0.03) / 2), _shade(COLOURS["countertop"], 0.85))
    return body, Part("box", (hx, hy, 0.015), (0, 0, top - 0.015), COLOURS[name])


def _sink(hx: float, hy: float) -> tuple[Part, ...]:
    basin = Part("box", (hx * 0.7, hy * 0.7, 0.006), (0, 0, SURFACE_HEIGHTS["sink"] + 0.002), (0.55, 0.85, 0.95, 1.0))
    tap = Part("cylinder", (0.015, 0.18), (0, 0, SURFACE_HEIGHTS["sink"] + 0.09), (0.8, 0.8, 0.85, 1.0))
    return _cabinet("sink", hx, hy) + (basin, tap)


def _stove(hx: float, hy: float) -> tuple[Part, ...]:
    burner = (0.85, 0.12, 0.02, 1.0)
    burners = tuple(
        Part("cylinder", (0.045, 0.01), (sx * hx / 2, sy * hy / 2, SURFACE_HEIGHTS["stove"] + 0.004), burner)
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    return _cabinet("stove", hx, hy) + burners


def _shelf(hx: float, hy: float) -> tuple[Part, ...]:
    colour = COLOURS["shelf"]
    top = SURFACE_HEIGHTS["shelf"]
    boards = tuple(Part("box", (hx, hy, 0.015), (0, 0, z), colour) for z in (0.02, top / 2, top - 0.015))
    along_x = hx >= hy
    ends = tuple(
        Part("box", (0.015, hy, top / 2) if along_x else (hx, 0.015, top / 2),
             (s * (hx - 0.015), 0, top / 2) if along_x else (0, s * (hy - 0.015), top / 2), _shade(colour, 0.8))
        for s in (-1, 1)
    )
    return boards + ends


def _fridge(hx: float, hy: float, facing: int) -> tuple[Part, ...]:
    """An open-fronted fridge (so that what is inside can be seen), its front facing ``facing``."""
    if facing % 2:
        hx, hy = hy, hx  # build facing +x, then turn
    colour, inner, wall = COLOURS["fridge"], (0.75, 0.82, 0.9, 1.0), 0.03
    height, shelf = FRIDGE_HEIGHT, SURFACE_HEIGHTS["fridge"]
    parts = (
        Part("box", (wall, hy, height / 2), (-hx + wall, 0, height / 2), colour),
        Part("box", (hx, wall, height / 2), (0, hy - wall, height / 2), colour),
        Part("box", (hx, wall, height / 2), (0, -hy + wall, height / 2), colour),
        Part("box", (hx, hy, wall), (0, 0, height - wall), colour),
        Part("box", (hx, hy, 0.1), (0, 0, 0.1), colour),
        Part("box", (hx - wall, hy - 2 * wall, 0.01), (0, 0, shelf - 0.01), inner),
        Part("box", (hx - wall, hy - 2 * wall, 0.01), (0, 0, 1.05), inner),
    )
    return tuple(part.turned(facing) for part in parts)


def furniture_parts(name: str, hx: float, hy: float, facing: int = 0) -> tuple[Part, ...]:
    """The parts of a furniture piece filling a ``2hx x 2hy`` footprint; ``facing`` (0..3) is the
    heading its open side looks along (used by the fridge)."""
    builders = {
        "table": lambda: _table(hx, hy),
        "countertop": lambda: _cabinet("countertop", hx, hy),
        "sink": lambda: _sink(hx, hy),
        "stove": lambda: _stove(hx, hy),
        "shelf": lambda: _shelf(hx, hy),
        "fridge": lambda: _fridge(hx, hy, facing),
    }
    if name not in builders:
        raise ValueError(f"unknown furniture {name!r}; supported: {', '.join(builders)}")
    return builders[name]()


def item_parts(name: str) -> tuple[Part, ...]:
    """The parts of a pickable object or the plate, relative to the centre of its bottom."""
    if name not in PICKABLE and name != "plate":
        raise ValueError(f"unknown item {name!r}; supported: {', '.join(PICKABLE + ('plate',))}")
    return _small_object_parts(name)


FURNITURE: tuple[str, ...] = tuple(name for name in RECEPTACLES if name != "plate")
