"""The catalogue's names and the world's objects and layouts agree."""
from __future__ import annotations

import pytest

from icl_instruction_node.core.catalogue import (
    ALL_OBJECTS,
    FILLABLE,
    OPENABLE,
    PAPER_OBJECTS,
    PICKABLE,
    POUR_TARGETS,
    RECEPTACLES,
    SOURCES,
    SUBSTANCES,
    TOGGLEABLE,
    WASHABLE,
    WATER_TAP,
    default_source,
    place_relation,
    pour_substance,
)
from icl_sim_node.core.layout_grid import Layout
from icl_sim_node.core.layouts import KITCHEN_LAYOUTS, LAYOUTS, get_layout
from icl_sim_node.core.objects import (
    BACKGROUND_SEG_ID,
    COLOURS,
    FURNITURE,
    ITEM_RECEPTACLES,
    SEG_IDS,
    furniture_parts,
    item_parts,
)
from icl_sim_node.core.world import KitchenWorld, WorldConfig, WorldState


def test_every_catalogue_object_has_a_unique_segmentation_id_and_colour() -> None:
    assert set(SEG_IDS) == set(ALL_OBJECTS) == set(COLOURS)
    assert len(set(SEG_IDS.values())) == len(ALL_OBJECTS) and BACKGROUND_SEG_ID not in SEG_IDS.values()
    assert len(set(COLOURS.values())) == len(ALL_OBJECTS)


def test_every_object_has_a_distinct_shape() -> None:
    shapes = {name: tuple((p.geometry, p.size) for p in item_parts(name)) for name in PICKABLE + ITEM_RECEPTACLES}
    shapes |= {name: tuple((p.geometry, p.size) for p in furniture_parts(name, 0.25, 0.25)) for name in FURNITURE}
    assert set(shapes) == set(ALL_OBJECTS)
    assert len(set(shapes.values())) == len(ALL_OBJECTS)


def test_full_kitchens_hold_every_object_and_tiny_the_paper_ones() -> None:
    for name in KITCHEN_LAYOUTS:
        assert set(LAYOUTS[name].objects) == set(ALL_OBJECTS)
    assert set(LAYOUTS["tiny"].objects) >= set(PAPER_OBJECTS) | {"fridge"}
    assert len(KITCHEN_LAYOUTS) >= 3 and len(set(LAYOUTS[n].plan for n in KITCHEN_LAYOUTS)) == len(KITCHEN_LAYOUTS)


def test_paper_kitchen_places_bowl_bread_and_vase_as_in_the_paper() -> None:
    kitchen = LAYOUTS["kitchen"]
    under = {item: kitchen.furniture_at(cell) for item, cell in kitchen.item_cells.items()}
    assert (under["bowl"], under["bread"], under["vase"]) == ("countertop", "table", "shelf")
    assert under["plate"] in ("table", "countertop")
    assert sum(place == "table" for place in under.values()) >= 4


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_every_object_of_a_layout_can_be_seen_from_some_free_pose(layout: str) -> None:
    with KitchenWorld(WorldConfig(layout=layout, image_size=16)) as world:
        seen = set()
        for pose in world.free_poses():
            seen.update(world.visible(WorldState(pose)))
        assert seen == set(world.objects)


def test_place_relation_is_in_for_containers_and_under_for_the_coffee_machine() -> None:
    relations = {r: place_relation(r) for r in RECEPTACLES}
    assert [r for r, relation in relations.items() if relation == "in"] == ["fridge", "cabinet", "fruit bowl"]
    assert [r for r, relation in relations.items() if relation == "under"] == ["coffee machine"]
    assert relations["table"] == relations["sink"] == relations["cutting board"] == "on"
    with pytest.raises(ValueError, match="unknown receptacle 'mug'; supported: fridge"):
        place_relation("mug")


def test_object_state_tables_name_world_objects_of_the_right_kind() -> None:
    assert set(OPENABLE) | set(TOGGLEABLE) <= set(RECEPTACLES) and WATER_TAP in TOGGLEABLE
    assert set(FILLABLE) | set(SOURCES) | set(WASHABLE) <= set(PICKABLE)
    assert set(POUR_TARGETS) <= set(PICKABLE) and set(SOURCES.values()) == set(SUBSTANCES)
    assert ALL_OBJECTS[:16] == PICKABLE[:9] + RECEPTACLES[:7]  # the paper's segmentation ids first


def test_pours_come_from_sources_and_fillables() -> None:
    assert [pour_substance(s) for s in ("kettle", "cereal box", "milk carton", "cup")] == ["water", "cereal", "milk",
                                                                                          "water"]
    assert [default_source(s) for s in SUBSTANCES] == ["kettle", "cereal box", "milk carton"]
    with pytest.raises(ValueError, match="nothing pours from 'bread'"):
        pour_substance("bread")
    with pytest.raises(ValueError, match="unknown substance 'juice'; supported: water, cereal, milk"):
        default_source("juice")


def test_layouts_are_chosen_by_name_or_seed() -> None:
    assert get_layout("galley").name == "galley"
    assert [get_layout(seed).name for seed in range(4)] == ["kitchen", "galley", "island", "kitchen"]


@pytest.mark.parametrize("plan, items, message", [
    (("#####", "#.X.#", "#####"), {}, r"unknown plan symbol\(s\) \['X'\]"),
    (("#####", "#.T.#", "#####"), {"bread": (1, 1)}, "item 'bread' at \\(1, 1\\) stands on '.'"),
    (("#####", "#.T.#", "#####"), {"toaster": (2, 1)}, "unknown item 'toaster'"),
    (("#####", "#.T.#", "####"), {}, "rows of unequal width"),
])
def test_bad_layouts_are_errors(plan: tuple[str, ...], items: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Layout("bad", plan, items)


def test_default_topic_and_service_names_are_relative_and_design_md_s_in_the_root_namespace() -> None:
    from rclpy.expand_topic_name import expand_topic_name

    from icl_common.core import topics
    from icl_instruction_node.ros.instruction_node import InstructionNodeConfig
    from icl_sim_node.core.sim_config import SimNodeConfig

    def root(*names: str) -> tuple[str, ...]:
        assert not any(name.startswith("/") for name in names), "relative, so that a namespace moves them"
        return tuple(expand_topic_name(name, "node", "/") for name in names)

    # DESIGN.md, "ROS graph": icl_sim, icl_instruction, icl_policy, icl_trainer
    assert root(*topics.DESIGN_TOPICS) == ("/camera/image_raw", "/odom", "/sim/state", "/cmd_vel", "/instruction",
                                           "/instruction/stages", "/policy/status", "/training/progress")
    assert root(topics.GRIPPER_SERVICE, topics.SIM_RESET_SERVICE) == ("/gripper", "/sim/reset")
    assert root(topics.INSTRUCTION_ERROR_TOPIC, topics.TRAINING_TASK_TOPIC) == ("/instruction/error", "/training/task")
    sim = SimNodeConfig()
    assert root(sim.camera_topic, sim.odom_topic, sim.state_topic, sim.cmd_vel_topic, sim.stages_topic) == (
        "/camera/image_raw", "/odom", "/sim/state", "/cmd_vel", "/instruction/stages")
    assert root(sim.gripper_service, sim.reset_service) == ("/gripper", "/sim/reset")
    instruction = InstructionNodeConfig()
    assert root(instruction.instruction_topic, instruction.stages_topic, instruction.error_topic) == (
        "/instruction", "/instruction/stages", "/instruction/error")
