"""Generated kitchens (``gen:SEED``): validity, solvability, determinism, lists of layouts, bad input."""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from icl_bringup.core import oracle_demo as demo
from icl_instruction_node.core.catalogue import ALL_OBJECTS, PICKABLE, RECEPTACLES, can_hold
from icl_sim_node.core import layout_gen
from icl_sim_node.core.env import ICLKitchenEnv
from icl_sim_node.core.layout_check import solving_poses
from icl_sim_node.core.layout_gen import MAX_SIDE, MIN_SIDE, generate, validate
from icl_sim_node.core.layout_grid import Layout
from icl_sim_node.core.layouts import (
    GEN_HELDOUT_SEEDS, GEN_TRAIN_SEEDS, MAX_GEN_RANGE, MAX_GEN_SEED, get_layout, parse_layouts,
)
from icl_sim_node.core.objects import ITEM_SURFACES, ITEMS
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState

#: 100 training seeds and 100 held-out seeds.
SEEDS = [*GEN_TRAIN_SEEDS[:100], *GEN_HELDOUT_SEEDS[:100]]
#: The seeds whose kitchens the render-based check solves: every other one, 50 of each part (the
#: check renders once per pose it tries, about 250 times per kitchen of 23 objects).
SOLVED_SEEDS = SEEDS[::2]


def test_200_seeds_are_valid() -> None:
    """Each of 200 seeds builds a valid kitchen (``get_layout`` validates: bounds, all 23 objects,
    furniture against the walls and tables off them, items on item surfaces, a free cell beside
    every item and piece, one connected free floor), of every size and shape."""
    layouts = [get_layout(f"gen:{seed}") for seed in SEEDS]
    assert all(set(layout.objects) == set(ALL_OBJECTS) for layout in layouts)
    assert {side for layout in layouts for side in (layout.width - 2, layout.height - 2)} == set(range(MIN_SIDE, MAX_SIDE + 1))
    assert {len(layout.walls) > 4 for layout in layouts} == {True, False}  # an L-shaped room has more wall blocks


@pytest.mark.parametrize("part", range(4))
def test_100_seeds_are_solvable_for_every_template(part: int) -> None:
    """In 100 of the 200 kitchens (in four parts of 25, which run in parallel) every template is solvable.

    The templates: find X and go to X for all 23 objects; find X, take it; find X, take it, go to R;
    and find X, take it, go to R, place it in/on/under R for all 12 x 11 (X, R). :func:`solving_poses`
    finds, with the world's own transition and reach rules, a pose that sees and reaches every
    object, one that picks each X and one that places each X on each R; with the connected floor
    that solves every template from every free pose, and each shorter template is a prefix of the
    longest (the argument is in :mod:`icl_sim_node.core.layout_check`). The oracle test below
    confirms it with full searches. Visibility is measured on the segmentation render, so reaching
    every object also shows that every segmentation id is drawn.
    """
    for seed in SOLVED_SEEDS[part::4]:
        with KitchenWorld(WorldConfig(layout=f"gen:{seed}", image_size=16, render_cache_size=0)) as world:
            poses = solving_poses(world)
            holdable = sum(can_hold(receptacle, item) for item in PICKABLE for receptacle in RECEPTACLES)
            assert len(poses) == len(ALL_OBJECTS) + len(PICKABLE) + holdable, seed


def test_the_oracle_solves_the_longest_templates_from_every_start() -> None:
    """Full oracle searches in one held-out kitchen agree with the cheap check: the paper's plan
    and another (X, R) pair end in success from every start the episode rule allows."""
    for instruction in ("find the bread, take it, go to the fridge, and place the bread inside",
                        "find the kettle, take it, go to the sink, and place the kettle on the sink"):
        env = ICLKitchenEnv(layout="gen:1000", instruction=instruction, image_size=16, start_set="all")
        starts = env.episode.sampler.starts(env.stage_plan, "all")
        assert starts
        oracle = env.episode.sampler.oracle(env.stage_plan)
        assert all(oracle.distance(WorldState(pose)) is not None for pose in env.world.free_poses())
        env.reset(seed=1)
        for action in env.unwrapped.oracle_actions():
            _, _, terminated, _, info = env.step(action)
        assert terminated and info["is_success"]
        env.close()


