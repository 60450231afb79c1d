"""``icl bench check``: the quick benchmarks against the committed headline ratios. A delay planted
in the measured path makes it fail naming the figure; an unchanged run passes."""
from __future__ import annotations

import json
import math
import os
import textwrap
from pathlib import Path

import pytest

from icl_bringup.core import bench

#: A benchmark of sleeps: the figure is a call that sleeps 20 ms (plus ``SPIN_DELAY_MS``, the
#: planted slowdown), the baseline the same call without the planted part.
SLEEPS = textwrap.dedent('''\
    import os, statistics, sys, time
    from pathlib import Path
    from icl_bringup.core.bench import Figure, write_result

    def timed(extra: float) -> float:
        times = []
        for _ in range(5):
            start = time.perf_counter()
            time.sleep(0.02 + extra)
            times.append(time.perf_counter() - start)
        return statistics.median(times) * 1e3

    delay = float(os.environ.get("SPIN_DELAY_MS", "0")) / 1e3
    if os.environ.get("SLEEPS_RUNS"):  # counts the runs
        with open(os.environ["SLEEPS_RUNS"], "a") as runs:
            runs.write("run\\n")
    figure, baseline = timed(delay), timed(0.0)
    write_result(Path(__file__).resolve().parent / "results" / "sleeps.json", {"benchmark": "sleeps"},
                 [Figure("a 20 ms call", figure, "ms", "the same call, unchanged", baseline),
                  Figure("calls/s", 1e3 / figure, "calls/s", "the same call, unchanged", 1e3 / baseline)])
    ''')


