"""Oracle planner: shortest action sequences for a plan, by breadth-first search.

A search node is ``(world state, task progress)``; world states are (cell, heading, held,
placed, object states), so the search covers cell, heading, object states and progress. Edges are the plan's stage actions
(:attr:`~icl_instruction_node.core.plan.Plan.n_actions`) under the world's own transition and the verifier's
own :func:`icl_sim_node.core.tasks.advance`, so the oracle sees exactly what an agent would; steps that
fail the episode are not edges. The graph reachable from the roots is built once, then one
backward BFS from the goal nodes gives the distance of every node, so the shortest-path length
from any start is a dictionary look-up.
"""
from __future__ import annotations

from collections import deque
from typing import Iterable

from icl_instruction_node.core.plan import Plan

from icl_sim_node.core.tasks import advance, check_plan, start_state
from icl_sim_node.core.world import KitchenWorld, WorldState

Node = tuple[WorldState, int]


class Oracle:
    """Shortest paths to the completion of ``plan`` from ``roots`` (default: the plan's
    :func:`~icl_sim_node.core.tasks.start_state` at every free pose, no subtask done)."""

    def __init__(self, world: KitchenWorld, plan: Plan, roots: Iterable[Node] | None = None) -> None:
        check_plan(world, plan)
        self.world, self.plan = world, plan
        self.n_actions = plan.n_actions
        starts = list(roots) if roots is not None else [(start_state(plan, pose), 0) for pose in world.free_poses()]
        self._edges: dict[Node, list[tuple[int, Node]]] = {}
        self._distance: dict[Node, int] = {}
        self._explore(starts)
        self._measure()

    def _explore(self, starts: list[Node]) -> None:
        frontier = deque(node for node in starts if node not in self._edges)
        self._edges.update({node: [] for node in frontier})
        while frontier:
            node = frontier.popleft()
            state, progress = node
            if progress == self.plan.n_stages:
                continue
            for action in range(self.n_actions):
                after, outcome = self.world.transition(state, action)
                new_progress, _, failed = advance(self.world, self.plan, progress, after, outcome)
                successor = (after, new_progress)
                if failed is not None or successor == node:
                    continue
                self._edges[node].append((action, successor))
                if successor not in self._edges:
                    self._edges[successor] = []
                    frontier.append(successor)

    def _measure(self) -> None:
        predecessors: dict[Node, list[Node]] = {}
        for node, edges in self._edges.items():
            for _, successor in edges:
                predecessors.setdefault(successor, []).append(node)
        goals = [node for node in self._edges if node[1] == self.plan.n_stages]
        self._distance = {goal: 0 for goal in goals}
        frontier = deque(goals)
        while frontier:
            node = frontier.popleft()
            for previous in predecessors.get(node, []):
                if previous not in self._distance:
                    self._distance[previous] = self._distance[node] + 1
                    frontier.append(previous)

    def _node(self, state: WorldState, progress: int) -> Node:
        node = (state, progress)
        if node not in self._edges:
            self._explore([node])
            self._measure()
        return node

    def distance(self, state: WorldState, progress: int = 0) -> int | None:
        """Fewest actions from ``state`` (with ``progress`` subtasks done) to success, or None."""
        return self._distance.get(self._node(state, progress))

    def actions_from(self, state: WorldState, progress: int = 0) -> list[int] | None:
        """A shortest action sequence from ``state`` to success (lowest action ids first among
        equals), or None if the plan cannot be completed from there."""
        node = self._node(state, progress)
        if node not in self._distance:
            return None
        actions: list[int] = []
        while self._distance[node] > 0:
            action, node = next((a, n) for a, n in self._edges[node] if self._distance.get(n) == self._distance[node] - 1)
            actions.append(action)
        return actions

    def __len__(self) -> int:
        """Number of search nodes built."""
        return len(self._edges)


def shortest_actions(world: KitchenWorld, plan: Plan, progress: int = 0) -> list[int] | None:
    """A shortest action sequence completing ``plan`` from the world's current state (with the
    first ``progress`` subtasks already done), or None if none exists."""
    start = (world.state, progress)
    return Oracle(world, plan, roots=[start]).actions_from(*start)
