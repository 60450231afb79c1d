"""What every catalogue object looks like: its shape (visual parts), colour and segmentation id.

Names come from :mod:`icl_instruction_node.core.catalogue`; this module only adds appearance.
Items (pickable objects and the receptacles that stand on furniture like them: plate, cutting
board, fruit bowl, coffee machine) have a fixed shape; furniture is built to fit the footprint its
layout gives it. All parts are given in metres, relative to the object's base: the centre of the
surface it stands on (items) or of its floor footprint (furniture). Objects with a front (the
openables and the coffee machine) are built facing +x and turned to face the room.

Object states (:func:`state_tags`) are drawn as extra parts, shown only while the object's looks
hold the tag: a door over an openable's open front ("closed"), lit burners, running water or a lit
lamp ("on"), a disc of what a container holds ("water", "cereal", "milk") and brown spots
("dirty"). Without tags every object looks as it always did.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from icl_instruction_node.core.catalogue import (
    ALL_OBJECTS, OPENABLE, PICKABLE, POUR_TARGETS, RECEPTACLES, SUBSTANCES, TOGGLEABLE, WASHABLE,
)

#: Side of one grid cell (the robot's forward step), metres.
CELL_SIZE = 0.25
#: Segmentation id of everything that is not a catalogue object (floor, walls, robot, sky).
BACKGROUND_SEG_ID = 0
#: Segmentation id per catalogue object: 1..23 in catalogue order (the paper's 16 keep 1..16).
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
    "cabinet": 0.42,  # likewise
}
#: Furniture whose top can hold an item (the fridge and the cabinet hold things only inside).
ITEM_SURFACES: tuple[str, ...] = ("table", "countertop", "sink", "stove", "shelf")
#: Receptacles that stand on furniture like items do (each has a cell of its own in a layout).
ITEM_RECEPTACLES: tuple[str, ...] = ("plate", "cutting board", "fruit bowl", "coffee machine")
#: Everything a layout gives a cell: the pickable objects and the item receptacles.
ITEMS: tuple[str, ...] = PICKABLE + ITEM_RECEPTACLES
#: Objects whose front faces the room (``Layout.facing``): the openables and the coffee machine.
FRONTED: tuple[str, ...] = OPENABLE + ("coffee machine",)
#: Height of the plate's top above the surface it stands on.
PLATE_HEIGHT = 0.02
FRIDGE_HEIGHT = 1.5
#: Height of the cabinet's top: the countertop's, so that it fits in a counter run.
CABINET_HEIGHT = 0.85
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
#: A point relative to an object's base, metres.
Offset = tuple[float, float, float]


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
        size = self.size
        if self.geometry == "box" and quarter_turns % 2:
            size = (size[1], size[0], size[2])
        return replace(self, offset=turned_offset(self.offset, quarter_turns), size=size)


def turned_offset(offset: Offset, quarter_turns: int) -> Offset:
    """``offset`` rotated about the vertical axis by ``quarter_turns`` x 90° (counter-clockwise)."""
    angle = quarter_turns * math.pi / 2
    x, y, z = offset
    cos, sin = round(math.cos(angle)), round(math.sin(angle))
    return x * cos - y * sin, x * sin + y * cos, z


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
    "pot": (0.4, 0.45, 0.58, 1.0),
    "milk carton": (0.55, 0.8, 1.0, 1.0),
    "cereal box": (0.9, 0.15, 0.55, 1.0),
    "cabinet": (0.3, 0.5, 0.3, 1.0),
    "cutting board": (0.92, 0.82, 0.55, 1.0),
    "fruit bowl": (0.6, 0.88, 0.2, 1.0),
    "coffee machine": (0.5, 0.05, 0.2, 1.0),
}
#: Colours of the state parts.
DOOR_HANDLE_RGBA: RGBA = (0.35, 0.35, 0.38, 1.0)
BURNER_GLOW_RGBA: RGBA = (1.0, 0.18, 0.05, 1.0)
FLAME_RGBA: RGBA = (1.0, 0.72, 0.1, 1.0)
RUNNING_WATER_RGBA: RGBA = (0.1, 0.45, 1.0, 1.0)
LAMP_RGBA: RGBA = (0.2, 1.0, 0.25, 1.0)
DIRT_RGBA: RGBA = (0.22, 0.13, 0.03, 1.0)
SUBSTANCE_RGBA: dict[str, RGBA] = {
    "water": (0.2, 0.75, 1.0, 1.0),
    "cereal": (0.85, 0.6, 0.15, 1.0),
    "milk": (0.99, 0.99, 0.99, 1.0),
}


def _shade(rgba: RGBA, factor: float) -> RGBA:
    return (rgba[0] * factor, rgba[1] * factor, rgba[2] * factor, rgba[3])


#: Top of the cutting board and floor of the fruit bowl, above the surface they stand on.
BOARD_HEIGHT = 0.02
FRUIT_BOWL_FLOOR = 0.02
#: The coffee machine's spout: how far ahead of its base it pours, and the drip tray's top below it.
SPOUT_AHEAD, DRIP_TRAY_HEIGHT = 0.045, 0.012
#: Where objects placed on each item receptacle go, relative to its base (facing +x).
_PLACE_OFFSETS: dict[str, Offset] = {
    "plate": (0.0, 0.0, PLATE_HEIGHT),
    "cutting board": (0.0, 0.0, BOARD_HEIGHT),
    "fruit bowl": (0.0, 0.0, FRUIT_BOWL_FLOOR),
    "coffee machine": (SPOUT_AHEAD, 0.0, DRIP_TRAY_HEIGHT),
}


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
        "pot": (
            Part("cylinder", (0.09, 0.09), (0, 0, 0.045), colour),
            Part("cylinder", (0.095, 0.012), (0, 0, 0.084), dark),
            Part("box", (0.025, 0.012, 0.008), (0.115, 0, 0.075), dark),
            Part("box", (0.025, 0.012, 0.008), (-0.115, 0, 0.075), dark),
        ),
        "milk carton": (
            Part("box", (0.04, 0.04, 0.09), (0, 0, 0.09), colour),
            Part("box", (0.04, 0.012, 0.025), (0, 0, 0.205), (0.97, 0.97, 0.97, 1.0)),
        ),
        "cereal box": (
            Part("box", (0.07, 0.025, 0.12), (0, 0, 0.12), colour),
            Part("box", (0.05, 0.027, 0.06), (0, 0, 0.13), (0.98, 0.85, 0.3, 1.0)),
        ),
        "cutting board": (
            Part("box", (0.11, 0.075, BOARD_HEIGHT / 2), (0, 0, BOARD_HEIGHT / 2), colour),
            Part("box", (0.03, 0.025, BOARD_HEIGHT / 2), (0.135, 0, BOARD_HEIGHT / 2), _shade(colour, 0.85)),
        ),
        "fruit bowl": (
            Part("cylinder", (0.12, 0.05), (0, 0, 0.025), colour),
            Part("cylinder", (0.1, 0.01), (0, 0, 0.046), dark),
        ),
        "coffee machine": (  # facing +x: the body at the back, the spout over the drip tray in front
            Part("box", (0.1, 0.07, DRIP_TRAY_HEIGHT / 2), (0, 0, DRIP_TRAY_HEIGHT / 2), (0.15, 0.15, 0.15, 1.0)),
            Part("box", (0.045, 0.07, 0.15), (-0.055, 0, 0.15), colour),
            Part("box", (0.06, 0.06, 0.03), (0.01, 0, 0.27), colour),
            Part("cylinder", (0.012, 0.03), (SPOUT_AHEAD, 0, 0.225), (0.6, 0.6, 0.62, 1.0)),
        ),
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


def _counter(name: str, hx: float, hy: float) -> tuple[Part, ...]:
    """A box cabinet of the furniture's surface height with a slab top of its own colour."""
    top = SURFACE_HEIGHTS[name]
    body = Part("box", (hx, hy, (top - 0.03) / 2), (0, 0, (top - 0.03) / 2), _shade(COLOURS["countertop"], 0.85))
    return body, Part("box", (hx, hy, 0.015), (0, 0, top - 0.015), COLOURS[name])


