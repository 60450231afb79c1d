"""``icl experiments`` without training: bad input, the suites' definitions, the statistics, the
verdict rules, the version rule and the dependency rule of the runner."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction
from icl_policy_node.experiments import cli as experiments
from icl_policy_node.training import stats
from icl_policy_node.experiments.runner import (LocalExecutor, RunSpec, EvalSpec, SuiteError, execute,
                                                   suite_folder)
from icl_policy_node.experiments.suites import BUDGETS, PARAPHRASES, SUITES, base_config, check_request


@pytest.mark.parametrize(("argv", "message"), [
    (["run", "figure11", "--budget", "quick"], "unknown suite(s) 'figure11'; choose from: stages, baseline"),
    (["run", "stages", "--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["run", "stages", "--budget", "huge"], "unknown budget 'huge'; choose from: quick, standard, paper"),
    (["run", "stages", "--workers", "-1", "--budget", "quick"], "--workers must be >= 0, got -1"),
    (["run", "stages", "--ray", "nonsense", "--budget", "quick"], "is not HOST:PORT"),
])
def test_bad_input_is_one_clear_line_and_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path) -> None:
    assert experiments.main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())  # nothing was started


def test_an_unreachable_ray_address_fails_within_seconds(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="ray is not installed")
    started = time.perf_counter()
    assert experiments.main(["run", "stages", "--budget", "quick", "--ray", "127.0.0.1:9", "--out", str(tmp_path)]) == 2
    assert time.perf_counter() - started < 10
    assert "cannot reach the Ray cluster at '127.0.0.1:9'" in capsys.readouterr().err


def test_every_suite_defines_valid_runs_at_every_budget() -> None:
    for suite in SUITES.values():
        for budget in BUDGETS.values():
            base = base_config(suite, budget)
            plan = suite.plan(base)
            names = [spec.name for spec in plan.specs]
            assert len(set(names)) == len(names), suite.name
            for spec in plan.specs:
                if spec.kind == "icl":
                    parse_instruction(base.replace(**spec.changes).task.instruction)
                assert spec.depends_on in (None, *names)


def test_budgets_are_what_they_claim() -> None:
    assert base_config(SUITES["stages"], BUDGETS["standard"]).curriculum.stage_episodes == 3_000
    assert base_config(SUITES["stages"], BUDGETS["paper"]).curriculum.stage_episodes == 12_000
    assert BUDGETS["standard"].eval_episodes >= 200 and BUDGETS["paper"].eval_episodes >= 200
    assert base_config(SUITES["stages"], BUDGETS["quick"]).task.layout == "tiny"


def test_sensitivity_varies_one_thing_per_panel_and_shares_the_base_run() -> None:
    suite = SUITES["sensitivity"]
    base = base_config(suite, BUDGETS["standard"])
    plan = suite.plan(base)
    panels = plan.groups["panels"]
    assert [v for v, _ in panels["epsilon"]] == [0.9, 0.75, 0.5]
    assert [v for v, _ in panels["maxtime"]] == [100, 200, 400]
    # the paper's defaults (maxtime 200, stage-2 epsilon 0.5, incremental) are one run
    assert panels["maxtime"][1][1] == panels["epsilon"][2][1] == panels["reward scaling"][0][1]
    assert len(plan.specs) == 7
    for spec in plan.specs:
        config = base.replace(**spec.changes)
        assert config.exploration.epsilon_start == base.exploration.epsilon_start  # stage 1 is the same in every variant
        changed = {k for k, v in config.fields().items() if v != base.fields()[k]}
        assert len(changed) <= 1, (spec.name, changed)
    epsilon = {spec.name: base.replace(**spec.changes).exploration.epsilon_restart for spec in plan.specs}
    assert epsilon["epsilon-0.9"] == 0.9 and epsilon["epsilon-0.75"] == 0.75


def test_baseline_compares_stages_2_3_and_4_on_the_episodes_icl_played() -> None:
    plan = SUITES["baseline"].plan(base_config(SUITES["baseline"], BUDGETS["standard"]))
    scratch = {spec.name: spec for spec in plan.specs if spec.depends_on == "icl"}
    assert sorted(scratch) == ["scratch-stage2", "scratch-stage3", "scratch-stage4"]
    totals = {"stages": [{"episodes": 700}, {"episodes": 1_001}, {"episodes": 3_000}, {"episodes": 400}]}
    # no curriculum over k stages plays stage_episodes * k episodes: 1701 -> 851 per stage (1702)
    assert scratch["scratch-stage2"].derive(totals) == {"curriculum.stage_episodes": 851}
    assert scratch["scratch-stage4"].derive(totals) == {"curriculum.stage_episodes": 1_276}
    assert scratch["scratch-stage3"].changes == {"task.instruction": PAPER_PLAN.stages[2], "curriculum.enabled": False}


def test_the_paraphrases_are_unseen_texts_of_the_trained_plan() -> None:
    trained = {PAPER_PLAN.retarget(name) for name in ("bowl", "bread", "vase")}
    for text in PARAPHRASES:
        assert text not in PAPER_PLAN.stages
        assert parse_instruction(text) in trained


def test_wilson_interval_matches_the_textbook_values() -> None:
    low, high = stats.wilson_interval(8, 10)
    assert (round(low, 3), round(high, 3)) == (0.490, 0.943)
    assert stats.wilson_interval(0, 200)[0] == 0.0 and stats.wilson_interval(0, 200)[1] < 0.02
    assert stats.wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="successes must be in 0..10"):
        stats.wilson_interval(11, 10)


def test_verdict_rules() -> None:
    def result(rate: float, n: int, per_seed: list[float]) -> dict[str, Any]:
        return {"rate": rate, "ci": list(stats.wilson_interval(round(rate * n), n)), "per_seed": per_seed}

    high, low = result(0.9, 600, [0.9, 0.88, 0.92]), result(0.5, 600, [0.5, 0.45, 0.55])
    assert stats.compare_verdict(high, low) == stats.HOLDS
    assert stats.compare_verdict(low, high) == stats.DOES_NOT_HOLD
    assert stats.compare_verdict(result(0.55, 60, [0.6, 0.5, 0.55]), result(0.5, 60, [0.5] * 3)) == stats.INCONCLUSIVE
    disagreeing = result(0.9, 600, [0.99, 0.99, 0.72])
    assert stats.compare_verdict(disagreeing, result(0.8, 600, [0.8, 0.8, 0.8])) == stats.INCONCLUSIVE
    assert stats.threshold_verdict(high, 0.8) == stats.HOLDS
    assert stats.threshold_verdict(low, 0.8) == stats.DOES_NOT_HOLD
    assert stats.threshold_verdict(result(0.8, 60, [0.8]), 0.8) == stats.INCONCLUSIVE
    assert stats.speed_verdict([300, 400], [500, 900]) == stats.HOLDS
    assert stats.speed_verdict([600, 900], [500, 900]) == stats.DOES_NOT_HOLD
    assert stats.speed_verdict([300, 900], [500, 900]) == stats.INCONCLUSIVE


def test_seed_band_averages_where_seeds_reach() -> None:
    import numpy as np

    grid, mean, low, high, count = stats.seed_band([(np.array([0, 10]), np.array([0.0, 1.0])),
                                                    (np.array([0, 5]), np.array([0.0, 0.0]))], points=11)
    assert count[0] == 2 and count[-1] == 1
    assert mean[-1] == pytest.approx(1.0) and mean[5] == pytest.approx(0.25)
    assert low[5] == 0.0 and high[5] == pytest.approx(0.5)


def test_results_of_another_code_version_are_kept_apart(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert suite_folder(tmp_path, "stages", "standard", "v2") == tmp_path / "stages"
    (tmp_path / "stages").mkdir()
    (tmp_path / "stages" / "suite.json").write_text(json.dumps({"code_version": "v1"}))
    assert suite_folder(tmp_path, "stages", "standard", "v1") == tmp_path / "stages"
    assert suite_folder(tmp_path, "stages", "standard", "v2") == tmp_path / "stages@v2"
    assert "holds results of code version v1, this code is v2" in capsys.readouterr().err
    assert suite_folder(tmp_path, "stages", "quick", "v2") == tmp_path / "stages-quick"


class _Scripted(LocalExecutor):
    """Fails the tasks whose run folder names a failing run; records what it was asked to run."""

    def __init__(self, failing: str) -> None:
        super().__init__(0)
        self.failing, self.ran = failing, []

    def run(self, tasks: list[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        for index, task in enumerate(tasks):
            self.ran.append(Path(task["run_dir"]).name)
            failed = self.failing in task["run_dir"]
            yield index, {"status": "failed" if failed else "finished", "trained": True, "evaluated": 0,
                          "error": "boom" if failed else "", "seconds": 0.0}


def test_a_failed_run_fails_its_dependants_and_nothing_else(tmp_path: Path) -> None:
    specs = [RunSpec("a", {}, (EvalSpec("final"),)), RunSpec("b", {}, (EvalSpec("final"),), depends_on="a",
                                                             derive=lambda totals: {}),
             RunSpec("c", {}, (EvalSpec("final"),))]

    def make_task(spec: RunSpec, seed: int, derived: dict[str, Any]) -> dict[str, Any]:
        return {"kind": "icl", "run_dir": str(tmp_path / f"{spec.name}__s{seed}"), "config": {},
                "evaluations": [{"name": "final"}]}

    executor = _Scripted("a__s1")
    outcomes = execute(specs, [1, 2], make_task, executor, lambda run_dir: {}, tmp_path, "v")
    assert outcomes["a__s1"].status == "failed" and outcomes["b__s1"].status == "failed"
    assert outcomes["b__s1"].error == "depends on a__s1, which failed"
    assert {k for k, o in outcomes.items() if o.status == "finished"} == {"c__s1", "a__s2", "c__s2", "b__s2"}
    assert "b__s1" not in executor.ran


def test_check_request_accepts_a_good_request() -> None:
    check_request(["stages", "peer"], 1, "quick")
    with pytest.raises(SuiteError, match="unknown suite"):
        check_request(["stages", "nope"], 1, "quick")


def test_the_code_version_is_a_stable_stamp_of_the_sources() -> None:
    from icl_policy_node.experiments.runner import code_version

    version = code_version()
    assert len(version) == 12 and int(version, 16) >= 0
    assert code_version() == version
