"""Gymnasium environment ``ICLKitchen-v0``: one curriculum stage of an instruction in a kitchen.

Observation: ``{"image": uint8 H x W x 3, "instruction": int64 (max_tokens,)}`` (the stage's
text as vocabulary ids); actions: ``Discrete(stage plan's n_actions)`` with the fixed ids of
:class:`icl_sim_node.core.world.Action`, or, with ``fixed_action_space=True``,
``Discrete(N_AGENT_ACTIONS)`` (every agent action, 0 forward .. 9 wash) for every stage with the
stage's actions in :meth:`ICLKitchenEnv.action_masks`. A thin wrapper of
:class:`TaskEpisode`, so it draws the episodes the trainer and the sim node draw. Registered (with
its time limit) on import of the ``icl_sim_node`` package.
"""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces

from icl_instruction_node.core.catalogue import PICKABLE
from icl_instruction_node.core.parser import PAPER_INSTRUCTION, parse_instruction
from icl_instruction_node.core.plan import Plan
from icl_instruction_node.core.tokenizer import Vocabulary, build_vocabulary

from icl_sim_node import ENV_ID, MAX_EPISODE_STEPS
from icl_sim_node.core.episode import StartSampler, TaskEpisode, check_start_set
from icl_sim_node.core.oracle import Oracle
from icl_sim_node.core.rewards import RewardConfig
from icl_sim_node.core.world import N_AGENT_ACTIONS, KitchenWorld, Pose, WorldConfig, check_action

__all__ = ["ENV_ID", "ICLKitchenEnv"]


