"""The sim's messages as types, without rclpy: :class:`SimState` (``/sim/state``), :class:`TaskRequest`
(a plan, optionally with the reward to pay, on the sim's plan topic) and :class:`FramePairing`,
the one listener helper that pairs a camera frame with its ``/sim/state`` document by stamp.

``/sim/state`` carries ``SimState.to_json()``: ``{"step", "event", "episode", "episode_step",
"stamp": [sec, nanosec], "reward", "ground_truth", "state_key", "outcome", "task", "error"}``.
``step`` grows by one with every document (never back, not even on reset); ``stamp`` is the
header stamp of the camera frame the document belongs to (a "plan" or "plan_error" document
belongs to the frame already published); ``reward`` is what the last step paid (0 for resets,
plans and steps without a running task). ``task`` is null while no plan is verified, else
:class:`TaskStatus`: the verified plan (structure, not text), the stage, the subtasks the step
completed, ``success`` / ``failed`` / ``reason`` / ``done`` and the subtask index.
"""
from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from icl_common.core import json_text
from icl_common.core.topics import SIM_STATE_TOPIC
from icl_instruction_node.core.plan import InstructionError, Plan, plan_json_object

from icl_sim_node.core.rewards import MAX_REWARD, RewardConfig

#: What made the sim publish a document.
SIM_EVENTS: tuple[str, ...] = ("reset", "action", "plan", "plan_error")
#: Events whose document comes with a new camera frame (a plan moves nothing).
FRAME_EVENTS: tuple[str, ...] = ("reset", "action")
#: Largest counter a document may carry (JSON numbers beyond this are refused, not overflowed).
MAX_COUNTER = 2**62

Stamp = tuple[int, int]
Frame = TypeVar("Frame")


class SimStateError(ValueError):
    """A ``/sim/state`` document (or task request) that is malformed; the message names the field."""


def _integer(data: dict[str, Any], name: str, low: int = 0) -> int:
    value = data.get(name)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= MAX_COUNTER:
        raise SimStateError(f"{SIM_STATE_TOPIC} field {name!r} must be an integer in [{low}, {MAX_COUNTER}], got {value!r:.80}")
    return value


def _stamp(value: Any) -> Stamp:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or any(isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_COUNTER for v in value)):
        raise SimStateError(f"{SIM_STATE_TOPIC} field 'stamp' must be [sec, nanosec] of two integers >= 0, got {value!r:.80}")
    return int(value[0]), int(value[1])


