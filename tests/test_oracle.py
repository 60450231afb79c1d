"""Oracle planner: shortest action sequences for every subtask type in every layout."""
from __future__ import annotations

import itertools
import random

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_instruction_node.core.plan import Pick, Plan
from icl_sim_node.core.layouts import LAYOUTS
from icl_sim_node.core.oracle import Oracle, shortest_actions
from icl_sim_node.core.tasks import TaskVerifier
from icl_sim_node.core.world import KitchenWorld, WorldConfig, WorldState

#: Between them, every verb: find, pick (take/grab), goto, place in (fridge) and on (plate).
PLANS: tuple[Plan, ...] = (
    PAPER_PLAN,
    parse_instruction("search for the apple, grab it, move to the table, and put the apple on the plate"),
)
STARTS_PER_PLAN = 12


def run(world: KitchenWorld, plan: Plan, actions: list[int]) -> list:
    """Play ``actions`` from the world's state; return the verifier's events."""
    verifier = TaskVerifier(plan)
    verifier.reset(world)
    return [verifier.update(world, world.step(action)) for action in actions]


@pytest.mark.parametrize("layout", [layout if layout == "tiny" else pytest.param(layout, marks=pytest.mark.slow)
                                    for layout in LAYOUTS])  # 5-9 s each but the tiny one
def test_oracle_completes_every_stage_of_every_plan_from_seeded_starts(layout: str) -> None:
    rng = random.Random(layout)
    with KitchenWorld(WorldConfig(layout=layout, image_size=32)) as world:
        verbs = set()
        for full_plan in PLANS:
            for k in range(full_plan.n_stages):
                plan = full_plan.stage(k)
                oracle = Oracle(world, plan)
                for seed in rng.sample(range(10_000), STARTS_PER_PLAN):
                    start = world.reset(seed=seed)
                    actions = oracle.actions_from(start)
                    assert actions is not None, f"{layout}: {plan.text!r} unsolvable from {start}"
                    assert len(actions) == oracle.distance(start)
                    assert all(0 <= a < plan.n_actions for a in actions)
                    events = run(world, plan, actions)
                    assert all(not e.done for e in events[:-1])
                    assert events[-1].success if events else oracle.distance(start) == 0
                verbs.update(s.verb for s in plan.subtasks)
        assert verbs == {"find", "pick", "goto", "place"}


def test_shortest_actions_matches_the_oracle_table_and_brute_force() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        plan = parse_instruction("find the vase")
        table = Oracle(world, plan)
        for seed in range(6):
            start = world.reset(seed=seed)
            actions = shortest_actions(world, plan)
            assert actions == table.actions_from(start)
            if actions:  # no shorter sequence of the stage's 3 actions completes the plan
                for length in range(len(actions)):
                    for sequence in itertools.product(range(3), repeat=length):
                        world.set_state(start)
                        assert not any(e.success for e in run(world, plan, list(sequence)))


def test_shortest_actions_from_the_middle_of_an_episode() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        world.reset(seed=5)
        full = shortest_actions(world, PAPER_PLAN)
        assert full is not None
        events = run(world, PAPER_PLAN, full[:3])
        rest = shortest_actions(world, PAPER_PLAN, progress=events[-1].subtask_index)
        assert rest == full[3:]


def test_oracle_says_none_for_an_impossible_plan() -> None:
    # the bread cannot be put down (the plan places nothing), so the vase is never picked up
    impossible = Plan("take the bread, take the vase", (Pick("bread"), Pick("vase")))
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        world.reset(seed=1)
        assert shortest_actions(world, impossible) is None
        assert Oracle(world, impossible).distance(WorldState(world.state.pose)) is None