@pytest.fixture
def checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A root with the ``sleeps`` benchmark and its committed result (run once, unchanged)."""
    monkeypatch.delenv("SPIN_DELAY_MS", raising=False)
    (tmp_path / "bench" / "results").mkdir(parents=True)
    (tmp_path / "bench" / "bench_sleeps.py").write_text(SLEEPS)
    bench.run_benchmark(tmp_path, "sleeps", tmp_path / "bench" / "bench_sleeps.py", [], quiet=True)
    return tmp_path


def check(capsys: pytest.CaptureFixture[str], root: Path, *argv: str) -> tuple[int, str, str]:
    status = bench.main(["--root", str(root), "check", "--only", "sleeps", *argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_an_unchanged_benchmark_passes_and_leaves_the_committed_result_alone(
        checkout: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    committed = (checkout / "bench" / "results" / "sleeps.json").read_text()
    monkeypatch.setenv("SLEEPS_RUNS", str(checkout / "runs.txt"))
    status, out, err = check(capsys, checkout)
    assert status == 0, out + err
    assert (checkout / "runs.txt").read_text() == "run\n", "a pass needs one run"
    assert out.count("\nok    sleeps: ") + out.startswith("ok    sleeps: ") == 2
    assert out.endswith("icl bench check: 2 ratios within 50% of the committed ones\n")
    assert (checkout / "bench" / "results" / "sleeps.json").read_text() == committed


def test_a_planted_delay_fails_the_check_naming_the_figures(checkout: Path, capsys: pytest.CaptureFixture[str],
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SPIN_DELAY_MS", "40")  # the call takes 3x as long
    monkeypatch.setenv("SLEEPS_RUNS", str(checkout / "runs.txt"))
    status, out, err = check(capsys, checkout)
    assert status == 1
    assert (checkout / "runs.txt").read_text() == "run\n" * bench.CHECK_ATTEMPTS, "a failure is measured again"
    assert "WORSE sleeps: a 20 ms call / the same call, unchanged: ratio " in out and "worse (lower is better)" in out
    assert "WORSE sleeps: calls/s / the same call, unchanged" in out and "(higher is better)" in out
    assert ("icl bench check: 2 ratio(s) got worse by more than 50%: sleeps: a 20 ms call / the same call, "
            "unchanged; sleeps: calls/s / the same call, unchanged\n") in err
    status, out, err = check(capsys, checkout, "--tolerance", "5")
    assert status == 0, "a tolerance of 500 % lets it pass"


@pytest.mark.parametrize(("argv", "named"), [
    (["--tolerance", "nan"], "--tolerance must be a fraction in [0, 100), got nan"),
    (["--tolerance", "-0.1"], "--tolerance must be a fraction in [0, 100), got -0.1"),
    (["--tolerance", "x"], "argument --tolerance: invalid float value: 'x'"),
    (["--attempts", "0"], "--attempts must be in 1..10, got 0"),
])
def test_bad_flags_exit_2_naming_the_problem(checkout: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
                                             named: str) -> None:
    with pytest.raises(SystemExit) as exit_info:
        check(capsys, checkout, *argv)
    assert exit_info.value.code == 2 and named in capsys.readouterr().err


def test_a_benchmark_without_a_committed_result_is_named(checkout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (checkout / "bench" / "results" / "sleeps.json").unlink()
    status, out, err = check(capsys, checkout)
    assert status == 1 and "benchmark 'sleeps' has no script or no committed" in err
    status = bench.main(["--root", str(checkout), "check", "--only", "nope"])
    assert status == 1 and "benchmark 'nope' has no script" in capsys.readouterr().err


def test_worse_means_lower_for_a_rate_and_higher_for_a_time() -> None:
    def row(unit: str, value: float) -> dict:
        return {"headline": [{"figure": "f", "baseline": "b", "ratio": value, "unit": unit}]}

    def change(unit: str, committed: float, measured: float) -> float:
        [compared] = bench.compare_headlines("x", row(unit, committed), row(unit, measured), 0.5)
        return compared.change

    assert change("ms", 2.0, 3.0) == pytest.approx(0.5) and change("ms", 2.0, 1.0) == pytest.approx(-0.5)
    assert change("steps/s", 100.0, 40.0) == pytest.approx(0.6) and change("MB/s", 1.0, 2.0) == pytest.approx(-1.0)
    [missing] = bench.compare_headlines("x", row("ms", 2.0), {"headline": []})
    assert missing.ok and missing.change == math.inf and "not measured by the quick run" in missing.line()
    assert bench.Figure("f", 1.0, "ms", "b", 1.0).to_dict()["better"] == "lower"


SLOW_NODE = textwrap.dedent('''\
    """Planted by test_bench_check: every policy node sends its commands ICL_TEST_SEND_DELAY_S late."""
    import importlib.abc, importlib.util, os, sys, time

    class _SlowSend(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name != "icl_policy_node.ros.policy_node":
                return None
            sys.meta_path.remove(self)
            spec = importlib.util.find_spec(name)
            run = spec.loader.exec_module

            def exec_module(module):
                run(module)
                send, delay = module.PolicyNode._send, float(os.environ["ICL_TEST_SEND_DELAY_S"])

                def slow_send(node, command):
                    time.sleep(delay)
                    send(node, command)
                module.PolicyNode._send = slow_send
            spec.loader.exec_module = exec_module
            return spec

    sys.meta_path.insert(0, _SlowSend())
    ''')


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(400)
def test_a_delay_planted_in_the_policy_node_fails_the_latency_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """The real latency benchmark, shortened, with each command of the policy node sent 50 ms late
    (a ``sitecustomize`` on PYTHONPATH wraps ``PolicyNode._send`` in every process it starts)."""
    (tmp_path / "sitecustomize.py").write_text(SLOW_NODE)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), *filter(None, [os.environ.get("PYTHONPATH")])]))
    monkeypatch.setenv("ICL_TEST_SEND_DELAY_S", "0.05")
    monkeypatch.setitem(bench.QUICK_CHECKS, "latency", ("--runs", "1", "--frames", "50", "--warmup", "10"))
    rows = bench.check(bench.DEFAULT_ROOT, ["latency"])
    worse = {row.figure for row in rows if not row.ok}
    lines = [row.line() for row in rows]
    assert "frame -> command over DDS, sim mode, p95 / Policy.act in one process, p95" in worse, lines
    assert "frame -> command over DDS, camera mode, p95 / bare rclpy Image -> Twist echo, p95" in worse, lines
    committed = json.loads(bench.result_path(bench.DEFAULT_ROOT, "latency").read_text())
    assert all(row.committed == bench.headline_ratios(committed)[row.figure][0] for row in rows)