def _number(value: Any, name: str) -> float:
    """A JSON number within the reward bound as a float; compared, never converted first, so a
    400-digit int is refused (NaN fails every comparison)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not -MAX_REWARD <= value <= MAX_REWARD:
        raise SimStateError(f"{SIM_STATE_TOPIC} field {name!r} must be a number in [-{MAX_REWARD:g}, {MAX_REWARD:g}], got {value!r:.80}")
    return float(value)


def _optional(data: dict[str, Any], name: str, kind: type) -> Any:
    value = data.get(name)
    if value is not None and not isinstance(value, kind):
        raise SimStateError(f"{SIM_STATE_TOPIC} field {name!r} must be a {kind.__name__} or null, got {type(value).__name__}")
    return value


@dataclass(frozen=True)
class TaskStatus:
    """The task part of a ``/sim/state`` document (see the module docstring)."""

    plan: Plan
    stage: int  # the verified stage of the plan on the plan topic (-1: the whole plan)
    subtask_index: int
    completed: tuple[int, ...] = ()
    success: bool = False
    failed: bool = False
    reason: str | None = None

    @property
    def done(self) -> bool:
        """Whether the task is over (success or failure)."""
        return self.success or self.failed

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"plan": self.plan.to_dict(), "stage": self.stage, "subtask_index": self.subtask_index,
                "completed": list(self.completed), "success": self.success, "failed": self.failed,
                "reason": self.reason, "done": self.done}

    @classmethod
    def from_dict(cls, data: Any) -> "TaskStatus":
        """Read the task object of a document; a bad field is a :class:`SimStateError` naming it."""
        if not isinstance(data, dict):
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'task' must be an object or null, got {type(data).__name__}")
        try:
            plan = Plan.from_dict(data.get("plan"))
        except (InstructionError, RecursionError) as error:
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'task.plan' is not a plan: {error}") from None
        completed = data.get("completed", [])
        if not isinstance(completed, list) or not all(isinstance(k, int) and not isinstance(k, bool)
                                                      and 0 <= k < plan.n_stages for k in completed):
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'task.completed' must list subtask indices, got {completed!r:.80}")
        flags = {name: data.get(name, False) for name in ("success", "failed")}
        if not all(isinstance(v, bool) for v in flags.values()):
            raise SimStateError(f"{SIM_STATE_TOPIC} fields 'task.success' and 'task.failed' must be booleans, got {flags}")
        stage = data.get("stage", -1)
        if isinstance(stage, bool) or not isinstance(stage, int) or not -1 <= stage <= MAX_COUNTER:
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'task.stage' must be an integer >= -1, got {stage!r:.80}")
        return cls(plan, stage, _integer(data, "subtask_index"), tuple(completed), flags["success"],
                   flags["failed"], _optional(data, "reason", str))


@dataclass(frozen=True)
class SimState:
    """One ``/sim/state`` document (see the module docstring)."""

    step: int
    event: str
    episode: int
    episode_step: int = 0
    stamp: Stamp = (0, 0)
    reward: float = 0.0
    ground_truth: dict[str, Any] = field(default_factory=dict)
    state_key: tuple[Any, ...] = ()
    outcome: dict[str, Any] | None = None
    task: TaskStatus | None = None
    error: str | None = None

    @property
    def has_frame(self) -> bool:
        """Whether a camera frame was published for this document (a reset or an action)."""
        return self.event in FRAME_EVENTS

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (tuples as lists)."""
        return {"step": self.step, "event": self.event, "episode": self.episode, "episode_step": self.episode_step,
                "stamp": list(self.stamp), "reward": self.reward, "ground_truth": self.ground_truth,
                "state_key": _lists(self.state_key), "outcome": self.outcome,
                "task": self.task.to_dict() if self.task is not None else None, "error": self.error}

    def to_json(self) -> str:
        """What ``/sim/state`` carries."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: Any) -> "SimState":
        """Validate a document; anything malformed is a :class:`SimStateError` naming the field."""
        if not isinstance(data, dict):
            raise SimStateError(f"{SIM_STATE_TOPIC} must be a JSON object, got {type(data).__name__}")
        event = data.get("event")
        if event not in SIM_EVENTS:
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'event' must be one of {', '.join(SIM_EVENTS)}, got {event!r:.80}")
        state_key = data.get("state_key", [])
        if not isinstance(state_key, list):
            raise SimStateError(f"{SIM_STATE_TOPIC} field 'state_key' must be a list, got {type(state_key).__name__}")
        task = data.get("task")
        return cls(step=_integer(data, "step", 1), event=event, episode=_integer(data, "episode"),
                   episode_step=_integer(data, "episode_step"), stamp=_stamp(data.get("stamp", [0, 0])),
                   reward=_number(data.get("reward", 0.0), "reward"),
                   ground_truth=_optional(data, "ground_truth", dict) or {}, state_key=_tuples(state_key),
                   outcome=_optional(data, "outcome", dict), task=TaskStatus.from_dict(task) if task is not None else None,
                   error=_optional(data, "error", str))

    @classmethod
    def from_json(cls, text: Any) -> "SimState":
        """Parse a ``/sim/state`` message; every failure is a :class:`SimStateError`."""
        data = json_text.loads(text, SIM_STATE_TOPIC, SimStateError)
        try:
            return cls.from_dict(data)
        except RecursionError:
            raise SimStateError(f"{SIM_STATE_TOPIC} is nested too deeply") from None


@dataclass(frozen=True)
class TaskRequest:
    """What the sim's plan topic carries: a plan (DESIGN.md's JSON) and, optionally, its ``reward``.

    The ROS trainer sends its :class:`RewardConfig` with every plan, so the sim pays what the
    trainer expects; a plain plan (from the instruction node) is paid with the sim's own config.
    """

    plan: Plan
    reward: RewardConfig | None = None

    def to_json(self) -> str:
        """The plan JSON, with a ``"reward"`` object when there is one."""
        data = self.plan.to_dict()
        if self.reward is not None:
            data["reward"] = self.reward.to_dict()
        return json.dumps(data)

    @classmethod
    def from_json(cls, text: Any) -> "TaskRequest":
        """Parse a plan message (the plan's bounds, :func:`plan_json_object`, hold for it); a bad plan
        or reward is an ``InstructionError`` or :class:`SimStateError`."""
        data = plan_json_object(text)
        plan = Plan.from_dict(data)
        if "reward" not in data:
            return cls(plan)
        try:
            return cls(plan, RewardConfig.from_dict(data["reward"]))
        except ValueError as error:
            raise SimStateError(f"plan field 'reward': {error}") from None


class FramePairing(Generic[Frame]):
    """Pairs camera frames with the ``/sim/state`` documents they belong to, by stamp.

    Feed every frame (:meth:`add_frame`) and every document (:meth:`add_state`) in any order;
    each returns the ``(frame, state)`` pair it completes, once, or None. A document without a
    frame (a plan) never pairs; a document of a step already paired (DDS may deliver a latched
    sample twice) is ignored. At most ``capacity`` unpaired frames and documents are kept.
    """

    def __init__(self, capacity: int = 16) -> None:
        self.capacity = capacity
        self._frames: OrderedDict[Stamp, Frame] = OrderedDict()
        self._states: OrderedDict[Stamp, SimState] = OrderedDict()
        self.last_step = 0

    def forget(self) -> None:
        """Start over: the sim restarted (its step counter went back). Unpaired documents go; frames
        stay, since stamps are never reused and the restarted sim's first frame comes before the
        document that shows the restart."""
        self._states.clear()
        self.last_step = 0

    def add_frame(self, stamp: Stamp, frame: Frame) -> tuple[Frame, SimState] | None:
        """A camera frame with its header stamp."""
        state = self._states.pop(stamp, None)
        if state is not None:
            return self._paired(frame, state)
        self._keep(self._frames, stamp, frame)
        return None

    def add_state(self, state: SimState) -> tuple[Frame, SimState] | None:
        """A ``/sim/state`` document."""
        if not state.has_frame or state.step <= self.last_step:
            return None
        frame = self._frames.pop(state.stamp, None)
        if frame is not None:
            return self._paired(frame, state)
        self._keep(self._states, state.stamp, state)
        return None

    def _paired(self, frame: Frame, state: SimState) -> tuple[Frame, SimState]:
        self.last_step = state.step
        for older in [stamp for stamp, kept in self._states.items() if kept.step <= state.step]:
            del self._states[older]
        return frame, state

    def _keep(self, store: OrderedDict, stamp: Stamp, item: Any) -> None:
        store[stamp] = item
        store.move_to_end(stamp)
        while len(store) > self.capacity:
            store.popitem(last=False)


def _lists(value: Any) -> Any:
    """Tuples (nested) as lists."""
    return [_lists(item) for item in value] if isinstance(value, (tuple, list)) else value


def _tuples(value: Any) -> Any:
    """Lists (nested) as tuples."""
    return tuple(_tuples(item) for item in value) if isinstance(value, (tuple, list)) else value