def _sink(hx: float, hy: float) -> tuple[Part, ...]:
    basin = Part("box", (hx * 0.7, hy * 0.7, 0.006), (0, 0, SURFACE_HEIGHTS["sink"] + 0.002), (0.55, 0.85, 0.95, 1.0))
    tap = Part("cylinder", (0.015, 0.18), (0, 0, SURFACE_HEIGHTS["sink"] + 0.09), (0.8, 0.8, 0.85, 1.0))
    return _counter("sink", hx, hy) + (basin, tap)


def _running_water() -> tuple[Part, ...]:
    """The sink switched on: a spout off the tap's top, the stream under it and its pool in the basin."""
    top = SURFACE_HEIGHTS["sink"]
    return (
        Part("box", (0.025, 0.01, 0.008), (0.018, 0, top + 0.172), (0.8, 0.8, 0.85, 1.0)),
        Part("cylinder", (0.012, 0.15), (0.035, 0, top + 0.085), RUNNING_WATER_RGBA),
        Part("cylinder", (0.055, 0.006), (0.035, 0, top + 0.011), RUNNING_WATER_RGBA),
    )


def _burner_spots(hx: float, hy: float) -> list[tuple[float, float]]:
    """Burner centres: an even grid with one per cell along each side (at least 2 x 2)."""
    def along(half: float) -> list[float]:
        count = max(2, round(2 * half / CELL_SIZE))
        return [-half + 2 * half * (i + 0.5) / count for i in range(count)]

    return [(x, y) for x in along(hx) for y in along(hy)]


