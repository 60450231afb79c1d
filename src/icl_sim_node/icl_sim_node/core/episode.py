"""The one episode core: :class:`TaskEpisode` = world + plan + reward config + start sampler.

It is the only place that resets, steps, verifies and counts. The gymnasium env
(:mod:`icl_sim_node.core.env`), the trainer's in-process backend and the sim node's
:class:`~icl_sim_node.core.sim_session.SimSession` all wrap it, so they draw the same episodes.

The start rule (one for all of them): an episode of a plan starts in the plan's
:func:`~icl_sim_node.core.tasks.start_state` on a pose of the chosen :data:`START_SETS` part of
the layout's seeded train / held-out split from which the plan can be completed and whose first
subtask is not already done. The split depends only on the layout's
free poses and :data:`SPLIT_SEED` (never on a run's seed), so held-out poses stay held out; every
layout is split on its own, so it works for any number of layouts.

Several episodes may share one world (the trainer runs ``n_envs`` of them): each keeps its own
state and moves the world there before it steps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icl_instruction_node.core.plan import Plan

from icl_sim_node.core.oracle import Oracle
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.tasks import TaskEvent, TaskVerifier, start_state
from icl_sim_node.core.world import ACTION_NAMES, KitchenWorld, Pose, StepOutcome, WorldState, check_action

#: The split of start poses never depends on a run's seed, so held-out poses stay held out.
SPLIT_SEED = 12345
#: Which part of the split an episode starts in.
START_SETS: tuple[str, ...] = ("train", "heldout", "all")
#: The share of a layout's free poses held out for evaluation.
HOLDOUT_FRACTION = 0.2


class StartSampler:
    """A layout's seeded train / held-out split of free poses, and the start rule on top of it.

    Oracles (one BFS per plan) and the start poses of each (plan, start set) are built once.
    """

    def __init__(self, world: KitchenWorld, holdout_fraction: float = HOLDOUT_FRACTION) -> None:
        if not 0.0 <= holdout_fraction < 1.0:
            raise ValueError(f"holdout_fraction must be in [0, 1), got {holdout_fraction!r}")
        self.world = world
        self.holdout_fraction = holdout_fraction
        poses = world.free_poses()
        order = np.random.default_rng(SPLIT_SEED).permutation(len(poses))
        n_heldout = int(round(holdout_fraction * len(poses)))
        self._split = {
            "train": sorted(poses[i] for i in order[n_heldout:]),
            "heldout": sorted(poses[i] for i in order[:n_heldout]),
            "all": sorted(poses),
        }
        self._oracles: dict[Plan, Oracle] = {}
        self._starts: dict[tuple[Plan, str], list[Pose]] = {}

    def poses(self, start_set: str) -> list[Pose]:
        """The free poses of one part of the split (no plan involved)."""
        return self._split[check_start_set(start_set)]

    def oracle(self, plan: Plan) -> Oracle:
        """The oracle of ``plan``, built once."""
        if plan not in self._oracles:
            self._oracles[plan] = Oracle(self.world, plan)
        return self._oracles[plan]

    def starts(self, plan: Plan, start_set: str) -> list[Pose]:
        """Poses of ``start_set`` that an episode of ``plan`` may start from (the start rule)."""
        key = (plan, check_start_set(start_set))
        if key not in self._starts:
            oracle = self.oracle(plan)
            first = plan.subtasks[0]
            states = [start_state(plan, pose) for pose in self._split[start_set]]
            self._starts[key] = [
                state.pose for state in states
                if oracle.distance(state) is not None and not first.verify(self.world, state)
            ]
            if not self._starts[key]:
                raise ValueError(f"plan {plan.text!r} cannot start from any {start_set!r} pose of layout "
                                 f"{self.world.layout.name!r}")
        return self._starts[key]

    def draw(self, plan: Plan | None, start_set: str, rng: np.random.Generator) -> Pose:
        """One start pose of ``plan`` (any pose of the set without a plan), drawn with ``rng``."""
        poses = self.starts(plan, start_set) if plan is not None else self.poses(start_set)
        return poses[int(rng.integers(len(poses)))]


def check_start_set(start_set: str) -> str:
    """``start_set`` if it is one of :data:`START_SETS`, else a ``ValueError`` naming it."""
    if start_set not in START_SETS:
        raise ValueError(f"unknown start set {start_set!r}; supported: {', '.join(START_SETS)}")
    return start_set


@dataclass(frozen=True)
class EpisodeStep:
    """What one action did: the world's outcome and, while a task runs, the verifier's event."""

    outcome: StepOutcome
    event: TaskEvent | None  # None: no plan, or the plan's task was already over (nothing is paid)
    steps: int  # actions taken in this episode, this one included
    truncated: bool  # the step limit ended a task that is not done
    events: tuple[str, ...] = ()  # readable task events, e.g. ("completed 0: find bread", "success")
    masked: bool = False  # the action is masked for the running plan: a no-op (see TaskEpisode)

    @property
    def reward(self) -> float:
        """The step's reward (0 without a running task)."""
        return self.event.reward if self.event is not None else 0.0

    @property
    def terminated(self) -> bool:
        """Whether this step ended the task (success or failure)."""
        return self.event is not None and self.event.done


