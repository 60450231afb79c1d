"""Kitchen world: motion, collisions, visibility, pick, place, rendering cache, determinism, errors."""
from __future__ import annotations

import json
from typing import Iterator

import numpy as np
import pytest

from icl_sim_node.core.layouts import LAYOUTS
from icl_sim_node.core.objects import SEG_IDS
from icl_sim_node.core.world import (
    MIN_PIXEL_FRACTION, REACH_DISTANCE, VISIBILITY_DISTANCE, Action, KitchenWorld, Pose, WorldConfig, WorldState,
    shared_visibility,
)

# Landmarks of the paper's "kitchen" layout (grid cells): the table covers x 8..11, y 10..11,
# bread stands on (8, 10), the apple on (8, 11); the fridge covers x 15..16, y 15..16.
BELOW_BREAD = Pose(8, 9, 1)
ABOVE_APPLE = Pose(8, 12, 3)
FACING_FRIDGE = Pose(15, 13, 1)


@pytest.fixture(scope="module")
def world() -> Iterator[KitchenWorld]:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=64)) as kitchen:
        yield kitchen


def at(world: KitchenWorld, pose: Pose, held: str | None = None) -> KitchenWorld:
    world.set_state(WorldState(pose, held))
    return world


# --- motion and collisions --------------------------------------------------------------------
def test_forward_moves_one_cell_along_the_heading(world: KitchenWorld) -> None:
    for heading, expected in [(0, (6, 6)), (1, (5, 7)), (2, (4, 6)), (3, (5, 5))]:
        outcome = at(world, Pose(5, 6, heading)).step(Action.FORWARD)
        assert outcome.event == "moved"
        assert world.state.pose == Pose(*expected, heading)


def test_rotations_turn_by_quarters_and_keep_the_cell(world: KitchenWorld) -> None:
    at(world, Pose(5, 6, 0)).step(Action.LEFT)
    assert world.state.pose == Pose(5, 6, 1)
    world.step(Action.RIGHT)
    world.step(Action.RIGHT)
    assert world.state.pose == Pose(5, 6, 3)
    for _ in range(4):
        world.step(Action.LEFT)
    assert world.state.pose == Pose(5, 6, 3)


@pytest.mark.parametrize("pose, blocker", [(Pose(1, 1, 3), "wall"), (Pose(1, 1, 2), "wall"), (BELOW_BREAD, "table"),
                                           (Pose(2, 11, 2), "shelf"), (Pose(16, 14, 1), "fridge")])
def test_forward_into_a_wall_or_furniture_leaves_the_pose_unchanged(world: KitchenWorld, pose: Pose, blocker: str) -> None:
    outcome = at(world, pose).step(Action.FORWARD)
    assert outcome.event == "blocked" and blocker in outcome.reason
    assert world.state.pose == pose


def test_free_poses_are_every_free_cell_with_four_headings(world: KitchenWorld) -> None:
    poses = world.free_poses()
    assert len(poses) == 4 * len(world.free_cells()) == len(set(poses))
    assert all(world.layout.symbol(p.cell) == "." for p in poses)


def test_random_start_poses_are_free_and_seeded(world: KitchenWorld) -> None:
    starts = [world.reset(seed=seed).pose for seed in range(30)]
    assert all(p.cell in world.free_cells() for p in starts)
    assert len(set(starts)) > 20
    assert [world.reset(seed=seed).pose for seed in range(30)] == starts
    assert world.reset(seed=4) == WorldState(starts[4])


# --- visibility -------------------------------------------------------------------------------
def test_visible_objects_follow_the_heading(world: KitchenWorld) -> None:
    assert "bread" in world.visible(WorldState(BELOW_BREAD))
    assert "bread" not in world.visible(WorldState(Pose(8, 9, 3)))


def test_nothing_is_visible_beyond_visibility_distance(world: KitchenWorld) -> None:
    near, far = WorldState(Pose(8, 4, 1)), WorldState(Pose(8, 3, 1))
    assert world.distance("table", near) <= VISIBILITY_DISTANCE < world.distance("table", far)
    assert "table" in world.visible(near)
    assert "table" not in world.visible(far)


def test_visible_objects_meet_both_thresholds(world: KitchenWorld) -> None:
    for pose in world.free_poses()[::7]:
        for seen in world.visible(WorldState(pose)).values():
            assert seen.pixel_fraction >= MIN_PIXEL_FRACTION and seen.distance <= VISIBILITY_DISTANCE
            assert 0 <= seen.centroid[0] <= 1 and 0 <= seen.centroid[1] <= 1


def test_visibility_does_not_depend_on_the_image_size(world: KitchenWorld) -> None:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=160)) as large:
        for pose in world.free_poses()[::23]:
            assert large.ground_truth(WorldState(pose)) == world.ground_truth(WorldState(pose))


