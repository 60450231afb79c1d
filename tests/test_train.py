"""The curriculum trainer on the tiny layout: run folder, stages, head growth, bad input, NaN loss."""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from icl_instruction_node.core.catalogue import PAPER_PICKABLE, PICKABLE
from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import InstructionError
from icl_policy_node.training import train_cli
from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.core.train_config import FLAT_KEYS, ConfigError, TrainConfig
from icl_policy_node.training.checks import GreedyCheck
from icl_policy_node.training.curriculum import Stage, SuccessWindow, build_stages, epsilon_at, passes, resolve_objects
from icl_policy_node.training.dqn import DQNLearner, NetworkActor
from icl_policy_node.training.rollout import Rollout
from icl_policy_node.training.metrics import read_metrics
from icl_policy_node.training.training_run import start_run
from icl_policy_node.training.trainer import TrainingError
from policy_fixtures import tiny_config


@pytest.mark.slow
def test_a_run_writes_config_metrics_curves_and_checkpoints(tmp_path: Path, encoder_file: Path) -> None:
    reports: list[dict] = []
    config = tiny_config(tmp_path, encoder_file)
    result = start_run(config, progress_callback=reports.append, show_progress=False)
    assert re.fullmatch(r"ICLKitchen-v0__test__3__\d+", result.run_dir.name)
    assert TrainConfig.from_dict(json.loads((result.run_dir / "config.json").read_text())) == config
    rows = read_metrics(result.run_dir / "metrics.csv")
    assert [row["episode"] for row in rows] == list(range(1, len(rows) + 1))
    assert [s["stage"] for s in result.stages] == [1, 2]
    assert {row["stage"] for row in rows} == {1, 2} and {row["object"] for row in rows} == {"bread", "vase"}
    assert all(row["length"] <= 25 for row in rows)
    for stage in result.stages:
        assert 20 <= stage["episodes"] <= 40  # at least the epsilon decay, at most the budget
    assert (result.run_dir / "curves" / "stage1.png").read_bytes()[:4] == b"\x89PNG"
    assert (result.run_dir / "curves" / "stage2.png").read_bytes()[:4] == b"\x89PNG"
    assert list((result.run_dir / "tensorboard").glob("events.out.tfevents.*"))
    stage1 = load_checkpoint(result.run_dir / "checkpoints" / "stage1.pt")
    final = load_checkpoint(result.model_path)
    assert (stage1.stage, stage1.n_actions) == (0, 3)
    assert (final.stage, final.n_actions) == (1, 4)
    assert final.model_state["advantage.weight"].shape[0] == 4
    assert final.config == config
    assert len(reports) == len(rows)
    assert {"stage", "episode", "success_rate", "epsilon", "sps"} <= set(reports[-1])
    json.dumps(reports)
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert summary == json.loads(json.dumps(result.summary()))
    assert [row["stage"] for row in summary["final_model_by_stage"]] == [1, 2]  # every stage on the final model
    plan = parse_instruction(config.task.instruction)
    assert [row["stage_text"] for row in summary["final_model_by_stage"]] == [plan.stage(k).model_text
                                                                             for k in range(plan.n_stages)]
    assert all(row["episodes"] == 3 and 0.0 <= row["success_rate"] <= 1.0 for row in summary["final_model_by_stage"])
    assert reports[0]["epsilon"] == pytest.approx(0.9) and reports[-1]["stage"] == 2
    first_of_stage2 = next(r for r in reports if r["stage"] == 2)
    assert first_of_stage2["epsilon"] == pytest.approx(config.exploration.epsilon_restart)