def _fingerprint(layout: Layout) -> str:
    return hashlib.sha256(repr((layout.plan, sorted(layout.items.items()))).encode()).hexdigest()[:16]


def test_a_seed_gives_the_same_kitchen_every_time_and_seeds_differ() -> None:
    """Built twice (not from the cache) a seed gives identical plans and items; 100 seeds give 100
    kitchens. The fingerprints pin gen:0 and gen:1000 across machines and versions: a change of
    the generator changes every training and held-out kitchen, so it must be deliberate."""
    for seed in (0, 17, 1000):
        first, second = generate(seed), generate(seed)
        assert (first.plan, dict(first.items)) == (second.plan, dict(second.items))
        assert get_layout(f"gen:{seed}").name == f"gen:{seed}"
    assert len({generate(seed).plan for seed in range(100)}) == 100
    assert _fingerprint(generate(0)) == "57fb67f282b5d68c"
    assert _fingerprint(generate(1000)) == "90d057ca6165d791"


def test_training_and_held_out_seeds_are_disjoint() -> None:
    assert not set(GEN_TRAIN_SEEDS) & set(GEN_HELDOUT_SEEDS)
    assert len(GEN_TRAIN_SEEDS) == len(GEN_HELDOUT_SEEDS) == MAX_GEN_RANGE


def test_items_stand_on_item_surfaces_and_every_piece_keeps_a_place_cell() -> None:
    layout = get_layout("gen:3")
    standing = {item: layout.item_cells[item] for item in layout.items}
    for item, cell in standing.items():
        assert layout.furniture_at(cell) in ITEM_SURFACES, item
    for receptacle in set(layout.furniture) & set(ITEM_SURFACES):
        assert layout.place_cell(receptacle) not in standing.values()


def test_generated_kitchens_put_table1_objects_where_they_belong() -> None:
    """A cabinet against a wall, the pot on the stove, the coffee machine on a countertop, the apple
    in the fruit bowl and the milk carton in the fridge, in every one of 100 kitchens."""
    for seed in range(100):
        layout = generate(seed)
        assert dict(layout.item_containers) == {"apple": "fruit bowl", "milk carton": "fridge"}
        assert {layout.furniture_at(layout.item_cells[item]) for item in ("pot", "coffee machine")} == {"stove", "countertop"}
        assert layout.furniture_at(layout.item_cells["pot"]) == "stove"
        assert len(layout.items) == len(ITEMS) - 2 and "cabinet" in layout.furniture


def test_a_failed_validation_is_an_error_naming_the_seed_and_the_check(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match=r"^generated layout 'gen:5' failed validation: interior 7 x 7 is outside "
                                         r"10\.\.16 cells per side; missing object\(s\) potato, ladle"):
        validate(get_layout("tiny"), 5)
    plan = list(generate(0).plan)
    plan[-3] = "#C" + plan[-3][2:]  # shut in the south-west corner cell
    plan[-2] = "#.C" + plan[-2][3:]
    shut = Layout("gen:0", tuple(plan), generate(0).items, generate(0).item_containers)
    with pytest.raises(ValueError, match="'gen:0' failed validation: the free floor is not one connected region"):
        validate(shut, 0)
    place_items = layout_gen._place_items
    monkeypatch.setattr(layout_gen, "_place_items", lambda room, draw: {
        item: cell for item, cell in place_items(room, draw).items() if item not in ("bowl", "fruit bowl")})
    with pytest.raises(ValueError, match=r"^generated layout 'gen:3' failed validation: layout 'gen:3': item 'apple' "
                                         r"starts in the fruit bowl, which the layout does not have$"):
        generate(3)
    monkeypatch.setattr(layout_gen, "_place_items", lambda room, draw: {
        item: cell for item, cell in place_items(room, draw).items() if item not in ("bowl", "vase")})
    with pytest.raises(ValueError, match=r"^generated layout 'gen:3' failed validation: missing object\(s\) bowl, vase$"):
        generate(3)


def test_the_world_the_env_and_lists_take_generated_kitchens() -> None:
    assert KitchenWorld(WorldConfig(layout="gen:123", image_size=16)).layout.name == "gen:123"
    env = ICLKitchenEnv(layout="gen:5", instruction="find the apple", image_size=16)
    assert env.world.state_key()[0] == "gen:5"
    env.close()
    assert parse_layouts("kitchen,gen:0-2") == ("kitchen", "gen:0", "gen:1", "gen:2")
    assert parse_layouts(["tiny", "gen:7,gen:1000-1001"]) == ("tiny", "gen:7", "gen:1000", "gen:1001")
    assert len(parse_layouts("gen:1000-1999")) == MAX_GEN_RANGE