def test_ground_truth_is_json_able_and_complete(world: KitchenWorld) -> None:
    truth = json.loads(json.dumps(at(world, BELOW_BREAD).ground_truth()))
    assert truth["pose"] == {"x": 8, "y": 9, "heading": 1} and truth["held"] is None
    bread = next(v for v in truth["visible"] if v["name"] == "bread")
    assert bread["distance"] == pytest.approx(0.25) and bread["pixel_fraction"] > 0.05
    assert "bread" in truth["in_reach"]


# --- pick and place ---------------------------------------------------------------------------
def test_pick_takes_the_nearest_visible_object_in_reach(world: KitchenWorld) -> None:
    outcome = at(world, BELOW_BREAD).step(Action.PICK)
    assert (outcome.event, outcome.object, world.state.held) == ("picked", "bread", "bread")
    assert at(world, ABOVE_APPLE).step(Action.PICK).object == "apple"


def test_pick_fails_with_nothing_in_reach_or_a_full_hand(world: KitchenWorld) -> None:
    before = at(world, Pose(8, 4, 1)).state
    outcome = world.step(Action.PICK)
    assert outcome.event == "failed" and "no pickable" in outcome.reason and world.state == before
    outcome = at(world, BELOW_BREAD, held="vase").step(Action.PICK)
    assert outcome.event == "failed" and "hand full" in outcome.reason and world.state.held == "vase"


def test_a_held_object_moves_with_the_robot_and_is_drawn_low_in_the_frame(world: KitchenWorld) -> None:
    at(world, BELOW_BREAD).step(Action.PICK)
    for action in (Action.RIGHT, Action.RIGHT, Action.FORWARD, Action.FORWARD):
        world.step(action)
        assert world.item_positions(world.state)["bread"] is None
        assert "bread" not in world.visible()
        assert world.distance("bread") == 0.0
        rows = np.nonzero(world.segmentation() == SEG_IDS["bread"])[0]
        assert rows.size > 0 and rows.min() >= world.config.image_size // 2


def test_place_puts_the_held_object_in_the_fridge(world: KitchenWorld) -> None:
    outcome = at(world, FACING_FRIDGE, held="bread").step(Action.PLACE)
    assert (outcome.event, outcome.object, outcome.receptacle, outcome.relation) == ("placed", "bread", "fridge", "in")
    assert world.state.held is None and world.state.placed == (("bread", "fridge"),)
    x, y, z = world.item_positions(world.state)["bread"]
    (x0, y0, x1, y1), = world.layout.furniture["fridge"]
    assert x0 * 0.25 <= x <= (x1 + 1) * 0.25 and y0 * 0.25 <= y <= (y1 + 1) * 0.25 and 0.3 < z < 1.0
    assert "bread" in world.visible()


def test_place_on_the_table_rests_on_its_top_and_can_be_picked_again(world: KitchenWorld) -> None:
    outcome = at(world, BELOW_BREAD, held="vase").step(Action.PLACE)
    assert (outcome.receptacle, outcome.relation) == ("table", "on")
    assert world.item_positions(world.state)["vase"][2] == pytest.approx(0.75)
    world.set_state(WorldState(Pose(11, 9, 1), None, world.state.placed))
    assert world.step(Action.PICK).object == "vase"
    assert world.state.placed == () and world.state.held == "vase"


def test_place_fails_with_an_empty_hand_or_no_receptacle_in_reach(world: KitchenWorld) -> None:
    assert at(world, FACING_FRIDGE).step(Action.PLACE).reason == "hand empty"
    outcome = at(world, Pose(8, 3, 1), held="bread").step(Action.PLACE)
    assert outcome.event == "failed" and world.state.held == "bread"
    assert REACH_DISTANCE < VISIBILITY_DISTANCE


# --- rendering --------------------------------------------------------------------------------
def test_render_is_an_rgb_frame_of_the_configured_size(world: KitchenWorld) -> None:
    frame = at(world, BELOW_BREAD).render()
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8 and frame.std() > 10
    assert world.segmentation().shape == (64, 64)
    assert SEG_IDS["bread"] in world.segmentation()


def test_cached_and_uncached_renders_are_identical(world: KitchenWorld) -> None:
    with KitchenWorld(WorldConfig(layout="kitchen", image_size=64, render_cache_size=0)) as uncached:
        states = [WorldState(BELOW_BREAD), WorldState(BELOW_BREAD, "bread"), WorldState(FACING_FRIDGE, None, (("bread", "fridge"),))]
        for state in states * 2:
            assert np.array_equal(world.render_state(state), uncached.render_state(state))
        assert uncached.cache_info()["frames"] == 0 and world.cache_info()["frames"] >= len(states)