class TaskEpisode:
    """One episode of a plan in a world: reset, step, verify, count (see the module docstring).

    ``max_steps`` (optional): every step from that many actions on reports ``truncated`` while
    the task is not done (gymnasium's rule; the caller decides to reset). After the task is done
    the world still moves (the sim node keeps driving), but nothing more is verified or paid.

    **Masked actions.** While a task runs, an action the plan does not use (not in its
    :attr:`~icl_instruction_node.core.plan.Plan.action_ids`, what ``action_masks()`` marks false)
    is a no-op: the world does not change, the step is counted and paid the step penalty like any
    other, and the step says ``masked`` (its outcome's event is ``"masked"``). So an agent that
    ignores the mask (SB3's DQN) loses a step, never the episode. With ``mask_actions=False``
    every action is carried out as in the full world (the sim node's services: ``/open`` with
    ``data: false`` closes, though no plan closes anything).
    """

    def __init__(self, world: KitchenWorld, reward: RewardConfig | None = None,
                 sampler: StartSampler | None = None, max_steps: int | None = None,
                 mask_actions: bool = True) -> None:
        if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
            raise ValueError(f"max_steps {max_steps!r} is not allowed; allowed: an int >= 1")
        self.mask_actions = mask_actions
        self.world = world
        self.reward = reward or RewardConfig()
        self.sampler = sampler or StartSampler(world)
        self.max_steps = max_steps
        self.plan: Plan | None = None
        self.state: WorldState = world.state
        self.steps = 0
        self.shortest: int | None = None  # oracle length from the start (None: no plan)
        self._verifier: TaskVerifier | None = None

    # --- changes -------------------------------------------------------------------------
    def reset(self, plan: Plan | None, rng: np.random.Generator | None = None, start_set: str = "train",
              start: Pose | tuple[int, int, int] | None = None) -> WorldState:
        """Start an episode of ``plan`` (None: no task) in its start state at ``start`` or at a
        pose drawn with ``rng`` by the start rule from ``start_set``."""
        if start is None:
            start = self.sampler.draw(plan, start_set, rng if rng is not None else np.random.default_rng())
        self.state = start_state(plan, self.world.reset(start_pose=start).pose)
        self.world.set_state(self.state)
        self.steps = 0
        self.start_task(plan)
        return self.state

    def start_task(self, plan: Plan | None) -> None:
        """Verify ``plan`` from the current state on (the sim node takes plans mid-episode).

        A plan that names an object this layout lacks, or needs more stage rewards than the
        reward config has, is a ``ValueError``; then no task runs.
        """
        self.plan, self._verifier, self.shortest = None, None, None
        if plan is None:
            return
        verifier = TaskVerifier(plan, self.reward)
        verifier.reset(self.world)
        self.plan, self._verifier = plan, verifier
        self.shortest = self.sampler.oracle(plan).distance(self.state)

    def step(self, action: int) -> EpisodeStep:
        """Carry out one primitive from this episode's state and judge it."""
        action = check_action(action)
        self.world.set_state(self.state)
        masked = self.is_masked(action)
        if masked:
            outcome = StepOutcome(action, "masked", reason=f"action {action} ({ACTION_NAMES[action]}) is masked: the "
                                                           f"plan uses {', '.join(map(str, self.plan.action_ids))}")
        else:
            outcome = self.world.step(action)
            self.state = self.world.state
        self.steps += 1
        event = self._verifier.update(self.world, outcome) if self._verifier is not None and not self.over else None
        truncated = event is not None and not event.done and self.max_steps is not None and self.steps >= self.max_steps
        return EpisodeStep(outcome, event, self.steps, truncated, self._events(event), masked)

    def is_masked(self, action: int) -> bool:
        """Whether ``action`` is a no-op now: masking is on, a task runs, and its plan does not use
        the action (see the class docstring)."""
        return (self.mask_actions and self.plan is not None and not self.over
                and action not in self.plan.action_ids)

    def _events(self, event: TaskEvent | None) -> tuple[str, ...]:
        if event is None or self.plan is None:
            return ()
        done = [f"completed {i}: {self.plan.subtasks[i].verb} {self.plan.subtasks[i].object}" for i in event.completed]
        ending = ["success"] if event.success else [f"failed: {event.reason}"] if event.failed else []
        return tuple(done + ending)

    # --- views ---------------------------------------------------------------------------
    @property
    def subtask_index(self) -> int:
        """How many subtasks of the plan are done."""
        return self._verifier.subtask_index if self._verifier is not None else 0

    @property
    def over(self) -> bool:
        """Whether the task ended by success or failure (False without a plan)."""
        return self._verifier is not None and self._verifier.done

    def oracle_actions(self) -> list[int] | None:
        """A shortest action sequence finishing the task from where it stands, or None."""
        if self.plan is None:
            return None
        return self.sampler.oracle(self.plan).actions_from(self.state, self.subtask_index)