class ICLKitchenEnv(gymnasium.Env):
    """The kitchen world, a plan's curriculum stage, its verifier and reward, as a gymnasium env.

    ``stage`` is 1-based (stage k = the plan's first k subtasks; default: the whole plan).
    With ``targets``, every reset replaces the plan's first-named object by one drawn from them.
    Episodes start by :class:`TaskEpisode`'s start rule in ``start_set`` ("train", "heldout" or
    "all" of the layout's seeded split). ``reset(options=...)`` accepts ``"start_pose"``
    (:class:`Pose` or ``(x, y, heading)``) and ``"target"``. ``step`` takes every action the
    action space contains (an int, a numpy integer or a 0-d integer array, as SB3 predicts).

    ``fixed_action_space=True`` keeps ``Discrete(N_AGENT_ACTIONS)`` (the ten agent actions) at every
    stage, so one model (e.g. SB3's, whose ``set_env`` refuses a changed space) can move from stage
    to stage and from plan to plan; :meth:`action_masks` says which actions the stage offers (ids
    below the stage plan's ``n_actions``, the space of the other mode; sb3-contrib's MaskablePPO
    reads it).

    **A masked action** (one :meth:`action_masks` marks false, in either mode: a Table I stage's
    head has ids its plan does not use) is accepted and is a no-op: the world does not change, the
    step is counted toward ``max_steps`` and paid the step penalty, and ``info["masked_action"]``
    is True (False after every other action; ``info["outcome"]["event"]`` is ``"masked"``). The
    rule is the episode core's (:class:`TaskEpisode`), so every wrapper of this env agrees. An
    agent that ignores the mask (SB3's DQN) thus wastes steps, never fails the episode by it.
    ``render_mode`` is None (gymnasium's default) or ``"rgb_array"``; the observation holds the
    frame either way.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        layout: str = "kitchen",
        instruction: str | Plan = PAPER_INSTRUCTION,
        stage: int | None = None,
        targets: Sequence[str] | None = None,
        image_size: int = 128,
        max_steps: int = MAX_EPISODE_STEPS,
        reward: RewardConfig | None = None,
        vocabulary: Vocabulary | None = None,
        max_tokens: int = 16,
        render_mode: str | None = None,
        render_cache_size: int = 1024,
        start_set: str = "train",
        fixed_action_space: bool = False,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; supported: 'rgb_array'")
        self.render_mode = render_mode
        self.start_set = check_start_set(start_set)
        self.world = KitchenWorld(WorldConfig(layout=layout, image_size=image_size, render_cache_size=render_cache_size))
        self.episode = TaskEpisode(self.world, reward, StartSampler(self.world), max_steps)
        full_plan = parse_instruction(instruction) if isinstance(instruction, str) else instruction
        stage = full_plan.n_stages if stage is None else stage
        if isinstance(stage, bool) or not isinstance(stage, int) or not 1 <= stage <= full_plan.n_stages:
            raise ValueError(f"stage {stage!r} is not allowed; allowed: 1..{full_plan.n_stages}")
        self.stage = stage
        self.stage_plan = full_plan.stage(stage - 1)
        self.targets = tuple(self._check_target(t) for t in targets) if targets else ()
        self.max_tokens = max_tokens
        texts = [self.stage_plan.model_text] + [self.stage_plan.retarget(t).model_text for t in self.targets]
        self.vocabulary = vocabulary or build_vocabulary(texts)
        self.n_actions = self.stage_plan.n_actions
        size = self.world.config.image_size
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "instruction": spaces.Box(0, len(self.vocabulary) - 1, (max_tokens,), np.int64),
        })
        self.action_space = spaces.Discrete(N_AGENT_ACTIONS if fixed_action_space else self.n_actions)
        self._use_plan(self.stage_plan)

    def _use_plan(self, plan: Plan) -> None:
        """Make ``plan`` this episode's (its JSON form and tokens are computed once)."""
        self.plan = plan
        self._plan_dict = plan.to_dict()
        self._tokens = self.vocabulary.encode(plan.model_text, self.max_tokens)

    def _check_target(self, target: str) -> str:
        if target not in PICKABLE:
            raise ValueError(f"target {target!r} is not pickable; allowed: {', '.join(PICKABLE)}")
        return self.world.check_object(target)

    @property
    def max_steps(self) -> int | None:
        """The step limit of an episode."""
        return self.episode.max_steps

    def oracle(self, plan: Plan | None = None) -> Oracle:
        """The oracle of ``plan`` (default: this episode's), built once per plan."""
        return self.episode.sampler.oracle(plan or self.plan)

    def start_poses(self, plan: Plan | None = None) -> list[Pose]:
        """Poses an episode of ``plan`` may start from (the start rule in this env's start set)."""
        return self.episode.sampler.starts(plan or self.plan, self.start_set)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; the same ``seed`` gives the same target and start pose."""
        super().reset(seed=seed)
        options = options or {}
        target = options.get("target")
        if target is None and self.targets:
            target = self.targets[int(self.np_random.integers(len(self.targets)))]
        self._use_plan(self.stage_plan.retarget(self._check_target(target)) if target else self.stage_plan)
        self.episode.reset(self.plan, self.np_random, self.start_set, options.get("start_pose"))
        return self._observation(), self._info([])

    def action_masks(self) -> np.ndarray:
        """Which actions of the action space the stage offers (bool, one per action): its plan's
        :attr:`~icl_instruction_node.core.plan.Plan.action_ids`."""
        return np.isin(np.arange(self.action_space.n), self.stage_plan.action_ids)

    def step(self, action: int | np.integer | np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One action of the action space."""
        action = check_action(action, int(self.action_space.n))
        if self.episode.plan is None or self.episode.over:
            raise RuntimeError("call reset() before step() (the episode has not started or is over)")
        step = self.episode.step(action)
        assert step.event is not None
        info = self._info(list(step.events))
        info.update(outcome=step.outcome.to_dict(), task=step.event.to_dict(), is_success=step.event.success,
                    masked_action=step.masked)
        return self._observation(), float(step.reward), step.terminated, step.truncated, info

    def _observation(self) -> dict[str, np.ndarray]:
        return {"image": self._frame(), "instruction": self._tokens.copy()}

    def _info(self, events: list[str]) -> dict[str, Any]:
        return {
            "state_key": self.world.state_key(self.episode.state),
            "ground_truth": self.world.ground_truth(self.episode.state),
            "subtask_index": self.episode.subtask_index,
            "shortest_path_length": self.episode.shortest,
            "plan": {**self._plan_dict, "subtasks": [dict(s) for s in self._plan_dict["subtasks"]],
                     "stages": list(self._plan_dict["stages"])},  # a new object every call (gymnasium)
            "events": events,
            "steps": self.episode.steps,
        }

    def oracle_actions(self) -> list[int] | None:
        """A shortest action sequence finishing this episode from where it stands, or None."""
        return self.episode.oracle_actions()

    def _frame(self) -> np.ndarray:
        return np.array(self.world.render_state(self.episode.state))

    def render(self) -> np.ndarray | None:
        """The current camera frame (RGB uint8 H x W x 3) with ``render_mode="rgb_array"``, else None
        (gymnasium's rule; the observation's ``"image"`` is the same frame)."""
        return self._frame() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release PyBullet."""
        self.world.close()
