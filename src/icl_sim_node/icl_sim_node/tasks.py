"""Task verification and reward: which subtask of a plan the world state completes, and what it pays.

Subtask checks (in the style of BabyAI's ``verify``), evaluated on the state after each step:

- ``find X``: X is visible (or held).
- ``pick X``: the robot holds X.
- ``goto X``: X is visible and within reach (1.0 m), so that a following place can succeed (or X is held).
- ``place X in/on R``: X has been placed on R.

Subtasks complete in order; one step can complete several. Picking up an object the plan does
not pick, or placing an object anywhere the plan does not place it, fails the episode.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Any

from icl_instruction_node.catalogue import place_relation
from icl_instruction_node.parser import parse_instruction
from icl_instruction_node.plan import InstructionError, Plan, Subtask

from icl_sim_node.world import KitchenWorld, StepOutcome, WorldState

SCALINGS: tuple[str, ...] = ("incremental", "norm", "div10")
SHAPINGS: tuple[str, ...] = ("neutral", "positive")

#: The paper's example instruction (Table II) and its plan, as the parser makes it.
PAPER_INSTRUCTION = "find the bread, take it, go to the fridge, and place the bread inside"
PAPER_PLAN = parse_instruction(PAPER_INSTRUCTION)


@dataclass(frozen=True)
class RewardConfig:
    """Reward design (paper defaults).

    Every step pays ``step_penalty``; completing subtask ``i`` (0-based) pays ``stage_rewards[i]``,
    always for the plan's last subtask and, with ``shaping="positive"``, for earlier ones too.
    ``scaling`` divides every reward: "incremental" by 1, "norm" by ``max(stage_rewards)``,
    "div10" by 10.
    """

    step_penalty: float = -0.05
    stage_rewards: tuple[float, ...] = (5.0, 10.0, 15.0, 20.0)
    scaling: str = "incremental"
    shaping: str = "neutral"

    def __post_init__(self) -> None:
        if self.scaling not in SCALINGS:
            raise ValueError(f"unknown reward scaling {self.scaling!r}; supported: {', '.join(SCALINGS)}")
        if self.shaping not in SHAPINGS:
            raise ValueError(f"unknown reward shaping {self.shaping!r}; supported: {', '.join(SHAPINGS)}")
        if not self.stage_rewards or max(self.stage_rewards) <= 0:
            raise ValueError(f"stage_rewards {self.stage_rewards!r} must hold at least one positive reward")

    @property
    def divisor(self) -> float:
        """What every reward is divided by."""
        return {"incremental": 1.0, "norm": float(max(self.stage_rewards)), "div10": 10.0}[self.scaling]

    def completion_reward(self, index: int, last: bool) -> float:
        """Scaled reward for completing subtask ``index`` (``last``: the plan's final one)."""
        if not last and self.shaping == "neutral":
            return 0.0
        return self.stage_rewards[index] / self.divisor

    @property
    def scaled_step_penalty(self) -> float:
        """The scaled per-step penalty."""
        return self.step_penalty / self.divisor


def action_count(plan: Plan) -> int:
    """How many actions (ids 0..n-1) a plan's stage uses: 3 (forward, left, right), +1 (pick up)
    if it picks anything, +1 (place) if it places anything.

    So the paper's stages get 3, 4, 4, 5 actions. The head grows only when a stage needs the
    action: in stage 3 (find, take, go to) a place action could only fail the episode, and with
    it random exploration ends most stage-3 episodes before the robot reaches the receptacle.
    """
    verbs = {subtask.verb for subtask in plan.subtasks}
    return 3 + ("pick" in verbs) + ("place" in verbs)


def retarget_plan(plan: Plan, target: str) -> Plan:
    """The plan with its first-named object replaced by ``target`` everywhere (subtasks, text and
    stage texts), e.g. "find the bread, take it" -> "find the vase, take it"."""
    old = plan.subtasks[0].object
    if target == old:
        return plan

    def swap(subtask: Subtask) -> Subtask:
        obj = target if subtask.object == old else subtask.object
        receptacle = target if subtask.receptacle == old else subtask.receptacle
        relation = place_relation(receptacle) if receptacle != subtask.receptacle else subtask.relation
        return replace(subtask, object=obj, receptacle=receptacle, relation=relation)

    word = re.compile(rf"\b{re.escape(old)}\b")
    return Plan(word.sub(target, plan.text), tuple(swap(s) for s in plan.subtasks), tuple(word.sub(target, s) for s in plan.stages))


def check_plan(world: KitchenWorld, plan: Plan) -> None:
    """Raise ValueError if the plan names an object the world's layout lacks."""
    for subtask in plan.subtasks:
        world.check_object(subtask.object)
        if subtask.receptacle is not None:
            world.check_object(subtask.receptacle)


def subtask_done(world: KitchenWorld, state: WorldState, subtask: Subtask) -> bool:
    """Whether ``state`` satisfies ``subtask`` (see the module docstring)."""
    if subtask.verb == "pick":
        return state.held == subtask.object
    if subtask.verb == "place":
        return state.receptacle_of(subtask.object) == subtask.receptacle
    if state.held == subtask.object:
        return True
    seen = world.visible(state).get(subtask.object)
    if subtask.verb == "find":
        return seen is not None
    return seen is not None and world.in_reach(subtask.object, state)


def failure(plan: Plan, outcome: StepOutcome) -> str | None:
    """Why ``outcome`` fails the episode under ``plan`` (wrong pick or wrong place), or None."""
    if outcome.event == "picked":
        targets = {s.object for s in plan.subtasks if s.verb == "pick"}
        if outcome.object not in targets:
            return f"picked up {outcome.object!r}; the plan picks {', '.join(sorted(targets)) or 'nothing'}"
    if outcome.event == "placed":
        wanted = {(s.object, s.receptacle) for s in plan.subtasks if s.verb == "place"}
        if (outcome.object, outcome.receptacle) not in wanted:
            allowed = ", ".join(f"{o} on {r}" for o, r in sorted(wanted)) or "nothing"
            return f"placed {outcome.object!r} on {outcome.receptacle!r}; the plan places {allowed}"
    return None


def advance(world: KitchenWorld, plan: Plan, progress: int, state: WorldState, outcome: StepOutcome) -> tuple[int, list[int], str | None]:
    """Pure verifier step: ``(new progress, completed subtask indices, failure reason or None)``."""
    reason = failure(plan, outcome)
    if reason is not None:
        return progress, [], reason
    completed: list[int] = []
    while progress < plan.n_stages and subtask_done(world, state, plan.subtasks[progress]):
        completed.append(progress)
        progress += 1
    return progress, completed, None


@dataclass(frozen=True)
class TaskEvent:
    """What one step meant for the task."""

    reward: float
    completed: tuple[int, ...]
    success: bool
    failed: bool
    reason: str | None
    subtask_index: int

    @property
    def done(self) -> bool:
        """Whether the episode ended (success or failure)."""
        return self.success or self.failed

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"reward": self.reward, "completed": list(self.completed), "success": self.success, "failed": self.failed,
                "reason": self.reason, "subtask_index": self.subtask_index}