def test_render_state_of_a_key_matches_stepping_there(world: KitchenWorld) -> None:
    at(world, BELOW_BREAD).step(Action.PICK)
    world.step(Action.LEFT)
    key, frame = world.state_key(), np.array(world.render())
    assert key == ("kitchen", 8, 9, 2, "bread", (), (), (), (), ())
    world.reset(seed=0)
    assert np.array_equal(world.render_state(key), frame)
    assert np.array_equal(world.render_state(json.loads(json.dumps(key))), frame)
    assert world.state_from_key(key) == WorldState(Pose(8, 9, 2), "bread")


def test_same_seed_and_actions_give_identical_observations() -> None:
    actions = [0, 1, 0, 0, 2, 3, 0, 0, 1, 4, 0, 2, 0] * 3

    def run(render_cache_size: int) -> tuple[list[np.ndarray], list[dict]]:
        config = WorldConfig(layout="galley", image_size=48, render_cache_size=render_cache_size)
        with KitchenWorld(config) as galley:
            galley.reset(seed=11)
            frames, truths = [np.array(galley.render())], [galley.ground_truth()]
            for action in actions:
                galley.step(action)
                frames.append(np.array(galley.render()))
                truths.append(galley.ground_truth())
            return frames, truths

    (first, first_truths), (second, second_truths) = run(1024), run(0)  # the second world renders every frame anew
    assert len({frame.tobytes() for frame in first}) >= 8, "the walk shows many different views"
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))
    assert first_truths == second_truths


# --- bad input --------------------------------------------------------------------------------
def test_unknown_layout_is_an_error_listing_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown layout 'attic'.*kitchen, galley, island, tiny"):
        WorldConfig(layout="attic")


@pytest.mark.parametrize("action", [12, -1, 2.0, "left", True])
def test_action_outside_the_action_space_is_an_error(world: KitchenWorld, action: object) -> None:
    with pytest.raises(ValueError, match=r"not allowed; allowed: 0 forward, 1 left, 2 right, 3 pick, 4 place, 5 open, "
                                         r".*, 10 close, 11 switch_off$"):
        world.step(action)  # type: ignore[arg-type]


@pytest.mark.parametrize("cell", [(8, 10), (0, 4), (30, 30)])
def test_occupied_start_cell_is_an_error_listing_free_cells(world: KitchenWorld, cell: tuple[int, int]) -> None:
    with pytest.raises(ValueError, match=rf"start cell \({cell[0]}, {cell[1]}\) is not free.*free cells: \[\(1, 1\)"):
        world.reset(start_pose=Pose(*cell, 0))


def test_unknown_object_and_bad_heading_are_errors(world: KitchenWorld) -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as tiny:
        with pytest.raises(ValueError, match="unknown object 'kettle' in layout 'tiny'; present: bowl, bread"):
            tiny.check_object("kettle")
    with pytest.raises(ValueError, match="held object 'fridge' is not pickable; allowed: bowl, bread"):
        world.set_state(WorldState(BELOW_BREAD, "fridge"))
    with pytest.raises(ValueError, match=r"cell \(8, 10\) is not free \(it is table\)"):
        world.set_state(WorldState(Pose(8, 10, 0)))
    with pytest.raises(ValueError, match="heading 4 is not allowed"):
        Pose(1, 1, 4)
    with pytest.raises(ValueError, match="image_size 8 is not allowed"):
        WorldConfig(image_size=8)


def test_every_layout_builds_and_renders() -> None:
    for name in LAYOUTS:
        with KitchenWorld(WorldConfig(layout=name, image_size=32)) as kitchen:
            assert kitchen.render().shape == (32, 32, 3)
            assert len(kitchen.free_cells()) >= 30


def test_worlds_of_one_layout_share_their_visibility_and_other_layouts_do_not(monkeypatch: pytest.MonkeyPatch) -> None:
    """A second world of a layout reads the visibility the first measured (no render), which is what
    measuring gives; a world of another layout has a cache of its own."""
    with KitchenWorld(WorldConfig(layout="tiny", image_size=16)) as first:
        state = WorldState(first.free_poses()[3])
        measured = first.visible(state)
    with KitchenWorld(WorldConfig(layout="tiny", image_size=16, seed=5)) as second, \
            KitchenWorld(WorldConfig(layout="kitchen", image_size=16)) as other:
        renders: list[WorldState] = []
        original = second._measure_visibility
        monkeypatch.setattr(second, "_measure_visibility", lambda s: renders.append(s) or original(s))
        assert second.visible(state) == measured and renders == []
        assert KitchenWorld._measure_visibility(second, state) == measured  # measuring anew agrees
        assert other._visibility is shared_visibility("kitchen") is not shared_visibility("tiny")
