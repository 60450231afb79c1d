"""Smoke test of the installed icl_sim_node (``colcon test``; the full suite is ``make test``)."""
import pytest

from icl_sim_node.core.sim_config import SimNodeConfig
from icl_sim_node.core.world import Action, KitchenWorld, WorldConfig


def test_the_world_renders_and_turns() -> None:
    world = KitchenWorld(WorldConfig(layout="tiny", image_size=32, seed=1))
    try:
        world.reset(seed=1)
        assert world.render().shape == (32, 32, 3)
        heading = world.state_key()[3]
        assert world.step(Action.LEFT).event == "turned"
        assert world.state_key()[3] == (heading + 1) % 4
    finally:
        world.close()


def test_a_bad_parameter_is_named() -> None:
    with pytest.raises(ValueError, match="motion_mode 'teleport'"):
        SimNodeConfig(motion_mode="teleport")