def _stove(hx: float, hy: float) -> tuple[Part, ...]:
    burner = (0.85, 0.12, 0.02, 1.0)
    burners = tuple(Part("cylinder", (0.045, 0.01), (x, y, SURFACE_HEIGHTS["stove"] + 0.004), burner)
                    for x, y in _burner_spots(hx, hy))
    return _counter("stove", hx, hy) + burners


def _lit_burners(hx: float, hy: float) -> tuple[Part, ...]:
    """The stove switched on: a glowing disc and a flame on every burner."""
    top = SURFACE_HEIGHTS["stove"]
    return tuple(part for x, y in _burner_spots(hx, hy) for part in (
        Part("cylinder", (0.052, 0.006), (x, y, top + 0.01), BURNER_GLOW_RGBA),
        Part("cylinder", (0.03, 0.03), (x, y, top + 0.025), FLAME_RGBA),
    ))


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


def _fronted(parts: tuple[Part, ...], facing: int) -> tuple[Part, ...]:
    """Parts built with their front towards +x, turned so that the front looks along ``facing``."""
    return tuple(part.turned(facing) for part in parts)


def _fridge(hx: float, hy: float) -> tuple[Part, ...]:
    """An open-fronted fridge (so that what is inside can be seen), its front towards +x."""
    colour, inner, wall = COLOURS["fridge"], (0.75, 0.82, 0.9, 1.0), 0.03
    height, shelf = FRIDGE_HEIGHT, SURFACE_HEIGHTS["fridge"]
    return (
        Part("box", (wall, hy, height / 2), (-hx + wall, 0, height / 2), colour),
        Part("box", (hx, wall, height / 2), (0, hy - wall, height / 2), colour),
        Part("box", (hx, wall, height / 2), (0, -hy + wall, height / 2), colour),
        Part("box", (hx, hy, wall), (0, 0, height - wall), colour),
        Part("box", (hx, hy, 0.1), (0, 0, 0.1), colour),
        Part("box", (hx - wall, hy - 2 * wall, 0.01), (0, 0, shelf - 0.01), inner),
        Part("box", (hx - wall, hy - 2 * wall, 0.01), (0, 0, 1.05), inner),
    )


def _cabinet(hx: float, hy: float) -> tuple[Part, ...]:
    """An open-fronted counter-height cabinet with one inner shelf, its front towards +x."""
    colour, inner, wall = COLOURS["cabinet"], (0.78, 0.72, 0.6, 1.0), 0.02
    height, shelf = CABINET_HEIGHT, SURFACE_HEIGHTS["cabinet"]
    return (
        Part("box", (wall, hy, height / 2), (-hx + wall, 0, height / 2), _shade(colour, 0.8)),
        Part("box", (hx, wall, height / 2), (0, hy - wall, height / 2), colour),
        Part("box", (hx, wall, height / 2), (0, -hy + wall, height / 2), colour),
        Part("box", (hx, hy, 0.015), (0, 0, height - 0.015), _shade(colour, 0.75)),
        Part("box", (hx, hy, 0.04), (0, 0, 0.04), colour),
        Part("box", (hx - wall, hy - 2 * wall, 0.01), (0, 0, shelf - 0.01), inner),
    )


