"""The policy node's episode bookkeeping, without ROS: which stage runs, when to act, when to stop.

The sim publishes a ``/sim/state`` document (and a frame) at start, after every primitive and
after every reset; ``step`` grows with every document, ``episode`` with every reset (see
:mod:`icl_sim_node.sim_session`). The policy keeps at most one action in flight: after an action
it waits for the ``"action"`` document that answers it before acting on the next frame, so a
reset or a re-published frame never makes it act twice on one view.

An episode starts with a plan, a sim reset (the episode id changes) or a restarted sim (its
step counter goes back, which also forgets the actions in flight). It ends at success (the
sim's task says so for this plan, or completes the last subtask of the running stage), at
failure, or after ``max_steps`` actions. :class:`EpisodeTracker` holds that state.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from icl_instruction_node.plan import Plan


@dataclass(frozen=True)
class SimProgress:
    """What the policy needs from one ``/sim/state`` document."""

    step: int
    event: str
    episode: int
    plan_text: str | None = None  # the plan the sim's task events are about (None: no task)
    completed: tuple[int, ...] = ()
    success: bool = False
    failed: bool = False

    @classmethod
    def from_state(cls, state: Any) -> "SimProgress":
        """Read a ``/sim/state`` JSON object; a missing or malformed field is a ``ValueError`` naming it."""
        if not isinstance(state, dict):
            raise ValueError(f"/sim/state must be a JSON object, got {type(state).__name__}")
        task = state.get("task") or {}
        if not isinstance(task, dict):
            raise ValueError(f"/sim/state field 'task' must be an object or null, got {task!r}")
        try:
            return cls(step=int(state["step"]), event=str(state["event"]), episode=int(state["episode"]),
                       plan_text=task.get("plan"), completed=tuple(int(k) for k in task.get("completed", ())),
                       success=bool(task.get("success", False)), failed=bool(task.get("failed", False)))
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"/sim/state has a missing or bad field: {error!r}") from None


class EpisodeTracker:
    """Plan, stage, step count, actions in flight and stop reason of the policy's episode."""

    def __init__(self, max_steps: int, stage: int = -1) -> None:
        if max_steps <= 0:
            raise ValueError(f"max_steps must be > 0, got {max_steps!r}")
        self.max_steps = max_steps
        self.requested_stage = stage
        self.plan: Plan | None = None
        self.stage_index = 0
        self.step = 0
        self.in_flight = 0  # actions sent whose "action" document has not arrived yet
        self.reason = ""  # why the episode stopped: "" while running, "success", "failed", "max_steps"
        self.episodes = 0
        self._sim_episode: int | None = None
        self.sim_step = 0  # the step counter of the newest sim document

    @property
    def done(self) -> bool:
        """True once the episode has stopped (success, failure or max_steps)."""
        return bool(self.reason)

    @property
    def stage_text(self) -> str:
        """The cumulative instruction text of the running stage (what the MDQN reads)."""
        if self.plan is None:
            raise ValueError("no plan yet")
        return self.plan.stages[self.stage_index]

    def set_plan(self, plan: Plan) -> None:
        """Take a new plan; the stage is the requested one (negative: counted from the end)."""
        index = self.requested_stage if self.requested_stage >= 0 else plan.n_stages + self.requested_stage
        if not 0 <= index < plan.n_stages:
            raise ValueError(f"stage {self.requested_stage} out of range for a plan of {plan.n_stages} stages "
                             f"(allowed {-plan.n_stages}..{plan.n_stages - 1})")
        self.plan = plan
        self.stage_index = index
        self.new_episode()

    def new_episode(self) -> None:
        """Start counting steps again (actions in flight stay counted)."""
        self.step = 0
        self.reason = ""
        self.episodes += 1

    def on_sim_progress(self, progress: SimProgress) -> str:
        """Update from one sim document; returns ``"restart"``, ``"reset"``, ``"duplicate"`` or ``""``.

        A document of the newest step again (DDS may deliver a latched sample twice) is ignored.
        """
        if progress.step == self.sim_step:
            return "duplicate"
        restarted = progress.step < self.sim_step
        reset = self._sim_episode is not None and progress.episode != self._sim_episode
        self.sim_step, self._sim_episode = progress.step, progress.episode
        if restarted:
            self.in_flight = 0
        elif progress.event == "action":
            self.in_flight = max(0, self.in_flight - 1)
        if restarted or reset:
            self.new_episode()
        if self.plan is not None and not self.done and progress.plan_text in (self.plan.text, *self.plan.stages):
            if progress.success or self.stage_index in progress.completed:
                self.reason = "success"
            elif progress.failed:
                self.reason = "failed"
        return "restart" if restarted else "reset" if reset else ""

    def ready_to_act(self) -> bool:
        """True when there is a plan, the episode runs and no action waits for its answer."""
        return self.plan is not None and not self.done and self.in_flight == 0

    def count_action(self) -> None:
        """Record one action sent; stops the episode at ``max_steps``."""
        self.step += 1
        self.in_flight += 1
        if self.step >= self.max_steps and not self.done:
            self.reason = "max_steps"

    def forget_in_flight(self) -> None:
        """Give up waiting for the answers of the actions in flight (the sim lost them)."""
        self.in_flight = 0
