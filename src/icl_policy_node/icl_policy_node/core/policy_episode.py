"""The policy node's episode bookkeeping, without ROS: which stage runs, when to act, when to stop.

The sim publishes a ``/sim/state`` document (a :class:`~icl_sim_node.core.sim_state.SimState`,
with a frame) at start, after every primitive and after every reset; ``step`` grows with every
document, ``episode`` with every reset. The policy keeps at most one action in flight: after an
action it waits for the ``"action"`` document that answers it before acting on the next frame, so
a reset or a re-published frame never makes it act twice on one view. It acts only while the
sim's newest document says that the sim verifies the running stage: a view from before the sim
took the plan is not the plan's (a plan restarts an episode that has not moved yet).

An episode starts with a plan, a sim reset (the episode id changes) or a restarted sim (its
step counter goes back, which also forgets the actions in flight). It ends at success (the
sim's task, about the running stage's plan or one it is a stage of, succeeds or completes the
stage's last subtask), at failure, or after ``max_steps`` actions. :class:`EpisodeTracker`
holds that state.

**Camera mode** (``verified=False``; a real robot or Gazebo: a camera and no ``/sim/state``):
nothing answers an action and nothing verifies the task, so the tracker only counts. An episode
starts with a plan and ends after ``max_steps`` actions or when the next plan comes; success and
failure are never known. :class:`FramePacer` paces it: one action per frame received after the
previous action, and at least ``min_period`` seconds between two actions.
"""
from __future__ import annotations

import math
from typing import Generic, TypeVar

from icl_instruction_node.core.plan import Plan
from icl_sim_node.core.sim_state import SimState, Stamp, TaskStatus

Frame = TypeVar("Frame")


class EpisodeTracker:
    """Plan, stage, step count, actions in flight and stop reason of the policy's episode."""

    def __init__(self, max_steps: int, stage: int = -1, verified: bool = True) -> None:
        """``verified=False`` is camera mode: no sim answers actions or verifies the task."""
        if max_steps <= 0:
            raise ValueError(f"max_steps must be > 0, got {max_steps!r}")
        self.max_steps = max_steps
        self.requested_stage = stage
        self.verified = verified
        self.plan: Plan | None = None
        self.stage_index = 0
        self._stage_plan: Plan | None = None
        self.step = 0
        self.in_flight = 0  # actions sent whose "action" document has not arrived yet
        self.reason = ""  # why the episode stopped: "" while running, "success", "failed", "max_steps"
        self.episodes = 0
        self._sim_episode: int | None = None
        self.sim_step = 0  # the step counter of the newest sim document
        self._sim_task: TaskStatus | None = None  # the task of the newest sim document

    @property
    def done(self) -> bool:
        """True once the episode has stopped (success, failure or max_steps)."""
        return bool(self.reason)

    @property
    def stage_plan(self) -> Plan:
        """The plan of the running stage (what the MDQN follows; its ``model_text`` is what it reads)."""
        if self._stage_plan is None:
            raise ValueError("no plan yet")
        return self._stage_plan

    def set_plan(self, plan: Plan) -> None:
        """Take a new plan; the stage is the requested one (negative: counted from the end)."""
        index = stage_index(self.requested_stage, plan)
        self.plan = plan
        self.stage_index = index
        self._stage_plan = plan.stage(index)
        self.new_episode()

    def new_episode(self) -> None:
        """Start counting steps again (actions in flight stay counted)."""
        self.step = 0
        self.reason = ""
        self.episodes += 1

    def on_sim_state(self, state: SimState) -> str:
        """Update from one sim document; returns ``"restart"``, ``"reset"``, ``"duplicate"`` or ``""``.

        A document of the newest step again (DDS may deliver a latched sample twice) is ignored.
        """
        if state.step == self.sim_step:
            return "duplicate"
        restarted = state.step < self.sim_step
        reset = self._sim_episode is not None and state.episode != self._sim_episode
        self.sim_step, self._sim_episode, self._sim_task = state.step, state.episode, state.task
        if restarted:
            self.in_flight = 0
        elif state.event == "action":
            self.in_flight = max(0, self.in_flight - 1)
        if restarted or reset:
            self.new_episode()
        if state.task is not None and not self.done and self._verifies_stage(state.task):
            if state.task.success or self.stage_index in state.task.completed:
                self.reason = "success"
            elif state.task.failed:
                self.reason = "failed"
        return "restart" if restarted else "reset" if reset else ""

    def _verifies_stage(self, task: TaskStatus) -> bool:
        """Whether the sim's task is the running stage: its plan is the stage plan, or a longer plan
        the stage plan is a stage of (by structure, never by text)."""
        if self._stage_plan is None or task.plan.n_stages <= self.stage_index:
            return False
        # Plan.stage(k) == stage plan, without building the stage (this runs on every document)
        return task.plan.subtasks[: self.stage_index + 1] == self._stage_plan.subtasks

    def ready_to_act(self) -> bool:
        """True when there is a plan, the episode runs and (unless in camera mode) the sim verifies
        the running stage and no action waits for its answer."""
        if self.plan is None or self.done:
            return False
        return not self.verified or (self.in_flight == 0 and self._sim_task is not None
                                     and self._verifies_stage(self._sim_task))

    def count_action(self) -> None:
        """Record one action sent (in flight until the sim answers it, unless in camera mode); stops
        the episode at ``max_steps``."""
        self.step += 1
        self.in_flight += int(self.verified)
        if self.step >= self.max_steps and not self.done:
            self.reason = "max_steps"

    def forget_in_flight(self) -> None:
        """Give up waiting for the answers of the actions in flight (the sim lost them)."""
        self.in_flight = 0


def stage_index(stage: int, plan: Plan) -> int:
    """The 0-based index of curriculum stage ``stage`` of ``plan`` (negative: counted from the end);
    a stage the plan does not have is a ValueError saying which it has."""
    index = stage if stage >= 0 else plan.n_stages + stage
    if not 0 <= index < plan.n_stages:
        raise ValueError(f"stage {stage} out of range for a plan of {plan.n_stages} stages "
                         f"(allowed {-plan.n_stages}..{plan.n_stages - 1})")
    return index


class FramePacer(Generic[Frame]):
    """Camera mode's pace: act on the newest frame received since the previous action, at most
    once per ``min_period`` seconds. Times are the caller's monotonic clock, in seconds."""

    def __init__(self, min_period: float) -> None:
        if not min_period >= 0 or math.isinf(min_period):
            raise ValueError(f"min_action_period must be a finite number >= 0, got {min_period!r}")
        self.min_period = min_period
        self.pending: Frame | None = None  # the newest frame since the previous action
        self._last_stamp: Stamp | None = None
        self._acted_at = -math.inf

    def add_frame(self, stamp: Stamp, frame: Frame) -> bool:
        """Keep ``frame`` as the one to act on; False (ignored) for the stamp of the frame before
        (the same frame delivered again, e.g. latched)."""
        if stamp == self._last_stamp:
            return False
        self._last_stamp, self.pending = stamp, frame
        return True

    def wait_time(self, now: float) -> float:
        """Seconds until :attr:`pending` may be acted on: 0 now, ``inf`` without a new frame."""
        if self.pending is None:
            return math.inf
        return max(0.0, self._acted_at + self.min_period - now)

    def acted(self, now: float) -> None:
        """The pending frame was acted on at ``now``: wait for the next one."""
        self.pending = None
        self._acted_at = now