@pytest.mark.slow
def test_tensorboard_has_the_issue_tags(tmp_path: Path, encoder_file: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    result = start_run(tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread"}), show_progress=False)
    events = EventAccumulator(str(result.run_dir / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/success_rate", "charts/episode_length", "charts/return", "losses/td_loss", "curriculum/stage",
            "charts/SPS", "charts/greedy_success"} <= tags


def test_stages_follow_the_instruction() -> None:
    config = TrainConfig().replace(**{"task.objects": ("bowl", "bread", "vase"), "curriculum.stage_episodes": 100, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.3, "checks.success_window": 10})
    plan = parse_instruction("find the bread, take it, go to the fridge, and place the bread inside")
    stages = build_stages(plan, config)
    assert [s.index for s in stages] == [0, 1, 2, 3]
    assert [s.n_actions for s in stages] == [3, 4, 4, 5]
    assert stages[2].plans[0].text == "find the bowl, take it, go to the fridge"
    assert [p.subtasks[-1].object for p in stages[3].plans] == ["bowl", "bread", "vase"]
    assert all(s.episode_budget == 100 and s.min_episodes == 30 for s in stages)  # decay 30 > minimum 10
    (baseline,) = build_stages(plan, config.replace(**{"curriculum.enabled": False}))
    assert baseline.index == 3 and baseline.episode_budget == 400 and baseline.n_actions == 5


def test_epsilon_decays_linearly_then_stays() -> None:
    config = TrainConfig().replace(**{"exploration.epsilon_start": 0.9, "exploration.epsilon_restart": 0.5, "exploration.epsilon_end": 0.1, "exploration.epsilon_decay_fraction": 0.5, "curriculum.stage_episodes": 100})
    stage = Stage(0, (), 3, 100, 10)
    assert [round(epsilon_at(e, stage, config, True), 3) for e in (0, 25, 50, 80)] == [0.9, 0.5, 0.1, 0.1]
    assert [round(epsilon_at(e, stage, config, False), 3) for e in (0, 25, 50)] == [0.5, 0.3, 0.1]


class RecordingLearner:
    """What a :class:`GreedyCheck` asks of a learner, recorded."""

    def __init__(self) -> None:
        self.online, self.target = torch.nn.Linear(1, 1), torch.nn.Linear(1, 1)
        self.allowed = torch.ones(3, dtype=torch.bool)
        self.learning_rates: list[float] = []
        self.syncs, self.target_tau = 0, 0.5

    def set_learning_rate(self, rate: float) -> None:
        self.learning_rates.append(rate)

    def sync_target(self) -> None:
        self.syncs += 1


def check_of(stage: Stage, **changes: Any) -> GreedyCheck:
    config = TrainConfig().replace(**{"checks.success_threshold": 0.9, "checks.every": 10, **changes})
    return GreedyCheck(config, stage, RecordingLearner(), stage.min_episodes)


def test_a_stage_ends_on_its_budget_or_on_greedy_success() -> None:
    stage = Stage(0, (), 3, episode_budget=50, min_episodes=20)
    check = check_of(stage)
    assert not check.stage_done(30) and check.stage_done(50)  # no check yet: only the budget ends it
    check.after(1.0, 5)
    assert not check.stage_done(19) and check.stage_done(20)  # good, but not before the minimum
    check.after(0.8, 30)
    assert not check.stage_done(30) and check.stage_done(50)
    assert not check.due(39) and check.due(40)  # checks.every (100 by default) after the last one
    assert passes(0.95, 0.95) and not passes(0.9499, 0.95) and not passes(None, 0.0)  # reaching it is enough


def test_success_counts_episodes_in_the_order_they_started() -> None:
    window = SuccessWindow(4)
    window.add(1, True)  # a short success that started after episode 0 ...
    window.add(2, True)
    assert list(window.outcomes) == []  # ... waits for episode 0, still running
    window.add(0, False)
    window.add(4, True)
    assert list(window.outcomes) == [False, True, True] and window.rate == pytest.approx(2 / 3)
    window.add(3, False)  # releases 3, then 4; the window keeps the last 4
    assert list(window.outcomes) == [True, True, False, True]
    window.add(6, True)
    window.abandon(5)  # stopped early (a greedy check): counts neither way, and no longer blocks 6
    assert list(window.outcomes) == [True, False, True, True]


def test_objects_by_name_or_count() -> None:
    assert resolve_objects("9") == PAPER_PICKABLE == PICKABLE[:9]
    assert resolve_objects(" bowl, bread ,vase") == ("bowl", "bread", "vase")
    with pytest.raises(InstructionError, match="unknown object\\(s\\) 'spoon'; supported: bowl"):
        resolve_objects("bowl,spoon")
    assert resolve_objects("12") == PICKABLE
    with pytest.raises(InstructionError, match="object count 13 out of range; choose 1..12"):
        resolve_objects("13")


@pytest.mark.parametrize("argv, message", [
    (["--instruction", "slice the bread"], "slice"),
    (["--objects", "bowl,spoon"], "spoon"),
    (["--set", "learning_rat=1"], "KEY one of"),
    (["--set", "optimisation.batch_size=many"], "bad value for optimisation.batch_size"),
    (["--set", "reward.scaling=cubic"], "unknown reward scaling 'cubic'"),
    (["--set", "reward.stage_rewards=5,nan"], "must be numbers in"),
    (["--set", "reward.step_penalty=1e400"], "must be numbers in"),
    (["--set", "reward.bonus=1"], "KEY one of"),
    (["--set", "exploration.guide_fraction=half"], "bad value for exploration.guide_fraction"),
    (["--set", "exploration.guide_fraction=nan"], "guide_fraction must be in [0, 1], got nan"),
    (["--set", "curriculum.stage_retries=1e9999"], "stage_retries"),
    (["--set", "exploration.guide_loop_guard=sometimes"], "bad value for exploration.guide_loop_guard"),
    (["--set", "checks.loop_guard=2"], "bad value for checks.loop_guard"),
    (["--set", "checks.cycle_stop=maybe"], "bad value for checks.cycle_stop"),
    (["--set", "checks.confirm_episodes=-1"], "confirm_episodes"),
    (["--set", "checks.confirm_episodes=half"], "bad value for checks.confirm_episodes"),
    (["--set", "checks.confirm_episodes=inf"], "bad value for checks.confirm_episodes"),
    (["--set", "exploration.epsilon_decay_fraction=nan"], "epsilon_decay_fraction must be in [0, 1], got nan"),
    (["--set", "exploration.epsilon_decay_fraction=1.5"], "epsilon_decay_fraction must be in [0, 1], got 1.5"),
    (["--set", "dqn.advantage_alpha=1.5"], "advantage_alpha"),
    (["--set", "dqn.advantage_alpha=wide"], "bad value for dqn.advantage_alpha"),
    (["--set", "dqn.advantage_alpha=nan"], "advantage_alpha"),
    (["--set", "exploration.failed_start_fraction=1.5"], "failed_start_fraction must be in [0, 1], got 1.5"),
    (["--set", "exploration.failed_start_fraction=some"], "bad value for exploration.failed_start_fraction"),
    (["--set", "exploration.failed_start_epsilon=-0.1"], "failed_start_epsilon must be in [0, 1], got -0.1"),
    (["--set", "exploration.failed_start_fraction=nan"], "failed_start_fraction must be in [0, 1], got nan"),
    (["--set", "exploration.failed_start_epsilon=inf"], "failed_start_epsilon must be in [0, 1], got inf"),
    (["--set", "dqn.advantage_alpha=inf"], "advantage_alpha"),
    (["--set", "dqn.policy_network=snapshot"], "unsupported dqn.policy_network 'snapshot'; supported: online, "
                                               "target_after_check"),
    (["--set", "dqn.policy_network=nan"], "unsupported dqn.policy_network 'nan'"),
    (["--set", "dqn.target_sync_updates=0"], "target_sync_updates"),
    (["--set", "dqn.target_sync_updates=inf"], "bad value for dqn.target_sync_updates"),
    (["--set", "dqn.target_tau=nan"], "target_tau must be in [0, 1], got nan"),
    (["--encoder", "vgg"], "unsupported encoder.name 'vgg'"),
    (["--set", "stage_episodes=5"], "curriculum.stage_episodes"),  # a flat name says its group
    (["--set", "optimisation.grad_clip=-1"], "grad_clip must be > 0, got -1"),
    (["--set", "optimisation.grad_clip=nan"], "grad_clip must be > 0"),
    (["--set", "model.hidden_sizes=0"], "model.hidden_sizes must be 1 to 8 layer widths"),
    (["--set", "model.hidden_sizes="], "model.hidden_sizes must be 1 to 8 layer widths"),
    (["--set", "model.hidden_sizes=-5"], "model.hidden_sizes must be 1 to 8 layer widths"),
    (["--set", "model.hidden_sizes=1000000000"], "model.hidden_sizes must be 1 to 8 layer widths"),
    (["--set", "optimisation.learning_starts=-1000000"], "learning_starts must be in [0, 2e+06]"),
    (["--set", "optimisation.batch_size=1000000000000"], "batch_size must be in [1, 65536]"),
    (["--set", "dqn.replay_capacity=1000000000000"], "replay_capacity must be in [1, 2e+06]"),
    (["--set", "model.lstm_hidden=100000000"], "lstm_hidden must be in [1, 4096]"),
    (["--set", "model.max_tokens=100000000"], "max_tokens must be in [1, 256]"),
    (["--set", "run.n_envs=100000"], "n_envs must be in [1, 256]"),
    (["--set", "optimisation.updates_per_step=1e300"], "updates_per_step must be <= 64, got 1e+300"),
    (["--seed", "-1"], "seed must be in [0, "),
    (["--seed", str(2**70)], "seed must be in [0, "),
    (["--exp-name", "x" * 300], "run.exp_name must be a name"),
    (["--exp-name", "/../../../x"], "run.exp_name must be a name"),
    (["--instructions", "/dev/zero"], "instructions"),
    (["--copy-model", "/nonexistent/dir/model.pt"], "does not exist"),
    (["--copy-model", "/tmp"], "is a folder"),
    (["--set", "model.hidden_sizes=8192,8192,8192"], "; at most 20,000,000"),
    (["--set", "model.history_frames=8", "--set", "dqn.replay_capacity=2000000", "--encoder", "resnet18",
      "--encoder-weights", "/no/such/file.pth"], "GiB; at most 8 GiB"),
    (["--encoder", "resnet18"], "encoder 'resnet18' needs weights"),
    (["--encoder", "resnet18", "--encoder-weights", "/no/such/file.pth"], "does not exist"),
    (["--encoder", "resnet18", "--image-size-typo"], None),
])
def test_bad_command_lines_are_clear_errors(argv: list[str], message: str | None, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    if message is None:
        with pytest.raises(SystemExit):
            train_cli.main(argv)
        return
    assert train_cli.main(argv + ["--runs-dir", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # nothing was started


@pytest.mark.parametrize("runs_dir", ["/proc/self", "/proc/self/no/such"])
def test_a_runs_folder_where_no_run_folder_can_be_made_is_refused_before_any_work(
        runs_dir: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert train_cli.main(["--runs-dir", runs_dir, "--no-progress"]) == 2
    assert "cannot make run folders in" in capsys.readouterr().err


@pytest.mark.slow
def test_nan_loss_stops_the_stage_and_keeps_the_last_good_checkpoint(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    honest = DQNLearner.td_loss
    calls = {"n": 0}

    def eventually_nan(self: DQNLearner, batch: object) -> torch.Tensor:
        calls["n"] += 1
        loss = honest(self, batch)
        return loss * float("nan") if calls["n"] > 60 else loss

    monkeypatch.setattr(DQNLearner, "td_loss", eventually_nan)
    config = tiny_config(tmp_path, encoder_file, **{"optimisation.updates_per_step": 1.0, "run.checkpoint_every": 2, "curriculum.stage_episodes": 200})
    expected = r"stage1 stopped: TD loss is nan at update 60; last good checkpoint: .*latest.pt"
    with pytest.raises(TrainingError, match=expected):
        start_run(config, show_progress=False)
    (run_dir,) = tmp_path.iterdir()
    kept = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    assert all(torch.isfinite(value).all() for value in kept.model_state.values())
    assert not (run_dir / "checkpoints" / "model.pt").exists()


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="unsupported optimisation.optimizer 'sgd'; supported: rmsprop, adam"):
        TrainConfig().replace(**{"optimisation.optimizer": "sgd"})
    with pytest.raises(ConfigError, match="epsilon_start must be in \\[0, 1\\], got 1.5"):
        TrainConfig().replace(**{"exploration.epsilon_start": 1.5})
    with pytest.raises(ConfigError, match="unknown config keys \\['colour'\\]"):
        TrainConfig.from_dict({"colour": "red"})
    with pytest.raises(ConfigError, match="final_eval_episodes"):
        TrainConfig().replace(**{"run.final_eval_episodes": -1})
    for bad in (1.5, -0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="guide_fraction must be in \\[0, 1\\]"):
            TrainConfig().replace(**{"exploration.guide_fraction": bad})


@pytest.mark.slow
def test_a_stage_that_runs_out_of_budget_keeps_its_best_greedy_weights(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rates = iter([0.8, 0.3])  # the first check is the best; the threshold (0.95) is never reached
    snapshots: list[dict[str, torch.Tensor]] = []

    def scripted_check(self: GreedyCheck, *args: object) -> tuple:
        snapshots.append({k: v.clone() for k, v in self.learner.online.state_dict().items()})
        return next(rates), 0, 0, []

    monkeypatch.setattr(GreedyCheck, "run", scripted_check)
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 40, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.5, "checks.every": 10})
    result = start_run(config, show_progress=False)
    assert len(snapshots) == 2 and result.stages[0]["greedy_success_rate"] == 0.8
    kept = load_checkpoint(result.model_path).model_state
    for key, value in snapshots[0].items():
        assert torch.equal(kept[key], value), key
    assert not all(torch.equal(kept[k], v) for k, v in snapshots[1].items())


@pytest.mark.slow
def test_the_budget_counts_check_episodes_and_the_run_says_which_were_which(tmp_path: Path,
                                                                           encoder_file: Path) -> None:
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 50, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.2, "checks.every": 10, "checks.success_threshold": 1.0})  # never passes: the stage plays its whole budget
    (stage,) = start_run(config, show_progress=False).stages
    (run_dir,) = tmp_path.iterdir()
    checks = read_metrics(run_dir / "checks.csv")
    rows = read_metrics(run_dir / "metrics.csv")
    assert stage["episodes"] == stage["train_episodes"] + stage["check_episodes"] == 50
    assert stage["check_episodes"] == sum(row["episodes"] for row in checks) > 0
    assert stage["train_episodes"] == len(rows)
    after = [row["stage_episode"] for row in checks]
    assert after[0] >= 10 and all(later - earlier >= 10 for earlier, later in zip(after, after[1:]))
    assert checks[-1]["episodes"] <= config.checks.success_window  # the last one plays only what the budget has left
    counted = [row["check_episodes"] for row in rows]
    assert counted == sorted(counted) and counted[-1] <= stage["check_episodes"]


def test_learning_rate_drops_once_a_check_of_the_stage_reached_the_level() -> None:
    stage = Stage(0, (), 3, episode_budget=50, min_episodes=20)
    check = check_of(stage, **{"optimisation.learning_rate": 1e-3, "optimisation.learning_rate_drop": 0.25,
                               "checks.learning_rate_drop_at": 0.85, "checks.target_acts_at": 0.9})
    for rate in (0.5, 0.84, 0.85, 0.6):  # the best check so far decides
        check.after(rate, 0)
    assert check.learner.learning_rates == pytest.approx([1e-3, 1e-3, 1e-3, 2.5e-4, 2.5e-4])
    assert not check.target_acts and check.learner.target_tau == 0.0  # dqn.target_tau (0 by default)
    check.after(0.95, 0)
    assert check.target_acts and check.learner.syncs == 1  # the target acts from 0.9 on: synced once
    check.after(0.99, 0)
    assert check.learner.syncs == 1 and check.actor().network is check.learner.target
    online = check_of(stage, **{"dqn.policy_network": "online"})
    online.after(1.0, 0)
    assert not online.target_acts and online.actor().network is online.learner.online


@pytest.mark.slow
def test_greedy_checks_feed_the_replay_buffer(tmp_path: Path, encoder_file: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    honest_step = Rollout.step
    in_check, seen = flag_greedy_checks(monkeypatch), []

    def step(self: Rollout, *args: Any, **kwargs: Any) -> dict:
        if isinstance(args[2], NetworkActor):  # the trainer's steps (not the final model's evaluation)
            seen.append((in_check[0], (args[4] if len(args) > 4 else kwargs.get("replay")) is not None))
        return honest_step(self, *args, **kwargs)

    monkeypatch.setattr(Rollout, "step", step)
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 30, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.2, "checks.every": 10})
    start_run(config, show_progress=False)
    assert {fed for checking, fed in seen if checking} == {True}
    assert {fed for checking, fed in seen if not checking} == {True}


@pytest.mark.slow
def test_target_after_check_acts_online_until_a_check_reaches_the_level_then_a_target_snapshot(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rates, seen = iter([0.5, 0.9, 0.6]), []
    acting: list[bool] = []
    honest_step = Rollout.step

    def scripted_check(self: GreedyCheck, *args: object) -> tuple:
        checked = self.actor().network
        seen.append((checked is self.learner.target, {k: v.clone() for k, v in checked.state_dict().items()},
                     {k: v.clone() for k, v in self.learner.online.state_dict().items()}))
        return next(rates), 0, 0, []

    def watched_step(self: Rollout, episodes: list, envs: list, actor: Any, *args: Any) -> object:
        if isinstance(actor, NetworkActor):  # the trainer's steps (not the final model's evaluation)
            acting.append(actor.network is actor.learner.target)
        return honest_step(self, episodes, envs, actor, *args)

    monkeypatch.setattr(GreedyCheck, "run", scripted_check)
    monkeypatch.setattr(Rollout, "step", watched_step)
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 50, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.4, "checks.every": 10, "dqn.target_tau": 0.5, "dqn.target_sync_updates": 10_000, "dqn.policy_network": "target_after_check", "checks.target_acts_at": 0.85})
    result = start_run(config, show_progress=False)
    assert [target for target, _, _ in seen] == [False, False, True], "the target is checked after the 0.9"
    # the switch synced the target to the online weights that the 0.9 check judged, and then held it
    # (no Polyak steps at tau 0.5 any more): the third check (0.6) judged that snapshot, not the
    # online weights that learned on
    _, judged, _ = seen[1]
    _, third, online_then = seen[2]
    assert all(torch.equal(third[k], judged[k]) for k in judged)
    assert not all(torch.equal(online_then[k], judged[k]) for k in judged)
    assert True in acting and acting.index(True) > 0 and all(acting[acting.index(True):])
    kept = load_checkpoint(result.model_path).model_state  # the best check (0.9) is what the stage keeps
    assert all(torch.equal(kept[k], judged[k]) for k in judged)
    assert config.replace(**{"dqn.policy_network": "online"}).dqn.policy_network == "online"
    with pytest.raises(ConfigError, match="policy_network"):
        config.replace(**{"dqn.policy_network": "snapshot"})


def test_the_reward_is_one_nested_config_and_old_flat_configs_still_load() -> None:
    nested = TrainConfig().replace(**{"reward.shaping": "neutral", "reward.step_penalty": -0.1})
    assert nested.reward.shaping == "neutral" and nested.reward.step_penalty == -0.1
    assert TrainConfig.from_dict(nested.to_dict()) == nested
    flat = {old: TrainConfig().fields()[new] for old, new in FLAT_KEYS.items()}  # every field at the top
    flat.update(step_penalty=-0.1, stage_rewards=[5.0, 10.0], reward_scaling="norm", reward_shaping="neutral",
                policy_network="target_after_drop", rehearsal_fraction=0.0, check_early_stop=False)
    old = TrainConfig.from_dict(flat)  # run folders and checkpoints written before the nesting
    assert (old.reward.step_penalty, old.reward.stage_rewards, old.reward.scaling, old.reward.shaping) == (
        -0.1, (5.0, 10.0), "norm", "neutral")
    assert old.dqn.policy_network == "target_after_check" and old.checks == TrainConfig().checks
    with pytest.raises(ConfigError, match="unknown config keys \\['reward.bonus'\\]"):
        TrainConfig.from_dict({"reward": {"bonus": 1.0}})
    with pytest.raises(ConfigError, match="must be an object"):
        TrainConfig.from_dict({"checks": [1, 2]})
    with pytest.raises(ConfigError, match="a train config must be a JSON object"):
        TrainConfig.from_dict([1])


def test_a_committed_run_folder_of_the_flat_config_loads_as_the_default_preset() -> None:
    saved = json.loads((Path(__file__).parents[1] / "results" / "default-preset" / "seed1" / "config.json").read_text())
    assert "stage_episodes" in saved  # written with every field at the top
    config = TrainConfig.from_dict(saved)
    assert config.replace(**{"run.exp_name": "icl", "run.runs_dir": "runs"}) == TrainConfig().replace(seed=config.seed)
    with pytest.raises(ConfigError, match="unknown reward shaping 'sideways'"):
        TrainConfig().replace(**{"reward.shaping": "sideways"})


@pytest.mark.slow
def test_every_check_plays_its_whole_window_but_the_last(tmp_path: Path, encoder_file: Path) -> None:
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "task.objects": ("bread",), "curriculum.stage_episodes": 150, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.1, "checks.every": 5, "checks.success_threshold": 1.0})
    (stage,) = start_run(config, show_progress=False).stages
    (run_dir,) = tmp_path.iterdir()
    checks = read_metrics(run_dir / "checks.csv")
    assert stage["check_episodes"] == sum(row["episodes"] for row in checks)
    assert all(row["complete"] == 1 for row in checks)
    assert all(row["episodes"] == config.checks.success_window for row in checks[:-1])
    assert stage["greedy_success_rate"] == max(row["greedy_success"] for row in checks)


