"""``icl experiments``: budget scaling, the experiment table, and one reduced experiment end to end."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from icl_policy_node.training import experiments
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from policy_fixtures import tiny_config


def test_the_paper_experiments_are_all_there() -> None:
    assert set(experiments.EXPERIMENTS) == {"baseline", "reward_shaping", "objects", "maxtime", "epsilon",
                                            "reward_scaling"}
    assert experiments.EXPERIMENTS["baseline"].variants["no curriculum"] == {"curriculum": False,
                                                                             "reward.shaping": "neutral"}
    assert [v["maxtime"] for v in experiments.EXPERIMENTS["maxtime"].variants.values()] == [100, 200, 400]
    assert len(experiments.EXPERIMENTS["objects"].variants["9 objects"]["objects"]) == 9
    for experiment in experiments.EXPERIMENTS.values():
        for changes in experiment.variants.values():
            TrainConfig().replace(**changes)  # every variant is a valid config


def test_budget_scales_every_episode_count() -> None:
    config = experiments.scaled(TrainConfig(stage_episodes=1500, min_stage_episodes=300, checkpoint_every=500), 0.1)
    assert (config.stage_episodes, config.min_stage_episodes, config.checkpoint_every) == (150, 30, 50)
    with pytest.raises(ConfigError, match="budget must be > 0, got 0"):
        experiments.scaled(TrainConfig(), 0)


def test_unknown_experiment_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert experiments.main(["sensitivity"]) == 2
    assert "unknown experiment(s) ['sensitivity']; choose from: baseline" in capsys.readouterr().err


@pytest.mark.slow
def test_a_reduced_experiment_writes_its_figure_and_summary(tmp_path: Path, encoder_file: Path) -> None:
    base = tiny_config(tmp_path / "runs", encoder_file, stage_episodes=20)
    summary = experiments.run_experiment(experiments.EXPERIMENTS["baseline"], base, tmp_path / "out", eval_episodes=4)
    assert (tmp_path / "out" / "baseline.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "out" / "baseline.json").read_text()) == summary
    icl, scratch = summary["variants"]["ICL"], summary["variants"]["no curriculum"]
    assert icl["episodes"] > icl["final_stage_episodes"]  # stage 1 came first
    assert scratch["episodes"] == scratch["final_stage_episodes"]  # one stage only
    assert 0.0 <= icl["greedy_success"] <= 1.0 and 0.0 <= scratch["final_train_success"] <= 1.0