class TaskVerifier:
    """Follows one plan through an episode: completions, success, failure and reward per step."""

    def __init__(self, plan: Plan, reward: RewardConfig | None = None) -> None:
        self.plan = plan
        self.reward = reward or RewardConfig()
        if plan.n_stages > len(self.reward.stage_rewards):
            raise InstructionError(
                f"plan has {plan.n_stages} subtasks but the reward config has {len(self.reward.stage_rewards)} stage rewards"
            )
        self.subtask_index = 0
        self.done = False

    def reset(self, world: KitchenWorld) -> None:
        """Start an episode in ``world`` (checks that its layout has every object of the plan)."""
        check_plan(world, self.plan)
        self.subtask_index = 0
        self.done = False

    def update(self, world: KitchenWorld, outcome: StepOutcome) -> TaskEvent:
        """Judge the step that produced ``outcome`` (``world`` is in the state after it)."""
        if self.done:
            raise RuntimeError("the episode is over; call reset() first")
        self.subtask_index, completed, reason = advance(world, self.plan, self.subtask_index, world.state, outcome)
        success = self.subtask_index == self.plan.n_stages
        last = self.plan.n_stages - 1
        reward = self.reward.scaled_step_penalty + sum(self.reward.completion_reward(i, i == last) for i in completed)
        self.done = success or reason is not None
        return TaskEvent(reward, tuple(completed), success, reason is not None, reason, self.subtask_index)

