"""Table I's objects and the looks of object states: drawn so that one frame shows the progress.

Every look tag an object can show changes the pixels of a frame that shows the object, and
dropping it gives back the frame without it exactly; a shut door hides what is inside; the held
sprite shows the held object's looks; the new objects have colours and segmentation ids of their
own; the full kitchens hold all 23 objects with the paper's items where they were.
"""
from __future__ import annotations

import itertools
import math
from typing import Iterator

import numpy as np
import pytest

from icl_instruction_node.core.catalogue import (
    ALL_OBJECTS, PAPER_PICKABLE, PAPER_RECEPTACLES, TABLE1_PICKABLE, TABLE1_RECEPTACLES,
)
from icl_sim_node.core.layout_grid import HEADING_STEPS, Layout
from icl_sim_node.core.layouts import KITCHEN_LAYOUTS, LAYOUTS, get_layout
from icl_sim_node.core.objects import (
    COLOURS, FRONTED, FURNITURE, ITEM_RECEPTACLES, SEG_IDS, furniture_parts, furniture_state_parts, item_state_parts,
    place_offset, state_tags,
)
from icl_sim_node.core.scene import Looks, cell_centre
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState

SIZE = 64
#: Pixels of a 64 x 64 frame an object must cover for the frame to show it.
SHOWN_PIXELS = 40
LOOKS = [(name, tag) for name in ALL_OBJECTS for tag in state_tags(name)]


@pytest.fixture(scope="module")
def kitchen() -> Iterator[KitchenWorld]:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=SIZE, render_cache_size=0)) as world:
        yield world


def _frame(world: KitchenWorld, pose: Pose, looks: Looks | None = None, held: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    x, y = cell_centre(pose.cell)
    items = world.item_positions(WorldState(pose, held))
    return world.scene.render(x, y, pose.heading, items, SIZE, held=held, looks=looks)


def _cells(layout: Layout, name: str) -> list[tuple[int, int]]:
    if name in layout.item_cells:
        return [layout.item_cells[name]]
    return [(x, y) for x0, y0, x1, y1 in layout.furniture[name] for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)]


def _showing(world: KitchenWorld, name: str) -> Pose:
    """The first pose, nearest first, facing a cell of ``name`` and showing it in its frame."""
    free = set(world.free_cells())
    for distance, (x, y), (heading, (dx, dy)) in itertools.product((1, 2, 3), _cells(world.layout, name),
                                                                   enumerate(HEADING_STEPS)):
        cell = (x - distance * dx, y - distance * dy)
        if cell in free:
            pose = Pose(*cell, heading)
            if np.count_nonzero(_frame(world, pose)[1] == SEG_IDS[name]) >= SHOWN_PIXELS:
                return pose
    raise AssertionError(f"no pose shows the {name}")


@pytest.mark.parametrize(("name", "tag"), LOOKS, ids=[f"{name}-{tag}" for name, tag in LOOKS])
def test_each_look_changes_a_frame_of_its_object_and_dropping_it_restores_the_frame(
        kitchen: KitchenWorld, name: str, tag: str) -> None:
    pose = _showing(kitchen, name)
    plain_rgb, plain_seg = _frame(kitchen, pose)
    rgb, seg = _frame(kitchen, pose, {name: frozenset({tag})})
    assert np.count_nonzero(np.any(rgb != plain_rgb, axis=2)) >= 4, f"the {name} looks the same {tag}"
    assert set(np.unique(seg[np.any(rgb != plain_rgb, axis=2)])) <= {SEG_IDS[name], *set(np.unique(plain_seg))}
    for looks in (None, {}, {name: frozenset()}):
        again_rgb, again_seg = _frame(kitchen, pose, looks)
        assert np.array_equal(again_rgb, plain_rgb) and np.array_equal(again_seg, plain_seg)


def test_a_closed_fridge_hides_the_milk_carton_inside_and_opening_it_shows_it_again(kitchen: KitchenWorld) -> None:
    assert kitchen.layout.item_containers["milk carton"] == "fridge"
    pose = _showing(kitchen, "milk carton")
    _, seg = _frame(kitchen, pose)
    _, closed = _frame(kitchen, pose, {"fridge": frozenset({"closed"})})
    assert SEG_IDS["milk carton"] in seg and SEG_IDS["milk carton"] not in closed
    assert np.count_nonzero(closed == SEG_IDS["fridge"]) > np.count_nonzero(seg == SEG_IDS["fridge"])
    assert np.array_equal(_frame(kitchen, pose)[1], seg)


