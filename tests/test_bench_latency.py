"""``bench/bench_latency.py``: bad flags are refused by name; a short run writes every case against
the echo floor and the in-process policy of the same run, and the node's budget."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_latency  # noqa: E402


@pytest.mark.parametrize(("argv", "named"), [
    (["--runs", "0"], "--runs must be >= 1, got 0"),
    (["--frames", "10", "--warmup", "10"], "--frames (10) must exceed --warmup + 1 (11)"),
    (["--checkpoint", "/nonexistent/model.pt"], "checkpoint '/nonexistent/model.pt' does not exist"),
])
def test_bad_flags_exit_2_naming_the_problem(argv: list[str], named: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        bench_latency.main(argv)
    assert exit_info.value.code == 2 and named in capsys.readouterr().err


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(180)
def test_a_short_run_reports_each_case_against_the_echo_of_the_same_run(tmp_path: Path, ros_domain: int) -> None:
    output = tmp_path / "latency.json"
    assert bench_latency.main(["--frames", "25", "--warmup", "5", "--runs", "1", "--output", str(output),
                               "--domain-id", str(ros_domain)]) == 0
    result = json.loads(output.read_text())
    assert [run["run"] for run in result["runs"]] == [1] and result["median_run"] == 1
    for case in ("echo", "dds", "dds_camera"):
        assert result[case]["n"] == 20 and 0 < result[case]["p50_ms"] <= result[case]["p95_ms"]
    for case in ("dds", "dds_camera"):
        assert result[case]["over_echo_p50_ms"] == pytest.approx(result[case]["p50_ms"] - result["echo"]["p50_ms"],
                                                                 abs=1e-3)
    assert result["load_average_1min"] >= 0 and result["in_process"]["n"] == 20
    run = result["runs"][0]
    assert run["in_process"]["n"] == 20, "the in-process baseline is measured in every run"
    assert run["budget_ms"] == pytest.approx(run["in_process"]["p95_ms"] + run["echo"]["p95_ms"]
                                             + bench_latency.NODE_ALLOWANCE_MS, abs=1e-3)
    assert result["within_budget"] == (result["dds"]["p95_ms"] <= result["budget_ms"])
    budget = [row for row in result["headline"] if row["baseline"] == "Policy.act p95 + echo p95"]
    assert budget and budget[0]["baseline_value"] == pytest.approx(result["budget_ms"] - 0.5, abs=1e-3)
    assert result["median_p95_ms"]["dds"] == result["dds"]["p95_ms"] == budget[0]["value"], "one run: its own"