def _door(name: str, hx: float, hy: float) -> tuple[Part, ...]:
    """The shut door over an openable's front (towards +x), with its handle."""
    height = FRIDGE_HEIGHT if name == "fridge" else CABINET_HEIGHT - 0.03
    # the panel stands a little proud of the walls' front edges, so that no face is shared
    panel = Part("box", (0.014, hy, height / 2), (hx + 0.004, 0, height / 2), _shade(COLOURS[name], 0.9))
    handle_z = 1.0 if name == "fridge" else height - 0.12
    handle = Part("box", (0.012, 0.015, 0.09), (hx + 0.03, 0.6 * hy, handle_z), DOOR_HANDLE_RGBA)
    return panel, handle


def furniture_parts(name: str, hx: float, hy: float, facing: int = 0) -> tuple[Part, ...]:
    """The parts of a furniture piece filling a ``2hx x 2hy`` footprint; ``facing`` (0..3) is the
    heading its front looks along (used by the openables: their open side)."""
    if facing % 2 and name in FRONTED:
        hx, hy = hy, hx  # built facing +x, then turned
    builders = {
        "table": lambda: _table(hx, hy),
        "countertop": lambda: _counter("countertop", hx, hy),
        "sink": lambda: _sink(hx, hy),
        "stove": lambda: _stove(hx, hy),
        "shelf": lambda: _shelf(hx, hy),
        "fridge": lambda: _fronted(_fridge(hx, hy), facing),
        "cabinet": lambda: _fronted(_cabinet(hx, hy), facing),
    }
    if name not in builders:
        raise ValueError(f"unknown furniture {name!r}; supported: {', '.join(builders)}")
    return builders[name]()


def item_parts(name: str, facing: int = 0) -> tuple[Part, ...]:
    """The parts of an item (a pickable object or an item receptacle), relative to the centre of
    its bottom; an item with a front (the coffee machine) is turned to look along ``facing``."""
    if name not in ITEMS:
        raise ValueError(f"unknown item {name!r}; supported: {', '.join(ITEMS)}")
    parts = _small_object_parts(name)
    return _fronted(parts, facing) if name in FRONTED else parts


def place_offset(receptacle: str, facing: int = 0) -> Offset:
    """Where objects placed on an item receptacle go, relative to its base: on the plate, the
    cutting board, the fruit bowl's floor, the coffee machine's drip tray under its spout (ahead
    of its body, which looks along ``facing``)."""
    if receptacle not in _PLACE_OFFSETS:
        raise ValueError(f"{receptacle!r} is not an item receptacle; supported: {', '.join(_PLACE_OFFSETS)}")
    offset = _PLACE_OFFSETS[receptacle]
    return turned_offset(offset, facing) if receptacle in FRONTED else offset


# --- state looks ---------------------------------------------------------------------------
#: The look tags of object states (``world.looks``): a shut door, switched on, dirty; the
#: substances (catalogue SUBSTANCES) are tags too.
CLOSED, ON, DIRTY = "closed", "on", "dirty"
#: Inner radius and rim height of each pour target: where the disc of what it holds is drawn.
_CONTAINER_TOPS: dict[str, tuple[float, float]] = {
    "cup": (0.036, 0.14), "mug": (0.043, 0.11), "pot": (0.082, 0.09), "bowl": (0.076, 0.061),
}
#: How far the disc of a container's contents stands above its rim (so that it shows from the side).
CONTENTS_PROUD = 0.012
DIRT_SPOT_RADIUS = 0.02
#: Where dirt spots sit on an object's largest part: (azimuth radians, height share -1..1).
_DIRT_SPOTS: tuple[tuple[float, float], ...] = ((0.3, 0.4), (1.9, -0.3), (3.4, 0.5), (4.9, -0.4), (1.1, 0.95))


