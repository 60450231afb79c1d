"""The reward design (DESIGN.md "Reward"): one frozen :class:`RewardConfig` for the task verifier,
the trainer and the sim node alike.

The trainer nests it in its ``TrainConfig`` (``reward``), the sim node in its ``SimNodeConfig``
(ROS parameters ``reward.step_penalty``, ``reward.stage_rewards``, ``reward.scaling``,
``reward.shaping``), and the ROS trainer sends its own with every plan, so a sim that trains an
agent always pays what the trainer expects.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from icl_common.core.parameters import parameter

SCALINGS: tuple[str, ...] = ("incremental", "norm", "div10")
SHAPINGS: tuple[str, ...] = ("neutral", "positive")
#: Largest reward magnitude a config may name, and the least its best stage reward may be: every
#: scaled reward and sum of them stays finite (a plan may bring its own config; ``/sim/state``
#: refuses non-finite numbers).
MAX_REWARD = 1e6
MIN_TOP_REWARD = 1e-6


@dataclass(frozen=True)
class RewardConfig:
    """Every step pays ``step_penalty``; completing subtask ``i`` (0-based) pays ``stage_rewards[i]``,
    always for the plan's last subtask and, with ``shaping="positive"``, for earlier ones too.
    ``scaling`` divides every reward: "incremental" by 1, "norm" by ``max(stage_rewards)``,
    "div10" by 10.

    The defaults are the paper's (DESIGN.md), ``neutral`` shaping included; the trainer's
    ``default`` preset uses :data:`SHAPED_REWARD` instead.
    """

    step_penalty: float = parameter(-0.05, "paid for every step (before scaling)", low=-MAX_REWARD, high=MAX_REWARD)
    stage_rewards: tuple[float, ...] = parameter(
        (5.0, 10.0, 15.0, 20.0), f"paid for completing subtask 1, 2, ... (before scaling); values in "
        f"[-{MAX_REWARD:g}, {MAX_REWARD:g}], the largest at least {MIN_TOP_REWARD:g}")
    scaling: str = parameter("incremental", "what every reward is divided by: incremental 1, norm "
                                            "max(stage_rewards), div10 10", choices=SCALINGS)
    shaping: str = parameter("neutral", "neutral: only the plan's last subtask pays; positive: every subtask "
                                        "pays", choices=SHAPINGS)

    def __post_init__(self) -> None:
        object.__setattr__(self, "stage_rewards", tuple(self.stage_rewards))
        if self.scaling not in SCALINGS:
            raise ValueError(f"unknown reward scaling {self.scaling!r:.80}; supported: {', '.join(SCALINGS)}")
        if self.shaping not in SHAPINGS:
            raise ValueError(f"unknown reward shaping {self.shaping!r:.80}; supported: {', '.join(SHAPINGS)}")
        numbers = (self.step_penalty, *self.stage_rewards)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and -MAX_REWARD <= v <= MAX_REWARD
                   for v in numbers):  # compared, not converted: a 400-digit int is refused, not an OverflowError
            raise ValueError(f"reward step_penalty {self.step_penalty!r:.80} and stage_rewards "
                             f"{self.stage_rewards!r:.200} must be numbers in [-{MAX_REWARD:g}, {MAX_REWARD:g}]")
        if not self.stage_rewards or max(self.stage_rewards) < MIN_TOP_REWARD:
            raise ValueError(f"stage_rewards {self.stage_rewards!r:.200} must hold a reward of at least "
                             f"{MIN_TOP_REWARD:g}")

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

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (``stage_rewards`` as a list)."""
        return {**dataclasses.asdict(self), "stage_rewards": list(self.stage_rewards)}

    @classmethod
    def from_dict(cls, data: Any) -> "RewardConfig":
        """Build from :meth:`to_dict` output; a bad or unknown field is a ``ValueError`` naming it."""
        if not isinstance(data, dict):
            raise ValueError(f"a reward config must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown reward config keys {unknown!r:.200}; known: {', '.join(sorted(known))}")
        try:
            return cls(**data)
        except TypeError as error:
            raise ValueError(f"bad reward config {data!r:.200}: {error}") from None


#: The paper's values with ``positive`` shaping (every subtask pays): the default training preset's.
SHAPED_REWARD = RewardConfig(shaping="positive")
