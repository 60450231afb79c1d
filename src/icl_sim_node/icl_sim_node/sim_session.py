"""The sim node's state machine without rclpy: world, task verifier, counters and ``/sim/state``.

:class:`SimSession` owns a :class:`KitchenWorld` and the plan last received on
``/instruction/stages``. Every call that changes something returns the ``/sim/state`` document
(a JSON-able dict) to publish:

``{"step": n, "event": "reset"|"action"|"plan"|"plan_error", "episode": e, "episode_step": k,
"ground_truth": {...}, "state_key": [...], "outcome": {...}|null, "task": {...}|null,
"error": str|null}``

``step`` grows by one with every document (it never goes back, not even on reset). ``task`` is
``null`` while there is no plan; otherwise it holds the plan text, the verified stage, the
reward of the last step, the subtasks it completed, ``success``/``failed``/``reason``/``done``.
A plan that is not valid gives a ``plan_error`` document and is dropped; one that names an
object this layout lacks (or a stage it does not have) gives a ``plan_error`` document, and no
task is verified until a reset can start it.
"""
from __future__ import annotations

from typing import Any

from icl_instruction_node.plan import Plan

from icl_sim_node.tasks import RewardConfig, TaskEvent, TaskVerifier
from icl_sim_node.world import Action, KitchenWorld, StepOutcome

WHOLE_PLAN = -1


class SimSession:
    """One simulated robot: episodes, primitive actions and the task of the current plan."""

    def __init__(self, world: KitchenWorld, reward: RewardConfig | None = None):
        self.world = world
        self.reward = reward or RewardConfig()
        self.step = 0
        self.episode = 0
        self.episode_step = 0
        self.plan: Plan | None = None
        self.stage = WHOLE_PLAN
        self._verifier: TaskVerifier | None = None
        self._last_task: dict[str, Any] | None = None

    # --- changes -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, stage: int = WHOLE_PLAN) -> dict[str, Any]:
        """Start a new episode (``seed`` reseeds the world's start-pose generator)."""
        self.world.reset(seed=seed)
        self.episode += 1
        self.episode_step = 0
        self.stage = stage
        error = self._start_task()
        return self._document("reset", error=error)

    def act(self, action: int) -> tuple[StepOutcome, dict[str, Any]]:
        """Carry out one primitive; return its outcome and the state document."""
        outcome = self.world.step(action)
        self.episode_step += 1
        if self._verifier is not None and not self._verifier.done:
            self._last_task = self._task_dict(self._verifier.update(self.world, outcome))
        elif self._last_task is not None:  # the episode's task is over: nothing more is paid
            self._last_task = {**self._last_task, "reward": 0.0, "completed": []}
        return outcome, self._document("action", outcome=outcome)

    def gripper(self, pick: bool) -> tuple[bool, str, dict[str, Any]]:
        """``/gripper``: pick up (True) or place (False); ``(success, what happened, document)``."""
        outcome, document = self.act(Action.PICK if pick else Action.PLACE)
        return outcome.event in ("picked", "placed"), describe(outcome), document

    def set_plan(self, plan_json: str) -> dict[str, Any]:
        """Take a plan (JSON of DESIGN.md) for the current episode; bad plans are reported."""
        try:
            self.plan = Plan.from_json(plan_json)
        except (ValueError, RecursionError) as error:  # json.loads raises RecursionError on deep nesting
            self.plan, self._verifier, self._last_task = None, None, None
            reason = "plan JSON is nested too deeply" if isinstance(error, RecursionError) else str(error)
            return self._document("plan_error", error=reason)
        error = self._start_task()
        return self._document("plan_error" if error else "plan", error=error)

    # --- helpers -------------------------------------------------------------------------
    def _start_task(self) -> str | None:
        """Verify the current plan (or its stage) from the current state; an error message or None."""
        self._verifier, self._last_task = None, None
        if self.plan is None:
            return None
        try:
            plan = self.plan if self.stage == WHOLE_PLAN else self.plan.stage(self.stage)
            verifier = TaskVerifier(plan, self.reward)
            verifier.reset(self.world)
        except ValueError as error:  # kept: a later reset with another stage may verify it
            return str(error)
        self._verifier = verifier
        self._last_task = self._task_dict(None)
        return None

    def _task_dict(self, event: TaskEvent | None) -> dict[str, Any]:
        verifier = self._verifier
        assert verifier is not None
        result = {"plan": verifier.plan.text, "stage": self.stage, "n_subtasks": verifier.plan.n_stages,
                  "reward": 0.0, "completed": [], "success": False, "failed": False, "reason": None,
                  "subtask_index": verifier.subtask_index}
        if event is not None:
            result.update(event.to_dict())
        result["done"] = verifier.done
        return result

    def _document(self, event: str, outcome: StepOutcome | None = None, error: str | None = None) -> dict[str, Any]:
        self.step += 1
        return {
            "step": self.step,
            "event": event,
            "episode": self.episode,
            "episode_step": self.episode_step,
            "ground_truth": self.world.ground_truth(),
            "state_key": _jsonable(self.world.state_key()),
            "outcome": outcome.to_dict() if outcome is not None else None,
            "task": self._last_task,
            "error": error,
        }


def describe(outcome: StepOutcome) -> str:
    """A short sentence for a gripper outcome, e.g. "picked bread" or "hand empty"."""
    if outcome.event == "picked":
        return f"picked {outcome.object}"
    if outcome.event == "placed":
        return f"placed {outcome.object} {outcome.relation} {outcome.receptacle}"
    return outcome.reason or outcome.event


def _jsonable(value: Any) -> Any:
    """Tuples (nested) as lists."""
    if isinstance(value, (tuple, list)):
        return [_jsonable(item) for item in value]
    return value
