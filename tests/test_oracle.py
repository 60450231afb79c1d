"""Oracle planner: shortest action sequences for every subtask type in every layout."""
from __future__ import annotations

import itertools
import random
import tracemalloc
from collections import deque

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, TABLE_I, parse_instruction
from icl_instruction_node.core.plan import Find, Pick, Plan
from icl_instruction_node.core.templates import template_plan
from icl_sim_node.core.layouts import LAYOUTS
from icl_sim_node.core.oracle import Node, Oracle, shortest_actions
from icl_sim_node.core.tasks import TaskVerifier, advance, start_state
from icl_sim_node.core.world import KitchenWorld, Pose, WorldConfig, WorldState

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


def reference_oracle(world: KitchenWorld, plan: Plan, roots: list[Node]) -> tuple[dict, dict]:
    """The first oracle, kept as the reference: the whole graph (edges in action order), then one
    backward BFS from the goals. Returns (distance per node, edges per node)."""
    edges: dict[Node, list[tuple[int, Node]]] = {node: [] for node in roots}
    frontier = deque(edges)
    while frontier:
        node = frontier.popleft()
        if node[1] == plan.n_stages:
            continue
        for action in range(plan.n_actions):
            after, outcome = world.transition(node[0], action)
            progress, _, failed = advance(world, plan, node[1], after, outcome)
            if failed is None and (after, progress) != node:
                edges[node].append((action, (after, progress)))
                if (after, progress) not in edges:
                    edges[(after, progress)] = []
                    frontier.append((after, progress))
    predecessors: dict[Node, list[Node]] = {}
    for node, out in edges.items():
        for _, successor in out:
            predecessors.setdefault(successor, []).append(node)
    distance = {node: 0 for node in edges if node[1] == plan.n_stages}
    frontier = deque(distance)
    while frontier:
        node = frontier.popleft()
        for previous in predecessors.get(node, []):
            if previous not in distance:
                distance[previous] = distance[node] + 1
                frontier.append(previous)
    return distance, edges


def reference_actions(distance: dict, edges: dict, node: Node) -> list[int] | None:
    """The reference oracle's shortest path from ``node``: lowest action ids first among equals."""
    if node not in distance:
        return None
    actions = []
    while distance[node] > 0:
        action, node = next((a, n) for a, n in edges[node] if distance.get(n) == distance[node] - 1)
        actions.append(action)
    return actions


def mid_path_nodes(world: KitchenWorld, plan: Plan, start: Node, actions: list[int]) -> list[Node]:
    """The nodes a path passes through (progress as the verifier counts it)."""
    nodes, (state, progress) = [], start
    for action in actions:
        state, outcome = world.transition(state, action)
        progress = advance(world, plan, progress, state, outcome)[0]
        nodes.append((state, progress))
    return nodes


@pytest.mark.parametrize("layout, plan", [
    ("tiny", PAPER_PLAN),
    ("tiny", PAPER_PLAN.stage(2)),
    ("tiny", Plan("take the bread, take the vase", (Pick("bread"), Pick("vase")))),  # unsolvable
    ("kitchen", parse_instruction(TABLE_I[4])),  # opens the fridge: starts with its door shut
    ("gen:0", template_plan("apple", "sink").stage(1)),
])
def test_the_distance_table_answers_exactly_as_the_whole_graph(layout: str, plan: Plan) -> None:
    with KitchenWorld(WorldConfig(layout=layout, image_size=32)) as world:
        starts = [(start_state(plan, pose), 0) for pose in world.free_poses()]
        distance, edges = reference_oracle(world, plan, starts)
        oracle = Oracle(world, plan)
        grown = Oracle(world, plan, roots=starts[:1])  # the others are explored as they are asked
        assert len(oracle) == len(edges)
        assert [grown.distance(*start) for start in starts[::-1]] == [distance.get(start) for start in starts[::-1]]
        assert [oracle.distance(*start) for start in starts] == [distance.get(start) for start in starts]
        assert len(grown) == len(oracle)
        for start in starts[::7]:
            expected = reference_actions(distance, edges, start)
            assert oracle.actions_from(*start) == grown.actions_from(*start) == expected
            for node in mid_path_nodes(world, plan, start, (expected or [])[:4]):
                assert oracle.distance(*node) == distance[node]
                assert oracle.actions_from(*node) == reference_actions(distance, edges, node)


def test_the_oracle_keeps_distances_not_the_graph() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        for _ in range(2):  # the world's own caches fill on the first searches
            Oracle(world, PAPER_PLAN)
        tracemalloc.start()
        try:
            oracle = Oracle(world, PAPER_PLAN)
            kept, _ = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert len(oracle) > 500
        assert kept < 100 * len(oracle)  # bytes per node; the whole graph took about 1000


def test_bad_plans_states_and_progress_are_errors_naming_them() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=32)) as world:
        with pytest.raises(ValueError, match="unknown object 'kettle' in layout 'tiny'"):
            Oracle(world, Plan("find the kettle", (Find("kettle"),)))
        with pytest.raises(ValueError, match=r"cell \(99, 0\) is not free \(it is wall\)"):
            Oracle(world, PAPER_PLAN, roots=[(WorldState(Pose(99, 0, 0)), 0)])
        oracle = Oracle(world, PAPER_PLAN)
        start = WorldState(world.free_poses()[0])
        for progress in (5, -1, 1.5):
            with pytest.raises(ValueError, match=rf"progress {progress} is not allowed; allowed: an int in 0..4"):
                oracle.actions_from(start, progress)
        with pytest.raises(ValueError, match="held object 'fridge' is not pickable"):
            oracle.distance(WorldState(start.pose, held="fridge"))
        assert oracle.distance(start, 4) == 0  # every subtask done already