@pytest.mark.slow
def test_cycle_stop_feeds_the_replay_buffer_what_playing_the_cycle_out_would_have(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The one check of a stage (10 training episodes, then 20 check episodes): the rows it adds
    to the replay buffer are the same with and without ``check_cycle_stop``, in fewer steps."""
    from icl_policy_node.training.replay_buffer import ReplayBuffer

    in_check, added = flag_greedy_checks(monkeypatch), []
    honest_add = ReplayBuffer.add

    def add(self: ReplayBuffer, *columns: object) -> None:
        if in_check[0]:
            added.extend(tuple(np.asarray(column[i]).tobytes() for column in columns) for i in range(len(columns[0])))
        honest_add(self, *columns)

    monkeypatch.setattr(ReplayBuffer, "add", add)
    rows, steps = {}, {}
    for cut in (False, True):
        added.clear()
        config = tiny_config(tmp_path / str(cut), encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 30, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.2, "checks.every": 10, "checks.success_threshold": 1.0, "checks.confirm_episodes": 0, "task.maxtime": 60, "checks.cycle_stop": cut})
        run_dir = start_run(config, show_progress=False).run_dir
        (check,) = read_metrics(run_dir / "checks.csv")
        rows[cut], steps[cut] = sorted(added), check["env_steps"]
    assert rows[True] == rows[False] and len(rows[True]) >= steps[False]
    assert steps[True] < steps[False]


@pytest.mark.slow
@pytest.mark.parametrize("confirm", [0, 30])
def test_a_passing_check_plays_on_and_the_stage_exits_on_all_its_episodes(tmp_path: Path, encoder_file: Path,
                                                                           confirm: int) -> None:
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 200, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.05, "checks.every": 10, "checks.success_threshold": 0.0, "checks.confirm_episodes": confirm})  # the first check passes
    (stage,) = start_run(config, show_progress=False).stages
    (run_dir,) = tmp_path.iterdir()
    (check,) = read_metrics(run_dir / "checks.csv")
    assert check["episodes"] == stage["check_episodes"] == config.checks.success_window + confirm
    assert stage["greedy_success_rate"] == check["greedy_success"]
    assert round(check["greedy_success"] * check["episodes"]) == pytest.approx(
        check["greedy_success"] * check["episodes"])  # a share of all its episodes


@pytest.mark.slow
def test_a_later_stage_that_misses_is_retried_from_the_previous_stage_and_keeps_its_best_attempt(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scripted = iter([0.4, 0.6, 0.2])  # stage 2: attempt 1 best 0.6, attempt 2 best 0.2, attempt 3 0.5
    honest = GreedyCheck.run

    def check(self: GreedyCheck, *args: object) -> tuple:
        _, played, steps, failed = honest(self, *args)
        return (1.0 if self.stage.index == 0 else next(scripted, 0.5)), played, steps, failed

    monkeypatch.setattr(GreedyCheck, "run", check)
    config = tiny_config(tmp_path, encoder_file, **{"curriculum.stage_episodes": 30, "curriculum.min_stage_episodes": 10, "exploration.epsilon_decay_fraction": 0.2, "checks.every": 10, "checks.success_window": 4, "curriculum.stage_retries": 2})
    result = start_run(config, show_progress=False)
    stage1, stage2 = result.stages
    assert stage1["attempts"] == 1 and stage2["attempts"] == 3
    assert [a["greedy_success"] for a in stage2["earlier_attempts"]] == [0.6, 0.5]
    assert stage2["greedy_success_rate"] == 0.6  # attempt 1's weights are kept
    checkpoints = result.run_dir / "checkpoints"
    kept, final = load_checkpoint(checkpoints / "stage2_attempt1.pt"), load_checkpoint(result.model_path)
    assert all(torch.equal(kept.model_state[k], v) for k, v in final.model_state.items())
    assert stage2["episodes"] == sum(a["episodes"] for a in stage2["earlier_attempts"]) + 30  # every attempt counted
    assert stage2["seconds"] > sum(a["seconds"] for a in stage2["earlier_attempts"]) > 0  # and its time
    rows = [row for row in read_metrics(result.run_dir / "metrics.csv") if row["stage"] == 2]
    assert sorted({row["attempt"] for row in rows}) == [1, 2, 3]
    assert [row["stage_episode"] for row in rows if row["attempt"] == 2][0] == 1  # counts again per attempt
    assert stage2["train_episodes"] == len(rows)


def flag_greedy_checks(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """A one-item list that holds True while the trainer plays a greedy check (``GreedyCheck.run``
    patched to set it)."""
    in_check = [False]
    honest_check = GreedyCheck.run

    def check(self: GreedyCheck, *args: object) -> tuple:
        in_check[0] = True
        try:
            return honest_check(self, *args)
        finally:
            in_check[0] = False

    monkeypatch.setattr(GreedyCheck, "run", check)
    return in_check


@pytest.mark.slow
def test_the_previous_stage_guides_only_training_episodes_of_later_stages_and_hands_over(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from icl_policy_node.training.guide import StageGuide

    calls: list[tuple[int, bool, list[str]]] = []
    guard_kinds: set[str] = set()
    in_check = flag_greedy_checks(monkeypatch)
    honest_act = StageGuide.act

    def act(self: StageGuide, features: object, plan_indices: list[int], guards: list[object]) -> object:
        actions = honest_act(self, features, plan_indices, guards)
        calls.append((self.subtasks, in_check[0], [int(a) for a in actions]))
        guard_kinds.update(type(guard).__name__ for guard in guards)
        return actions

    monkeypatch.setattr(StageGuide, "act", act)
    config = tiny_config(tmp_path, encoder_file, **{"exploration.guide_fraction": 0.5, "exploration.guide_loop_guard": True})
    result = start_run(config, show_progress=False)
    rows = read_metrics(result.run_dir / "metrics.csv")
    assert guard_kinds == {"LoopGuard"}  # every guided episode acts through its own guard
    assert not any(row["guided"] for row in rows if row["stage"] == 1)  # stage 1 has no previous stage
    stage2 = [row["guided"] for row in rows if row["stage"] == 2]
    assert 0 < sum(stage2) < len(stage2)  # about half of them
    assert calls and all(subtasks == 1 and not checking for subtasks, checking, _ in calls)
    assert all(action in (0, 1, 2) for *_, actions in calls for action in actions)  # stage 1's own actions


@pytest.mark.slow
def test_with_check_loop_guard_only_the_greedy_checks_act_through_a_guard_one_per_episode(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import numpy as np

    from icl_policy_node.core.encoders import SimCNN
    from icl_policy_node.core.loop_guard import LoopGuard

    encoder_dim = SimCNN.feature_dim
    chosen: list[tuple[bool, int, int]] = []  # (in a check, the guard's id, the action)
    in_check = flag_greedy_checks(monkeypatch)
    honest_choose = LoopGuard.choose

    def choose(self: LoopGuard, observation: np.ndarray, q_values: object, action_ids: object) -> int:
        assert observation.shape == (encoder_dim,), "the guard keys on the view"
        action = honest_choose(self, observation, q_values, action_ids)
        chosen.append((in_check[0], id(self), action))
        return action

    monkeypatch.setattr(LoopGuard, "choose", choose)
    result = start_run(tiny_config(tmp_path, encoder_file, **{"checks.loop_guard": True, "model.history_frames": 2}),
                       show_progress=False)
    checks = read_metrics(result.run_dir / "checks.csv")
    assert checks and chosen and all(checking for checking, _, _ in chosen), "training episodes are never guarded"
    assert len({guard for _, guard, _ in chosen}) > 1, "each check episode has its own guard"
    stage1 = [action for _, _, action in chosen][:10]
    assert set(stage1) <= {0, 1, 2}, "only the stage's actions"


class FixedQ(torch.nn.Module):
    """A network whose Q-values are the same rows whatever it reads."""

    def __init__(self, rows: list[list[float]]) -> None:
        super().__init__()
        self.rows = torch.tensor(rows)

    def q_from_text(self, features: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.rows[:len(features)]


def test_a_guide_acts_greedily_over_its_own_actions_and_hands_over_after_its_subtasks() -> None:
    import numpy as np

    from icl_policy_node.training.guide import StageGuide

    guide = StageGuide(FixedQ([[1.0, 2.0, 0.5, 9.0], [3.0, 0.0, 0.0, 9.0]]),  # action 3: not the guide's
                       np.array([True, True, True, False]), 2, torch.zeros(2, 3), 4)
    assert list(guide.act(np.zeros((2, 4), np.float32), [1, 0], [None, None])) == [1, 0]
    assert not guide.hands_over({"subtask_index": 1}) and guide.hands_over({"subtask_index": 2})
    assert not guide.hands_over({"interrupted": True})  # a step the backend could not finish


def test_a_guide_with_a_loop_guard_tries_its_next_best_action_on_a_view_it_saw_and_never_a_foreign_one() -> None:
    import numpy as np

    from icl_policy_node.core.loop_guard import LoopGuard
    from icl_policy_node.training.guide import StageGuide

    q = FixedQ([[1.0, 2.0, 0.5, 9.0]])  # action 3: not the guide's
    guide = StageGuide(q, np.array([True, True, True, False]), 2, torch.zeros(1, 3), 4)
    view, other_view, guard = np.zeros((1, 4), np.float32), np.ones((1, 4), np.float32), LoopGuard()
    chosen = [int(guide.act(view, [0], [guard])[0]) for _ in range(4)]
    assert chosen == [1, 0, 2, 1]  # best, then the untried ones by value, then the least tried (better-valued)
    assert int(guide.act(other_view, [0], [guard])[0]) == 1  # a new view: plain greedy
    assert guard.overrides == 2
    # without a guard the same view gets the same greedy action every time (the loop)
    assert {int(guide.act(view, [0], [None])[0]) for _ in range(3)} == {1}
    # a history stack (two frames of two features): the guard keys on the newest frame, the view
    stacked = StageGuide(q, np.array([True, True, True, False]), 2, torch.zeros(1, 3), 2)
    guard = LoopGuard()
    chosen = [int(stacked.act(np.array([[0.0, 0.0, older, older]], np.float32), [0], [guard])[0])
              for older in (5, 7)]
    assert chosen == [1, 0], "the same newest frame after other older ones is a view seen before"


@pytest.mark.slow
def test_training_episodes_start_again_where_the_latest_check_failed_and_explore_there(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``failed_start_fraction`` 1 every training episode after a check with failures starts
    from one of that check's failed starts (plan and start seed) in the same stage, at
    ``failed_start_epsilon`` at least; ``metrics.csv`` marks them."""
    from icl_policy_node.training import rollout as rollout_module
    from icl_policy_node.training.inprocess_backend import InProcessBackend
    from icl_policy_node.training.trainer import CurriculumTrainer

    in_check = flag_greedy_checks(monkeypatch)
    events: list[tuple[str, Any]] = []  # ("train", (subtasks, text, seed)) or ("check", (subtasks, failures))
    epsilons: list[float] = []
    honest_reset, honest_check = InProcessBackend.reset, GreedyCheck.run
    honest_train = CurriculumTrainer.train
    honest_greedy = rollout_module.epsilon_greedy

    def reset(self: InProcessBackend, env: int, plan: Any, seed: int, layout: str | None = None) -> Any:
        if not in_check[0]:
            events.append(("train", (len(plan.subtasks), plan.text, seed)))
        return honest_reset(self, env, plan, seed, layout)

    def check(self: GreedyCheck, *args: Any) -> tuple:
        result = honest_check(self, *args)
        failures = {(self.stage.plans[plan].text, seed) for plan, _, seed in result[3]}
        events.append(("check", (self.stage.index + 1, failures)))
        return result

    def epsilon_greedy(q: np.ndarray, allowed: np.ndarray, epsilon: Any, rng: np.random.Generator) -> np.ndarray:
        epsilons.extend(np.atleast_1d(epsilon).tolist())
        return honest_greedy(q, allowed, epsilon, rng)

    def train(self: CurriculumTrainer) -> Any:
        try:
            return honest_train(self)
        finally:
            events.append(("end", None))  # the run's final evaluations follow

    monkeypatch.setattr(InProcessBackend, "reset", reset)
    monkeypatch.setattr(GreedyCheck, "run", check)
    monkeypatch.setattr(CurriculumTrainer, "train", train)
    monkeypatch.setattr(rollout_module, "epsilon_greedy", epsilon_greedy)
    config = tiny_config(tmp_path, encoder_file, **{"exploration.failed_start_fraction": 1.0, "exploration.failed_start_epsilon": 0.7, "exploration.guide_fraction": 0.0, "checks.success_threshold": 1.0, "curriculum.stage_episodes": 100, "checks.every": 20})
    result = start_run(config, show_progress=False)
    latest: tuple[int, set[tuple[str, int]]] | None = None  # the latest check's stage and failed starts
    again = 0
    for kind, event in events[:events.index(("end", None))]:
        if kind == "check":
            latest = event
            continue
        subtasks, text, seed = event
        if latest is not None and latest[0] == subtasks and latest[1]:
            assert (text, seed) in latest[1], "a training episode after a failing check starts where it failed"
            again += 1
    assert again > 0, "the tiny policy fails some check episodes"
    rows = read_metrics(result.run_dir / "metrics.csv")
    assert 0 < sum(row["failed_start"] for row in rows) <= again  # episodes cut by the next check are not rows
    assert 0.7 in epsilons, "failed starts explore at failed_start_epsilon"
    assert all(row["epsilon"] >= 0.7 for row in rows if row["failed_start"]), "metrics.csv says so"
    assert any(row["epsilon"] < 0.7 for row in rows if not row["failed_start"])


def test_train_help_imports_neither_torch_nor_pybullet() -> None:
    """``icl train --help`` answers from the parser alone: no torch, no PyBullet banner."""
    import subprocess
    import sys

    code = ("import sys\nfrom icl_policy_node.training import train_cli\ntry:\n    train_cli.main(['--help'])\n"
            "except SystemExit:\n    pass\nprint('torch' in sys.modules, 'pybullet' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "--set KEY=VALUE" in done.stdout and "pybullet build time" not in done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == "False False"


@pytest.mark.slow
def test_updates_from_the_first_step_train_without_error(tmp_path: Path, encoder_file: Path) -> None:
    """``optimisation.learning_starts=0`` with one update a step: the first update waits for the first
    transition instead of sampling an empty buffer."""
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 12,
                                                   "optimisation.learning_starts": 0,
                                                   "optimisation.updates_per_step": 1.0})
    (stage,) = start_run(config, show_progress=False).stages
    assert stage["episodes"] == 12


@pytest.mark.parametrize("key", sorted(k for k, v in TrainConfig.field_defaults().items()
                                       if isinstance(v, (int, float)) and not isinstance(v, bool)))
def test_every_number_of_the_config_refuses_what_is_outside_its_range_in_one_clear_error(key: str) -> None:
    """``--set KEY=VALUE`` with NaN, infinities, huge, negative and non-numbers: a ConfigError naming
    the field, or (a value inside the field's bounds) a config that holds it; never anything else."""
    for text in ("nan", "inf", "-inf", "1e300", "-1e300", "-1", "10" * 40, "many", ""):
        try:
            config = TrainConfig().replace(**dict([train_cli.parse_assignment(f"{key}={text}")]))
        except ConfigError as error:
            assert key.rpartition(".")[2] in str(error), (key, text, str(error))
            continue
        value = config.fields()[key]
        assert value == value and abs(value) < 1e12, (key, text, value)  # accepted only when finite and sane
