"""Oracle planner: shortest action sequences for a plan, by breadth-first search.

A search node is ``(world state, task progress)``; world states are (cell, heading, held,
placed, object states), so the search covers cell, heading, object states and progress. Edges are
the plan's stage actions (:attr:`~icl_instruction_node.core.plan.Plan.n_actions`) under the world's
own transition and the verifier's own :func:`icl_sim_node.core.tasks.advance`, so the oracle sees
exactly what an agent would; steps that fail the episode are not edges. The graph reachable from
the roots is explored once, then one backward BFS from the goal nodes gives the distance of every
node, so the shortest-path length from any start is a table look-up.

Only the distances are kept, the graph is dropped once they are measured: a node's successors are
recomputed on demand (the world's transition is pure), and a node is stored as one entry of a
distance row per "rest" (held object, placements, object states and progress: everything but the
pose), indexed by the pose's place on the layout grid. A plan's table is a few rows of
``4 x width x height`` int32.
"""
from __future__ import annotations

from array import array
from collections import deque
from dataclasses import fields
from operator import attrgetter
from typing import Iterable, Iterator

import numpy as np

from icl_instruction_node.core.plan import Plan

from icl_sim_node.core.tasks import advance, check_plan, start_state
from icl_sim_node.core.world import KitchenWorld, WorldState

Node = tuple[WorldState, int]
#: Distance-table entries that are not distances: a node never reached, and one reached from
#: which the plan cannot be completed.
UNSEEN, UNSOLVABLE = -2, -1
#: A world state's fields besides its pose (with the progress: a node's rest).
_REST_OF = attrgetter(*(field.name for field in fields(WorldState) if field.name != "pose"))


