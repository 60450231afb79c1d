"""The sim node's state machine without rclpy: one :class:`TaskEpisode`, counters and ``/sim/state``.

:class:`SimSession` wraps the episode core with what a running simulator adds: the plan last
received (it may come mid-episode), the curriculum stage to verify, the document counter and
the stamp of the frame last published. Every call that changes something returns the
:class:`~icl_sim_node.core.sim_state.SimState` to publish.

Resets draw the start pose by the episode core's start rule from ``start_set``: for the current
plan's stage, or any pose of the set while there is no plan. A plan that arrives before the
episode's first action restarts the episode from a start pose of that plan (a ``"reset"``
document, with a new frame), so the graph's first episode follows the start rule too; a plan
that arrives later is verified from where the robot stands (a ``"plan"`` document, no frame).
A plan that is not valid (or over the plan caps of :mod:`icl_instruction_node.core.plan`) gives a
``plan_error`` document and is dropped; one that names an
object this layout lacks (or a stage it does not have) gives a ``plan_error`` document, and no
task is verified until a reset can start it.

The interaction services (:data:`SERVICE_ACTIONS`: ``gripper``, ``open``, ``toggle``, ``fill``,
``pour``, ``wash``) each carry out one action through :meth:`SimSession.interact`: one step of
the episode, verified and paid like a move, answered with success and a sentence saying what
happened or why nothing did (a failed interaction leaves the world as it was).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from icl_common.core import topics
from icl_instruction_node.core.plan import InstructionError, Plan, check_json_length

from icl_sim_node.core.episode import StartSampler, TaskEpisode, check_start_set
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.sim_state import SimState, SimStateError, Stamp, TaskRequest, TaskStatus
from icl_sim_node.core.tasks import TaskEvent
from icl_sim_node.core.world import Action, KitchenWorld, StepOutcome

WHOLE_PLAN = -1
#: The sim's interaction services by (default) name -> their actions: a std_srvs/SetBool service
#: has two (``data: true``, ``data: false``), a std_srvs/Trigger service one.
SERVICE_ACTIONS: dict[str, tuple[Action, ...]] = {
    topics.GRIPPER_SERVICE: (Action.PICK, Action.PLACE),
    topics.OPEN_SERVICE: (Action.OPEN, Action.CLOSE),
    topics.TOGGLE_SERVICE: (Action.SWITCH_ON, Action.SWITCH_OFF),
    topics.FILL_SERVICE: (Action.FILL,),
    topics.POUR_SERVICE: (Action.POUR,),
    topics.WASH_SERVICE: (Action.WASH,),
}


def takes_bool(service: str) -> bool:
    """Whether interaction service ``service`` is a SetBool (else a Trigger); ValueError if unknown."""
    return len(_actions_of(service)) == 2


def service_action(service: str, data: bool = True) -> Action:
    """The action a call of ``service`` carries out (``data`` picks one of a SetBool's two)."""
    actions = _actions_of(service)
    return actions[0] if data or len(actions) == 1 else actions[1]


def service_call(action: int) -> tuple[str, bool | None]:
    """The service that carries out ``action`` and the SetBool ``data`` that picks it (None: a
    Trigger); ValueError for a motion, naming the actions services carry out."""
    for service, actions in SERVICE_ACTIONS.items():
        if action in actions:
            data = action == actions[0] if len(actions) == 2 else None
            return service, data
    served = ", ".join(f"{int(a)} {a.name.lower()}" for actions in SERVICE_ACTIONS.values() for a in actions)
    raise ValueError(f"action {int(action)} is not carried out by a service; services carry out {served}")


def _actions_of(service: str) -> tuple[Action, ...]:
    if service not in SERVICE_ACTIONS:
        raise ValueError(f"unknown interaction service {service!r}; known: {', '.join(SERVICE_ACTIONS)}")
    return SERVICE_ACTIONS[service]


class SimSession:
    """One simulated robot: episodes, primitive actions and the task of the current plan."""

    def __init__(self, world: KitchenWorld, reward: RewardConfig | None = None, start_set: str = "heldout",
                 seed: int | None = None) -> None:
        self.world = world
        self.reward = reward or RewardConfig()
        self.start_set = check_start_set(start_set)
        # every action of the world, as its services carry them out (close and switch off too)
        self.episode = TaskEpisode(world, self.reward, StartSampler(world), mask_actions=False)
        self.step = 0
        self.episode_id = 0
        self.request: TaskRequest | None = None
        self.stage = WHOLE_PLAN
        self.frame_stamp: Stamp = (0, 0)
        self._rng = np.random.default_rng(seed)
        self._task: TaskStatus | None = None

    # --- changes -------------------------------------------------------------------------
    def reset(self, seed: int | None = None, stage: int = WHOLE_PLAN, stamp: Stamp = (0, 0)) -> SimState:
        """Start a new episode (``seed`` reseeds the start-pose generator); ``stamp``: its frame's."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.episode_id += 1
        self.stage = stage
        self.frame_stamp = stamp
        try:
            plan = self._stage_plan()
            self.episode.reset(plan, self._rng, self.start_set)
            error = None
        except ValueError as problem:  # kept: a later reset with another stage may verify it
            self.episode.reset(None, self._rng, self.start_set)
            error = str(problem)
        self._task = self._status(None)
        return self._document("reset", error=error)

    def act(self, action: int, stamp: Stamp = (0, 0)) -> tuple[StepOutcome, SimState]:
        """Carry out one primitive; return its outcome and the state document."""
        step = self.episode.step(action)
        self.frame_stamp = stamp
        if step.event is not None:
            self._task = self._status(step.event)
        elif self._task is not None:  # the episode's task is over: nothing more is paid
            self._task = dataclasses.replace(self._task, completed=())
        return step.outcome, self._document("action", outcome=step.outcome, reward=step.reward)

    def interact(self, service: str, data: bool = True, stamp: Stamp = (0, 0)) -> tuple[bool, str, SimState]:
        """A call of interaction service ``service`` (:data:`SERVICE_ACTIONS`; ``data`` is a SetBool's,
        e.g. ``gripper`` true picks up, false places): ``(success, what happened, document)``."""
        outcome, document = self.act(service_action(service, data), stamp)
        return outcome.event != "failed", describe(outcome), document

    def set_plan(self, message: str, stamp: Stamp = (0, 0)) -> SimState:
        """Take a plan message (:class:`TaskRequest` JSON); bad ones are reported (see the module
        docstring). ``stamp``: the frame's, should the plan restart the episode."""
        try:
            check_json_length(message)
            self.request = TaskRequest.from_json(message)
        except (InstructionError, SimStateError) as error:
            self.request, self._task = None, None
            self.episode.start_task(None)
            return self._document("plan_error", error=str(error))
        fresh = self.episode.steps == 0
        try:
            if fresh:  # draws the start before it moves anything: an error leaves the robot where it is
                self.episode.reset(self._stage_plan(), self._rng, self.start_set)
            else:
                self.episode.start_task(self._stage_plan())
        except ValueError as error:
            self.episode.start_task(None)
            self._task = None
            return self._document("plan_error", error=str(error))
        self._task = self._status(None)
        if not fresh:
            return self._document("plan")
        self.episode_id += 1
        self.frame_stamp = stamp
        return self._document("reset")

    # --- helpers -------------------------------------------------------------------------
    def stage_problem(self, stage: int) -> str | None:
        """Why curriculum stage ``stage`` (the ``task_stage`` parameter) cannot be verified with the
        plan in force, or None (it can, or there is no plan yet)."""
        if self.request is None or stage == WHOLE_PLAN:
            return None
        plan = self.request.plan
        if 0 <= stage < plan.n_stages:
            return None
        return (f"task_stage {stage} is beyond the plan in force ({plan.text[:80]!r} has {plan.n_stages} "
                f"subtask{'s' if plan.n_stages > 1 else ''}: task_stage -1..{plan.n_stages - 1})")

    def _stage_plan(self) -> Plan | None:
        """The plan (or its stage) to verify, with its reward in force; None without a plan. A
        stage the plan does not have is a ValueError saying so (:meth:`stage_problem`)."""
        if self.request is None:
            return None
        problem = self.stage_problem(self.stage)
        if problem is not None:
            raise ValueError(f"{problem}; no task is verified until task_stage or the plan changes")
        self.episode.reward = self.request.reward or self.reward
        plan = self.request.plan
        return plan if self.stage == WHOLE_PLAN else plan.stage(self.stage)

    def _status(self, event: TaskEvent | None) -> TaskStatus | None:
        plan = self.episode.plan
        if plan is None:
            return None
        if event is None:
            return TaskStatus(plan, self.stage, self.episode.subtask_index)
        return TaskStatus(plan, self.stage, event.subtask_index, event.completed, event.success, event.failed,
                          event.reason)

    def _document(self, event: str, outcome: StepOutcome | None = None, reward: float = 0.0,
                  error: str | None = None) -> SimState:
        self.step += 1
        state = self.episode.state
        return SimState(step=self.step, event=event, episode=self.episode_id, episode_step=self.episode.steps,
                        stamp=self.frame_stamp, reward=reward, ground_truth=self.world.ground_truth(state),
                        state_key=self.world.state_key(state), outcome=outcome.to_dict() if outcome else None,
                        task=self._task, error=error)


def describe(outcome: StepOutcome) -> str:
    """A short sentence for an outcome: what was done to what ("picked bread", "placed bread in
    fridge", "switched on sink", "poured kettle in pot", "filled cup at sink"), else why nothing was
    ("hand empty")."""
    if outcome.event == "failed" or outcome.object is None:
        return outcome.reason or outcome.event
    words = [outcome.event.replace("_", " "), outcome.object]
    if outcome.receptacle is not None:
        words += [outcome.relation or "at", outcome.receptacle]
    return " ".join(words)
