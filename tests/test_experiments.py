"""``icl experiments`` end to end at the quick budget: a suite's outputs match its runs' files,
finished runs are skipped, a failing run does not stop the suite, the sensitivity variants change
what they claim (read back from each run), and the Ray path on a Ray instance the test starts."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from icl_policy_node.experiments import campaign, cli as experiments, results_doc, suites
from icl_policy_node.training.metrics import read_metrics
from icl_policy_node.training.stats import wilson_interval
from icl_policy_node.experiments.runner import EvalSpec, LocalExecutor, RunSpec
from icl_policy_node.experiments.campaign import run_suite
from icl_policy_node.experiments.runner import RayExecutor
from icl_policy_node.experiments.suites import SUITES, Suite, SuitePlan

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def fixed_version() -> Any:
    """One code version for the whole module (other edits to the tree must not move its folders)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(campaign, "code_version", lambda: "test-version")
        yield


@pytest.fixture(scope="module")
def stages_root(fixed_version: None, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """results/ with the stages suite run once at the quick budget (one seed)."""
    root = tmp_path_factory.mktemp("results")
    run_suite("stages", "quick", seeds=1, root=root, executor=LocalExecutor(0))
    return root


def _summary(root: Path, folder: str) -> dict[str, Any]:
    return json.loads((root / folder / "summary.json").read_text())


def test_a_quick_suite_writes_its_summary_figures_and_table(stages_root: Path) -> None:
    folder = stages_root / "stages-quick"
    summary = _summary(stages_root, "stages-quick")
    assert summary["budget"]["name"] == "quick" and summary["code_version"] == "test-version"
    assert summary["failed"] == [] and summary["seeds"] == [1]
    for name in summary["figures"]:
        assert (folder / name).read_bytes()[:4] == b"\x89PNG"
    table = (folder / "table.md").read_text()
    assert "Budget `quick`" in table and "| stage 4 after stage 4 |" in table
    assert len(summary["runs"]["icl__s1"]["evals"]) == 10  # after stage k, each stage j <= k


def test_the_summary_numbers_are_the_run_files_numbers(stages_root: Path) -> None:
    summary = _summary(stages_root, "stages-quick")
    run = summary["runs"]["icl__s1"]
    run_dir = Path(run["run_dir"])
    rows, checks = read_metrics(run_dir / "metrics.csv"), read_metrics(run_dir / "checks.csv")
    assert run["totals"]["episodes"] == len(rows) + sum(c["episodes"] for c in checks)
    for k, stage in enumerate(run["totals"]["stages"], start=1):
        assert stage["train_episodes"] == sum(r["stage"] == k for r in rows)
        assert stage["check_episodes"] == sum(c["episodes"] for c in checks if c["stage"] == k)
    for name, compact in run["evals"].items():
        report = json.loads((run_dir / "evals" / f"{name}.json").read_text())
        assert compact["success_rate"] == report["success_rate"] and compact["episodes"] == 10
        assert report["successes"] == round(report["success_rate"] * 10)
        assert report["success_ci95"] == list(wilson_interval(report["successes"], 10))
    after = summary["results"]["after"]["4"]["2"]
    assert after["rate"] == run["evals"]["after4_on2"]["success_rate"]
    assert run["evals"]["after4_on2"]["stage"] == 2  # stage 4's checkpoint on stage 2's text


def test_running_again_trains_nothing(stages_root: Path) -> None:
    model = stages_root / "stages-quick" / "runs" / "icl__s1" / "checkpoints" / "model.pt"
    before = model.stat().st_mtime_ns
    argv = ["run", "stages", "--budget", "quick", "--seeds", "1", "--workers", "0", "--out", str(stages_root)]
    assert experiments.main(argv) == 0
    run = _summary(stages_root, "stages-quick")["runs"]["icl__s1"]
    assert run["status"] == "finished" and not run["trained_now"] and run["evaluated_now"] == 0
    assert model.stat().st_mtime_ns == before


def test_a_killed_run_resumes_from_its_latest_checkpoint(stages_root: Path) -> None:
    import shutil

    run_dir = stages_root / "stages-quick" / "runs" / "icl__s1"
    checkpoints = run_dir / "checkpoints"
    for path in [checkpoints / "model.pt", checkpoints / "stage4.pt", *(run_dir / "evals").glob("after4_*.json")]:
        path.unlink()
    shutil.copyfile(checkpoints / "stage3.pt", checkpoints / "latest.pt")  # as if killed during stage 4
    summary = run_suite("stages", "quick", seeds=1, root=stages_root, executor=LocalExecutor(0))
    run = summary["runs"]["icl__s1"]
    assert run["trained_now"] and run["evaluated_now"] == 4  # stage 4 and its four evaluations only
    assert [stage["stage"] for stage in run["totals"]["stages"]] == [1, 2, 3, 4]
    assert (checkpoints / "model.pt").is_file()


def test_the_report_shows_no_numbers_without_standard_results(stages_root: Path) -> None:
    text = results_doc.render(stages_root)
    assert "| stages | Fig. 5 | only at `quick` (no evidence) |" in text
    assert "Verdict:" not in text and "**Not run yet**" in text
    quick = results_doc.render(stages_root, evidence=("quick",))  # the judging code on real summaries
    assert "stage 4 held-out success" in quick and "**Verdict: " in quick


def test_a_failing_run_is_reported_and_the_others_go_on(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def plan(base: Any) -> SuitePlan:
        return SuitePlan([RunSpec("3-objects", {"task.objects": ("unicorn",)}, (EvalSpec("final"),)),
                          RunSpec("2-objects", {"task.objects": ("bread", "vase")}, (EvalSpec("final"),))],
                         {"few": "3-objects", "many": "2-objects", "many_objects": ["bread", "vase"]})

    monkeypatch.setitem(SUITES, "objects", Suite("objects", "broken", "none", {"task.instruction": "find the bread"}, plan))
    summary = run_suite("objects", "quick", seeds=1, root=tmp_path, executor=LocalExecutor(1))  # a spawned worker
    assert summary["failed"] == ["3-objects__s1"]
    assert "unknown object(s) 'unicorn'" in summary["runs"]["3-objects__s1"]["error"]
    assert summary["runs"]["2-objects__s1"]["status"] == "finished"
    assert summary["results"]["2-objects"]["episodes"] == 10
    assert "Failed runs:" in (tmp_path / "objects-quick" / "table.md").read_text()


def test_sensitivity_variants_change_what_they_claim_and_not_the_evaluation(tmp_path: Path) -> None:
    summary = run_suite("sensitivity", "quick", seeds=1, root=tmp_path, executor=LocalExecutor(0))
    assert summary["failed"] == []
    base_maxtime = summary["budget"]["eval_maxtime"]
    for panel, entries in summary["groups"]["panels"].items():
        for value, name in entries:
            run = summary["runs"][f"{name}__s1"]
            config = json.loads((Path(run["run_dir"]) / "config.json").read_text())  # what the run trained with
            read_back = {"maxtime": config["task"]["maxtime"], "epsilon": config["exploration"]["epsilon_restart"],
                         "reward scaling": config["reward"]["scaling"]}[panel]
            assert read_back == value, (panel, value, name)
            assert config["exploration"]["epsilon_start"] == 0.9  # stage 1 the same in every variant
            evaluation = json.loads((Path(run["run_dir"]) / "evals" / "final.json").read_text())
            assert evaluation["eval_maxtime"] == base_maxtime  # the evaluation's limit stays fixed
            assert max(r["length"] for r in read_metrics(Path(run["run_dir"]) / "metrics.csv")) <= config["task"]["maxtime"]


def test_the_ray_path_on_a_local_instance(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="ray is not installed")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        summary = run_suite("objects", "quick", seeds=1, root=tmp_path, executor=RayExecutor("auto"))
    finally:
        ray.shutdown()
    assert summary["failed"] == []
    for key, run in summary["runs"].items():
        assert run["trained_now"], key
        assert (Path(run["run_dir"]) / "checkpoints" / "model.pt").is_file()
        assert (Path(run["run_dir"]) / "evals" / "final.json").is_file()


def test_baseline_runs_without_curriculum_get_the_episodes_icl_played(tmp_path: Path) -> None:
    summary = run_suite("baseline", "quick", seeds=1, root=tmp_path, executor=LocalExecutor(0))
    assert summary["failed"] == []
    icl_stages = summary["runs"]["icl__s1"]["totals"]["stages"]
    for k in (2, 3, 4):
        played = sum(stage["episodes"] for stage in icl_stages[:k])  # training and check episodes
        scratch = summary["runs"][f"scratch-stage{k}__s1"]
        config = json.loads((Path(scratch["run_dir"]) / "config.json").read_text())
        budget = config["curriculum"]["stage_episodes"]
        assert not config["curriculum"]["enabled"] and len(scratch["totals"]["stages"]) == 1
        assert played <= budget * k < played + k  # its budget: stage_episodes x stages
        assert scratch["totals"]["episodes"] <= budget * k
        assert summary["results"][f"stage{k}"]["played"]["icl"] == [played]


def test_the_table1_suite_trains_every_table1_instruction_on_its_own_object_in_a_full_kitchen() -> None:
    from icl_instruction_node.core.parser import TABLE_I, parse_instruction
    from icl_policy_node.training.training_run import check_config

    suite = SUITES["table1"]
    for budget in ("quick", "standard"):
        base = suites.base_config(suite, suites.BUDGETS[budget])
        specs = suite.plan(base).specs
        assert [spec.changes["task.instruction"] for spec in specs] == list(TABLE_I)
        for spec in specs:
            config = base.replace(**spec.changes)
            assert config.task.objects == () and config.task.layout == "kitchen"
            assert check_config(config)[1] == parse_instruction(spec.changes["task.instruction"])  # the kitchen has every object


def test_the_peer_trains_sb3_for_our_env_steps_and_is_evaluated_at_equal_wall_time_and_steps(
        tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")
    summary = run_suite("peer", "quick", seeds=1, root=tmp_path, executor=LocalExecutor(0))
    assert summary["failed"] == []
    ours = summary["runs"]["icl__s1"]["totals"]
    peer_dir = Path(summary["runs"]["sb3-dqn__s1"]["run_dir"])
    record = json.loads((peer_dir / "checkpoints" / "peer.json").read_text())
    assert record["target_env_steps"] == ours["env_steps"]  # our run's env steps, checks included
    assert record["our_seconds"] == ours["seconds"] and record["max_seconds"] == suites.BUDGETS["quick"].peer_max_seconds
    # SB3 collects rollouts of train_freq (4) steps, so it may pass the target by up to 3
    assert record["env_steps"] < record["target_env_steps"] + 4 and record["capped"] == (
        record["env_steps"] < record["target_env_steps"])
    assert record["wall_time_env_steps"] <= record["env_steps"]
    assert (peer_dir / "sb3_log" / "progress.csv").read_text().startswith(("rollout", "time", "train"))
    for name in ("equal_wall_time", "equal_env_steps"):
        evaluation = json.loads((peer_dir / "evals" / f"{name}.json").read_text())
        assert evaluation["episodes"] == suites.BUDGETS["quick"].eval_episodes
        assert 0.0 <= evaluation["success_rate"] <= 1.0 and evaluation["mean_length"] > 0