def state_tags(name: str) -> tuple[str, ...]:
    """The look tags object ``name`` can show: "closed" (an openable), "on" (a toggleable), each
    substance (a pour target) and "dirty" (a washable object)."""
    if name not in ALL_OBJECTS:
        raise ValueError(f"unknown object {name!r}; supported: {', '.join(ALL_OBJECTS)}")
    return ((CLOSED,) * (name in OPENABLE) + (ON,) * (name in TOGGLEABLE)
            + SUBSTANCES * (name in POUR_TARGETS) + (DIRTY,) * (name in WASHABLE))


def _check_tag(name: str, tag: str) -> None:
    if tag not in state_tags(name):
        shown = ", ".join(state_tags(name)) or "none"
        raise ValueError(f"the {name} has no look {tag!r}; its looks: {shown}")


def _volume(part: Part) -> float:
    if part.geometry == "box":
        return 8 * part.size[0] * part.size[1] * part.size[2]
    if part.geometry == "cylinder":
        return math.pi * part.size[0] ** 2 * part.size[1]
    return 4 / 3 * math.pi * part.size[0] ** 3


def _dirt(parts: tuple[Part, ...]) -> tuple[Part, ...]:
    """Brown spots on the surface of the largest of ``parts``, round its side and near its top."""
    main = max(parts, key=_volume)
    x, y, z = main.offset
    spots = []
    for azimuth, share in _DIRT_SPOTS:
        cos, sin = math.cos(azimuth), math.sin(azimuth)
        if main.geometry == "sphere":
            radius = main.size[0]
            lift = share * math.pi / 2 * 0.6
            spot = (x + radius * cos * math.cos(lift), y + radius * sin * math.cos(lift), z + radius * math.sin(lift))
        elif main.geometry == "cylinder":
            radius, height = main.size
            spot = (x + radius * cos, y + radius * sin, z + share * height / 2)
        else:
            hx, hy, hz = main.size
            scale = 1 / max(abs(cos), abs(sin))  # onto the box's side
            spot = (x + hx * cos * scale, y + hy * sin * scale, z + share * hz)
        spots.append(Part("sphere", (DIRT_SPOT_RADIUS,), spot, DIRT_RGBA))
    return tuple(spots)


def _coffee_lamps() -> tuple[Part, ...]:
    """The coffee machine switched on (facing +x): a lamp on the front of its head, one low on its
    body beside the cup's place, and a lit strip along the drip tray (seen from close by)."""
    return (Part("box", (0.005, 0.035, 0.012), (0.073, 0, 0.27), LAMP_RGBA),
            Part("box", (0.005, 0.012, 0.02), (-0.007, 0.055, 0.09), LAMP_RGBA),
            Part("box", (0.004, 0.06, 0.006), (0.102, 0, 0.008), LAMP_RGBA))


def item_state_parts(name: str, tag: str, facing: int = 0) -> tuple[Part, ...]:
    """The extra parts item ``name`` shows while its looks hold ``tag`` (see :func:`state_tags`),
    relative to its base like :func:`item_parts`."""
    if name not in ITEMS:
        raise ValueError(f"unknown item {name!r}; supported: {', '.join(ITEMS)}")
    _check_tag(name, tag)
    if tag == ON:
        return _fronted(_coffee_lamps(), facing)
    if tag == DIRTY:
        return _dirt(_small_object_parts(name))
    radius, rim = _CONTAINER_TOPS[name]
    return (Part("cylinder", (radius, 2 * CONTENTS_PROUD), (0, 0, rim), SUBSTANCE_RGBA[tag]),)


def furniture_state_parts(name: str, tag: str, hx: float, hy: float, facing: int = 0) -> tuple[Part, ...]:
    """The extra parts furniture ``name`` (footprint ``2hx x 2hy``, front along ``facing``) shows
    while its looks hold ``tag``: the door of a shut openable, lit burners, running water."""
    if name not in FURNITURE:
        raise ValueError(f"unknown furniture {name!r}; supported: {', '.join(FURNITURE)}")
    _check_tag(name, tag)
    if name in FRONTED:
        if facing % 2:
            hx, hy = hy, hx
        return _fronted(_door(name, hx, hy), facing)
    return _lit_burners(hx, hy) if name == "stove" else _running_water()


FURNITURE: tuple[str, ...] = tuple(name for name in RECEPTACLES if name not in ITEM_RECEPTACLES)