class Oracle:
    """Shortest paths to the completion of ``plan`` from ``roots`` (default: the plan's
    :func:`~icl_sim_node.core.tasks.start_state` at every free pose, no subtask done)."""

    def __init__(self, world: KitchenWorld, plan: Plan, roots: Iterable[Node] | None = None) -> None:
        check_plan(world, plan)
        self.world, self.plan = world, plan
        self.n_actions = plan.n_actions
        self._width = world.layout.width
        self._row_length = 4 * world.layout.width * world.layout.height
        self._rests: dict[tuple, int] = {}  # a node's rest -> its row in _rows
        self._rows: list[np.ndarray] = []  # per rest: UNSEEN, UNSOLVABLE or the distance, per grid pose
        self._size = 0
        starts = list(roots) if roots is not None else [(start_state(plan, pose), 0) for pose in world.free_poses()]
        for state, progress in starts:
            self._check(state, progress)
        self._add(starts)

    def _key(self, state: WorldState, progress: int) -> int:
        """The node's place in the table: row (its rest, a new row if unseen) x grid pose."""
        rest = (_REST_OF(state), progress)
        row = self._rests.get(rest)
        if row is None:
            row = self._rests[rest] = len(self._rows)
            self._rows.append(np.full(self._row_length, UNSEEN, dtype=np.int32))
        pose = state.pose
        return row * self._row_length + (pose.y * self._width + pose.x) * 4 + pose.heading

    def _entry(self, key: int) -> int:
        row, place = divmod(key, self._row_length)
        return int(self._rows[row][place])

    def _successors(self, state: WorldState, progress: int) -> Iterator[tuple[int, WorldState, int]]:
        """``(action, state after, progress after)`` of every stage action that does not fail the episode."""
        for action in range(self.n_actions):
            after, outcome = self.world.transition(state, action)
            new_progress, _, failed = advance(self.world, self.plan, progress, after, outcome)
            if failed is None:
                yield action, after, new_progress

    def _add(self, starts: list[Node]) -> None:
        """Explore the nodes reachable from ``starts`` that are not in the table yet, then measure
        their distances (the nodes in the table already keep theirs: what they reach is in it)."""
        keys, goals, exits, sources, targets = self._explore(starts)
        distances = _measure(len(keys), goals, exits, np.frombuffer(sources, np.int64), np.frombuffer(targets, np.int64))
        for key, distance in zip(keys, distances):
            row, place = divmod(key, self._row_length)
            self._rows[row][place] = distance
        self._size += len(keys)

    def _explore(self, starts: list[Node]) -> tuple[list[int], list[int], list[tuple[int, int]], array, array]:
        """Forward BFS over the nodes not in the table: their keys, then (by place in the keys)
        the goals, the exits ``(node, 1 + distance of a successor in the table)`` and the edges
        between them as parallel ``sources`` / ``targets``."""
        places: dict[int, int] = {}  # key of each new node -> its place in keys
        keys: list[int] = []
        frontier: deque[tuple[WorldState, int, int]] = deque()

        def reach(state: WorldState, progress: int, key: int) -> int:
            places[key] = len(keys)
            keys.append(key)
            frontier.append((state, progress, places[key]))
            return places[key]

        for state, progress in starts:
            key = self._key(state, progress)
            if key not in places and self._entry(key) == UNSEEN:
                reach(state, progress, key)
        goals: list[int] = []
        exits: list[tuple[int, int]] = []
        sources, targets = array("q"), array("q")
        while frontier:
            state, progress, here = frontier.popleft()
            if progress == self.plan.n_stages:
                goals.append(here)
                continue
            for _, after, new_progress in self._successors(state, progress):
                key = self._key(after, new_progress)
                there = places.get(key)
                if there is None:
                    known = self._entry(key)
                    if known != UNSEEN:
                        if known != UNSOLVABLE:
                            exits.append((here, known + 1))
                        continue
                    there = reach(after, new_progress, key)
                if there != here:
                    sources.append(here)
                    targets.append(there)
        return keys, goals, exits, sources, targets

    def _check(self, state: WorldState, progress: int) -> None:
        """A ValueError naming the problem unless the world can be in ``state`` and ``progress``
        counts subtasks of the plan."""
        self.world.check_state(state)
        if isinstance(progress, bool) or not isinstance(progress, int) or not 0 <= progress <= self.plan.n_stages:
            raise ValueError(f"progress {progress!r} is not allowed; allowed: an int in 0..{self.plan.n_stages}")

    def distance(self, state: WorldState, progress: int = 0) -> int | None:
        """Fewest actions from ``state`` (with ``progress`` subtasks done) to success, or None."""
        self._check(state, progress)
        key = self._key(state, progress)
        if self._entry(key) == UNSEEN:
            self._add([(state, progress)])
        distance = self._entry(key)
        return None if distance == UNSOLVABLE else distance

    def actions_from(self, state: WorldState, progress: int = 0) -> list[int] | None:
        """A shortest action sequence from ``state`` to success (lowest action ids first among
        equals), or None if the plan cannot be completed from there."""
        distance = self.distance(state, progress)
        if distance is None:
            return None
        actions: list[int] = []
        for remaining in range(distance - 1, -1, -1):
            action, state, progress = next(step for step in self._successors(state, progress)
                                           if self._entry(self._key(step[1], step[2])) == remaining)
            actions.append(action)
        return actions

    def __len__(self) -> int:
        """Number of search nodes built."""
        return self._size


def _measure(n_nodes: int, goals: list[int], exits: list[tuple[int, int]],
             sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Backward BFS over the edges ``sources[i] -> targets[i]`` of ``n_nodes`` nodes: each node's
    fewest steps to a goal (distance 0) or to an exit (its given distance), UNSOLVABLE if none."""
    order = np.argsort(targets, kind="stable")
    predecessors = sources[order].tolist()
    starts = np.searchsorted(targets[order], np.arange(n_nodes + 1)).tolist()
    distances = [UNSOLVABLE] * n_nodes
    pending: dict[int, list[int]] = {0: list(goals)}
    for node, distance in exits:
        pending.setdefault(distance, []).append(node)
    level = 0
    while pending:
        for node in pending.pop(level, []):
            if distances[node] == UNSOLVABLE:
                distances[node] = level
                pending.setdefault(level + 1, []).extend(predecessors[starts[node]:starts[node + 1]])
        level += 1
    return np.asarray(distances, dtype=np.int32)


def shortest_actions(world: KitchenWorld, plan: Plan, progress: int = 0) -> list[int] | None:
    """A shortest action sequence completing ``plan`` from the world's current state (with the
    first ``progress`` subtasks already done), or None if none exists."""
    start = (world.state, progress)
    return Oracle(world, plan, roots=[start]).actions_from(*start)