def test_a_look_follows_its_item_and_the_held_sprite_shows_the_held_items_looks(kitchen: KitchenWorld) -> None:
    pose = _showing(kitchen, "cup")
    water = {"cup": frozenset({"water"})}
    plain, _ = _frame(kitchen, pose, held="cup")
    filled, seg = _frame(kitchen, pose, water, held="cup")
    changed = np.any(filled != plain, axis=2)
    assert changed.any() and set(np.unique(seg[changed])) == {SEG_IDS["cup"]}
    in_room, _ = _frame(kitchen, pose, water)
    assert not np.array_equal(in_room, _frame(kitchen, pose)[0])  # the cup at home shows its water
    assert np.array_equal(_frame(kitchen, pose, held="cup")[0], plain)  # the cached plain sprite is untouched
    dirty_and_filled, _ = _frame(kitchen, pose, {"cup": frozenset({"water", "dirty"})}, held="cup")
    assert not np.array_equal(dirty_and_filled, filled)


def test_the_new_objects_have_their_own_colour_segmentation_id_and_shape() -> None:
    assert [SEG_IDS[name] for name in PAPER_PICKABLE + PAPER_RECEPTACLES] == list(range(1, 17))
    assert [SEG_IDS[name] for name in TABLE1_PICKABLE + TABLE1_RECEPTACLES] == list(range(17, 24))
    for new in TABLE1_PICKABLE + TABLE1_RECEPTACLES:
        nearest = min(math.dist(COLOURS[new][:3], COLOURS[other][:3]) for other in ALL_OBJECTS if other != new)
        assert nearest >= 0.25, new
    assert furniture_parts("cabinet", 0.25, 0.125) != furniture_parts("countertop", 0.25, 0.125)


def test_old_stoves_keep_their_burners_and_a_longer_stove_gets_one_pair_per_cell() -> None:
    def burners(hx: float, hy: float) -> list[tuple[float, float]]:
        return [part.offset[:2] for part in furniture_parts("stove", hx, hy) if part.geometry == "cylinder"]

    assert burners(0.25, 0.125) == [(-0.125, -0.0625), (-0.125, 0.0625), (0.125, -0.0625), (0.125, 0.0625)]
    assert burners(0.125, 0.125) == [(-0.0625, -0.0625), (-0.0625, 0.0625), (0.0625, -0.0625), (0.0625, 0.0625)]
    assert [x for x, _ in burners(0.375, 0.125)[::2]] == [-0.25, 0.0, 0.25]
    assert len(furniture_state_parts("stove", "on", 0.375, 0.125)) == 2 * 6  # a glow and a flame per burner


#: The paper's items of each full kitchen, where they stood before Table I (the apple's cell now
#: holds the fruit bowl it sits in).
PAPER_ITEMS: dict[str, dict[str, tuple[int, int]]] = {
    "kitchen": {"bowl": (2, 1), "ladle": (11, 1), "kettle": (8, 1), "vase": (1, 6), "bread": (8, 7), "potato": (9, 7),
                "cup": (10, 7), "apple": (8, 6), "mug": (10, 6), "plate": (11, 6)},
    "galley": {"kettle": (12, 1), "ladle": (9, 1), "bread": (7, 5), "apple": (8, 5), "cup": (9, 6), "potato": (7, 7),
               "plate": (9, 7), "vase": (2, 12), "mug": (4, 12), "bowl": (3, 16)},
    "island": {"vase": (2, 1), "kettle": (11, 1), "bowl": (8, 6), "ladle": (10, 7), "mug": (9, 6), "bread": (12, 10),
               "apple": (13, 10), "potato": (14, 11), "cup": (12, 11), "plate": (14, 10)},
}


@pytest.mark.parametrize("name", KITCHEN_LAYOUTS)
def test_full_kitchens_hold_table1_objects_around_the_paper_items(name: str) -> None:
    layout = LAYOUTS[name]
    assert set(layout.objects) == set(ALL_OBJECTS) and len(layout.objects) == 23
    assert dict(layout.item_containers) == {"apple": "fruit bowl", "milk carton": "fridge"}
    assert {item: layout.item_cells[item] for item in PAPER_ITEMS[name]} == {
        item: layout.to_cell(*cell) for item, cell in PAPER_ITEMS[name].items()}
    under = {item: layout.furniture_at(layout.item_cells[item]) for item in ("pot", "coffee machine", "cutting board", "fruit bowl")}
    assert under == {"pot": "stove", "coffee machine": "countertop", "cutting board": "countertop", "fruit bowl": "table"}
    assert layout.furniture_at(layout.item_cells["cereal box"]) in ("shelf", "countertop")
    free = set(layout.free_cells)
    fronts = [(rect, layout.facing(rect)) for openable in ("fridge", "cabinet") for rect in layout.furniture[openable]]
    cell = layout.item_cells["coffee machine"]
    for (x0, y0, x1, y1), facing in fronts + [((*cell, *cell), layout.item_facing("coffee machine"))]:
        dx, dy = HEADING_STEPS[facing]
        front = {(x + dx, y + dy) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)} - {
            (x, y) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)}
        assert front <= free, (x0, y0, facing)  # the open side looks into the room
    assert get_layout("tiny").item_containers == {}


