"""Where a training run is: :class:`Progress`, JSON-able and saved in every checkpoint for ``--resume``."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from icl_policy_node.training.curriculum import Stage
from icl_policy_node.training.rollout import Episode


@dataclass
class Progress:
    """The run's counters, the current stage's and its attempts'."""

    stage_position: int = 0  # index into the run's stage list
    stage_episodes: int = 0  # training episodes of the current stage
    stage_check_episodes: int = 0  # greedy-check episodes of the current stage
    episodes: int = 0  # training episodes of the run
    check_episodes: int = 0  # greedy-check episodes of the run
    env_steps: int = 0
    updates: int = 0
    wall_time: float = 0.0
    success_history: list[bool] = field(default_factory=list)
    stage_results: list[dict[str, Any]] = field(default_factory=list)
    #: the current stage's attempts that missed the threshold and were retried (``curriculum.stage_retries``):
    #: {greedy_success, checkpoint (its kept weights), episodes, train_episodes, check_episodes, seconds}
    earlier_attempts: list[dict[str, Any]] = field(default_factory=list)
    #: the starts (plan index, layout or None, start seed) of the latest check's failed episodes,
    #: which ``exploration.failed_start_fraction`` of the training episodes start from again
    failed_starts: list[list[Any]] = field(default_factory=list)

    @property
    def stage_played(self) -> int:
        """Every episode of the current stage, training and checks (what its budget counts)."""
        return self.stage_episodes + self.stage_check_episodes

    @property
    def attempt(self) -> int:
        """The current stage's attempt, 1-based (above 1 only after retries)."""
        return len(self.earlier_attempts) + 1

    def restart_stage(self) -> None:
        """Zero the current stage's counters: a new stage, or a new attempt of one."""
        self.stage_episodes = self.stage_check_episodes = 0
        self.success_history = []
        self.failed_starts = []

    def count_episode(self, outcomes: Any) -> None:
        """Count a finished training episode (``outcomes``: the stage's success window now)."""
        self.success_history = list(outcomes)
        self.stage_episodes += 1
        self.episodes += 1

    def report(self, stage: Stage, n_stages: int, success_rate: float, epsilon: float, sps: float) -> dict[str, Any]:
        """What a progress callback gets after a training episode (``/training/progress``'s JSON)."""
        return {"stage": stage.index + 1, "n_stages": n_stages, "stage_text": stage.plans[0].text,
                "episode": self.stage_episodes, "episode_budget": stage.episode_budget, "success_rate": success_rate,
                "epsilon": epsilon, "sps": sps, "env_steps": self.env_steps, "check_episodes": self.stage_check_episodes}

    def episode_row(self, stage: Stage, episode: Episode, success: bool, epsilon: float, td_loss: float | str,
                    sps: float, wall_time: float) -> dict[str, Any]:
        """The ``metrics.csv`` row of the training episode just counted."""
        return {"episode": self.episodes, "stage": stage.index + 1, "stage_episode": self.stage_episodes,
                "object": stage.objects[episode.plan_index], "layout": episode.layout, "attempt": self.attempt,
                "guided": int(episode.guided), "failed_start": int(episode.failed_start),
                "return": episode.total_reward, "length": episode.steps, "success": int(success),
                "epsilon": epsilon, "td_loss": td_loss, "env_steps": self.env_steps, "sps": sps,
                "wall_time": wall_time, "check_episodes": self.check_episodes}

    def check_row(self, stage: Stage, played: int, success: float, steps: int, wall_time: float) -> dict[str, Any]:
        """The ``checks.csv`` row of the check just counted (``played`` episodes, ``steps`` env steps)."""
        return {"stage": stage.index + 1, "attempt": self.attempt, "stage_episode": self.stage_episodes,
                "episodes": played, "greedy_success": success, "env_steps": steps,
                "check_episodes": self.check_episodes, "wall_time": wall_time, "complete": 1}

    def stage_result(self, stage: Stage, train_success: float, greedy: float | None, seconds: float) -> dict[str, Any]:
        """The summary of the finished current stage over all its attempts (``seconds``: this attempt's)."""
        earlier = self.earlier_attempts
        return {"stage": stage.index + 1, "text": stage.plans[0].text,
                "episodes": self.stage_played + sum(a["episodes"] for a in earlier),
                "train_episodes": self.stage_episodes + sum(a["train_episodes"] for a in earlier),
                "check_episodes": self.stage_check_episodes + sum(a["check_episodes"] for a in earlier),
                "attempts": len(earlier) + 1, "earlier_attempts": list(earlier),
                "train_success_rate": train_success, "greedy_success_rate": greedy, "env_steps": self.env_steps,
                "seconds": round(seconds + sum(a.get("seconds", 0.0) for a in earlier), 1),
                "n_actions": stage.n_actions}

    def finish_stage(self, result: dict[str, Any]) -> None:
        """Record the current stage's ``result`` and move on to the next stage."""
        self.stage_results.append(result)
        self.stage_position += 1
        self.restart_stage()
        self.earlier_attempts = []
