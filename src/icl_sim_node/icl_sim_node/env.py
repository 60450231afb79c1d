"""Gymnasium environment ``ICLKitchen-v0``: one curriculum stage of an instruction in a kitchen.

Observation: ``{"image": uint8 H x W x 3, "instruction": int64 (max_tokens,)}`` (the stage's
text as vocabulary ids); actions: ``Discrete(action_count(stage plan))`` with the fixed ids of
:class:`icl_sim_node.world.Action`. Registered on import of this module.
"""
from __future__ import annotations

from typing import Any, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces

from icl_instruction_node.catalogue import PICKABLE
from icl_instruction_node.parser import parse_instruction
from icl_instruction_node.plan import Plan
from icl_instruction_node.tokenizer import Vocabulary, build_vocabulary

from icl_sim_node.oracle import Oracle
from icl_sim_node.tasks import PAPER_INSTRUCTION, RewardConfig, TaskVerifier, action_count, retarget_plan, subtask_done
from icl_sim_node.world import KitchenWorld, Pose, WorldConfig, WorldState, check_action

ENV_ID = "ICLKitchen-v0"


class ICLKitchenEnv(gymnasium.Env):
    """The kitchen world, a plan's curriculum stage, its verifier and reward, as a gymnasium env.

    ``stage`` is 1-based (stage k = the plan's first k subtasks; default: the whole plan).
    With ``targets``, every reset replaces the plan's first-named object by one drawn from them.
    Each episode starts on a random free pose from which the stage can be completed and whose
    first subtask is not already done. ``reset(options=...)`` accepts ``"start_pose"``
    (:class:`Pose` or ``(x, y, heading)``) and ``"target"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        layout: str = "kitchen",
        instruction: str | Plan = PAPER_INSTRUCTION,
        stage: int | None = None,
        targets: Sequence[str] | None = None,
        image_size: int = 128,
        max_steps: int = 200,
        reward: RewardConfig | None = None,
        vocabulary: Vocabulary | None = None,
        max_tokens: int = 16,
        render_mode: str | None = "rgb_array",
        render_cache_size: int = 1024,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; supported: 'rgb_array'")
        if not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps {max_steps!r} is not allowed; allowed: an int >= 1")
        self.render_mode = render_mode
        self.world = KitchenWorld(WorldConfig(layout=layout, image_size=image_size, render_cache_size=render_cache_size))
        full_plan = parse_instruction(instruction) if isinstance(instruction, str) else instruction
        stage = full_plan.n_stages if stage is None else stage
        if isinstance(stage, bool) or not isinstance(stage, int) or not 1 <= stage <= full_plan.n_stages:
            raise ValueError(f"stage {stage!r} is not allowed; allowed: 1..{full_plan.n_stages}")
        self.stage = stage
        self.stage_plan = full_plan.stage(stage - 1)
        self.targets = tuple(self._check_target(t) for t in targets) if targets else ()
        self.max_steps = max_steps
        self.reward_config = reward or RewardConfig()
        self.max_tokens = max_tokens
        texts = [self.stage_plan.text] + [retarget_plan(self.stage_plan, t).text for t in self.targets]
        self.vocabulary = vocabulary or build_vocabulary(texts)
        self.n_actions = action_count(self.stage_plan)
        size = self.world.config.image_size
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (size, size, 3), np.uint8),
            "instruction": spaces.Box(0, len(self.vocabulary) - 1, (max_tokens,), np.int64),
        })
        self.action_space = spaces.Discrete(self.n_actions)
        self._oracles: dict[Plan, Oracle] = {}
        self._starts: dict[Plan, list[Pose]] = {}
        self.plan = self.stage_plan
        self._verifier: TaskVerifier | None = None
        self._steps = 0
        self._shortest = 0

    def _check_target(self, target: str) -> str:
        if target not in PICKABLE:
            raise ValueError(f"target {target!r} is not pickable; allowed: {', '.join(PICKABLE)}")
        return self.world.check_object(target)

    def oracle(self, plan: Plan | None = None) -> Oracle:
        """The oracle of ``plan`` (default: this episode's), built once per plan."""
        plan = plan or self.plan
        if plan not in self._oracles:
            self._oracles[plan] = Oracle(self.world, plan)
        return self._oracles[plan]

    def start_poses(self, plan: Plan | None = None) -> list[Pose]:
        """Poses an episode of ``plan`` may start from: solvable, first subtask not yet done."""
        plan = plan or self.plan
        if plan not in self._starts:
            oracle = self.oracle(plan)
            self._starts[plan] = [
                pose for pose in self.world.free_poses()
                if oracle.distance(WorldState(pose)) and not subtask_done(self.world, WorldState(pose), plan.subtasks[0])
            ]
            if not self._starts[plan]:
                raise ValueError(f"plan {plan.text!r} cannot be completed from any pose of layout {self.world.layout.name!r}")
        return self._starts[plan]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; the same ``seed`` gives the same target and start pose."""
        super().reset(seed=seed)
        options = options or {}
        target = options.get("target")
        if target is None and self.targets:
            target = self.targets[int(self.np_random.integers(len(self.targets)))]
        self.plan = retarget_plan(self.stage_plan, self._check_target(target)) if target else self.stage_plan
        start = options.get("start_pose")
        if start is None:
            starts = self.start_poses()
            start = starts[int(self.np_random.integers(len(starts)))]
        state = self.world.reset(start_pose=start)
        self._verifier = TaskVerifier(self.plan, self.reward_config)
        self._verifier.reset(self.world)
        self._steps = 0
        self._shortest = self.oracle().distance(state)
        return self._observation(), self._info([])

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One action of the stage's action space."""
        action = check_action(action, self.n_actions)
        if self._verifier is None or self._verifier.done:
            raise RuntimeError("call reset() before step() (the episode has not started or is over)")
        outcome = self.world.step(action)
        event = self._verifier.update(self.world, outcome)
        self._steps += 1
        truncated = not event.done and self._steps >= self.max_steps
        events = [f"completed {i}: {self.plan.subtasks[i].verb} {self.plan.subtasks[i].object}" for i in event.completed]
        events += ["success"] if event.success else [f"failed: {event.reason}"] if event.failed else []
        info = self._info(events)
        info.update(outcome=outcome.to_dict(), task=event.to_dict(), is_success=event.success)
        return self._observation(), float(event.reward), event.done, truncated, info

    def _observation(self) -> dict[str, np.ndarray]:
        return {"image": np.array(self.world.render()), "instruction": self.vocabulary.encode(self.plan.text, self.max_tokens)}

    def _info(self, events: list[str]) -> dict[str, Any]:
        return {
            "state_key": self.world.state_key(),
            "ground_truth": self.world.ground_truth(),
            "subtask_index": self._verifier.subtask_index if self._verifier else 0,
            "shortest_path_length": self._shortest,
            "plan": self.plan.to_dict(),
            "events": events,
            "steps": self._steps,
        }

    def oracle_actions(self) -> list[int] | None:
        """A shortest action sequence finishing this episode from where it stands, or None."""
        progress = self._verifier.subtask_index if self._verifier else 0
        return self.oracle().actions_from(self.world.state, progress)

    def render(self) -> np.ndarray:
        """The current camera frame (RGB uint8 H x W x 3)."""
        return np.array(self.world.render())

    def close(self) -> None:
        """Release PyBullet."""
        self.world.close()


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="icl_sim_node.env:ICLKitchenEnv")