def test_the_coffee_machine_pours_ahead_of_its_body_whichever_way_it_faces() -> None:
    ahead = [place_offset("coffee machine", facing)[:2] for facing in range(4)]
    assert [tuple(round(v, 6) for v in spot) for spot in ahead] == [(0.045, 0.0), (0.0, 0.045), (-0.045, 0.0), (0.0, -0.045)]
    assert place_offset("plate") == place_offset("plate", 3) and place_offset("fruit bowl")[2] > 0
    assert set(ITEM_RECEPTACLES) == {"plate", "cutting board", "fruit bowl", "coffee machine"}
    assert set(FRONTED) == {"fridge", "cabinet", "coffee machine"} and "cabinet" in FURNITURE


@pytest.mark.parametrize(("looks", "message"), [
    ({"table": frozenset({"closed"})}, "the table has no look 'closed'; its looks: none"),
    ({"cup": frozenset({"juice"})}, "the cup has no look 'juice'; its looks: water, cereal, milk, dirty"),
    ({"toaster": frozenset({"on"})}, "looks name 'toaster', which layout 'kitchen' does not have; present: bowl, "),
    ({"fridge": "closed"}, "the looks of the fridge must be a set of tags, got 'closed'"),
])
def test_a_look_the_scene_cannot_show_is_an_error_naming_it(kitchen: KitchenWorld, looks: dict, message: str) -> None:
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(")):
        _frame(kitchen, Pose(*kitchen.free_cells()[0], 0), looks)


@pytest.mark.parametrize(("call", "message"), [
    (lambda: state_tags("toaster"), "unknown object 'toaster'; supported: bowl, "),
    (lambda: item_state_parts("bread", "dirty"), "the bread has no look 'dirty'; its looks: none"),
    (lambda: item_state_parts("fridge", "closed"), "unknown item 'fridge'; supported: "),
    (lambda: furniture_state_parts("stove", "closed", 0.25, 0.125), "the stove has no look 'closed'; its looks: on"),
    (lambda: place_offset("table"), "'table' is not an item receptacle; supported: plate, cutting board, "),
])
def test_bad_looks_and_spots_are_errors_naming_them(call, message: str) -> None:
    with pytest.raises(ValueError, match="^" + message):
        call()


PLAN = ("#######", "#KCFF.#", "#...T.#", "#######")


@pytest.mark.parametrize(("items", "containers", "message"), [
    ({}, {"toaster": "fridge"}, "item 'toaster' cannot start inside another object: it is not pickable; pickable: bowl"),
    ({}, {"plate": "table"}, "item 'plate' cannot start inside another object: it is not pickable"),
    ({"apple": (4, 2)}, {"apple": "fridge"}, r"item 'apple' both stands at \(4, 2\) and starts in the fridge"),
    ({}, {"apple": "cup"}, "item 'apple' cannot start in 'cup': not a receptacle; receptacles: fridge, "),
    ({}, {"apple": "fruit bowl"}, "item 'apple' starts in the fruit bowl, which the layout does not have"),
    ({"fruit bowl": (4, 2)}, {"kettle": "fruit bowl"}, "item 'kettle' cannot start in the fruit bowl; it holds apple, potato"),
])
def test_bad_item_containers_are_errors_naming_them(items: dict, containers: dict, message: str) -> None:
    with pytest.raises(ValueError, match="^layout 'bad': " + message):
        Layout("bad", PLAN, items, containers)


def test_a_layout_with_a_cabinet_and_contained_items_builds() -> None:
    layout = Layout("ok", PLAN, {"fruit bowl": (4, 2), "coffee machine": (2, 1)}, {"apple": "fruit bowl", "cup": "cabinet"})
    assert layout.furniture["cabinet"] == ((1, 2, 1, 2),) and layout.facing((1, 2, 1, 2)) == 3
    assert layout.item_cells["apple"] == layout.item_cells["fruit bowl"] and layout.item_cells["cup"] == (1, 2)
    assert layout.place_cell("coffee machine") == (2, 2) and layout.item_facing("coffee machine") == 3
    assert set(layout.objects) == {"apple", "cup", "fridge", "table", "countertop", "cabinet", "fruit bowl", "coffee machine"}