@pytest.mark.parametrize(("spec", "named"), [
    ("gen:", "layout 'gen:' has no seed"),
    ("gen:abc", "layout 'gen:abc': seed 'abc' is not allowed; allowed: an int in 0..2147483647"),
    ("gen:1.5", "layout 'gen:1.5': seed '1.5' is not allowed"),
    ("gen:-3", "layout 'gen:-3': seed '-3' is not allowed"),
    ("gen:007", "layout 'gen:007': seed '007' is not allowed; allowed: an int in 0..2147483647 without leading zeros"),
    (f"gen:{MAX_GEN_SEED + 1}", f"seed '{MAX_GEN_SEED + 1}' is not allowed"),
    ("gen:9-3", "layout range 'gen:9-3' is reversed (9 > 3); write gen:3-9"),
    ("gen:-3-5", "layout 'gen:-3-5': seed '-3' is not allowed"),
    ("gen:2-x", "layout 'gen:2-x': seed 'x' is not allowed"),
    ("gen:0-1000", "layout range 'gen:0-1000' names 1001 seeds; at most 1000"),
    ("kitchen,,tiny", "empty layout name in 'kitchen,,tiny'"),
    ("gen:1,gen:0-2", "layout(s) gen:1 given more than once"),
    ("attic", "unknown layout 'attic'; known: kitchen, galley, island, tiny or gen:SEED"),
])
def test_bad_layout_lists_are_errors_naming_them(spec: str, named: str) -> None:
    with pytest.raises(ValueError) as error:
        parse_layouts(spec)
    assert named in str(error.value)


@pytest.mark.parametrize(("name", "named"), [
    ("gen:abc", "seed 'abc' is not allowed"),
    ("gen:0-3", "layout 'gen:0-3' is a range; one layout is gen:SEED"),
    ("gen:-1", "seed '-1' is not allowed"),
])
def test_a_single_layout_refuses_bad_seeds_and_ranges(name: str, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        get_layout(name)
    with pytest.raises(ValueError, match=named):
        WorldConfig(layout=name)


def test_walls_of_an_l_shaped_room_are_tinted_by_the_side_they_face() -> None:
    """gen:0 lost its south-east corner: facing that block's west face looks like facing the east
    wall, facing its north face like facing the south wall."""
    layout = get_layout("gen:0")
    assert layout.symbol((12, 1)) == "#" and layout.symbol((11, 1)) == "."
    with KitchenWorld(WorldConfig(layout="gen:0", image_size=32)) as world:
        def centre(pose: Pose) -> np.ndarray:
            return world.render_state(WorldState(pose))[12, 16]
        assert np.array_equal(centre(Pose(10, 3, 0)), centre(Pose(14, 8, 0)))  # notch, east wall
        assert np.array_equal(centre(Pose(13, 7, 3)), centre(Pose(9, 2, 3)))  # notch, south wall
        assert not np.array_equal(centre(Pose(10, 3, 0)), centre(Pose(13, 7, 3)))


def test_the_oracle_demo_takes_generated_kitchens(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert demo.main(["--layouts", "gen:7", "--out", str(tmp_path), "--image-size", "32"]) == 0
    assert "success in" in capsys.readouterr().out
    assert (tmp_path / "oracle_gen_7.png").stat().st_size > 10_000
    assert demo.main(["--layouts", "gen:9-3", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("icl oracle-demo: --layouts: layout range 'gen:9-3' is reversed")


@pytest.mark.ros
def test_the_sim_node_runs_a_generated_kitchen(ros_domain: int) -> None:
    """``-p layout:=gen:SEED`` (and so ``ros2 launch ... layout:=gen:SEED``) builds that kitchen."""
    from icl_sim_node.ros.sim_node import SimNode
    from ros_harness import node_in_process

    with node_in_process(ros_domain, SimNode, "-p", "layout:=gen:1003", "-p", "image_size:=32") as node:
        assert node.session.world.layout == get_layout("gen:1003")
        state = node.session.reset(stamp=(1, 0))
        assert state.ground_truth["layout"] == "gen:1003"
