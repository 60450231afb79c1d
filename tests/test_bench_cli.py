"""``icl bench``: listing, unknown names, failing or silent benchmarks, on a fake checkout."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from icl_bringup.core import bench

WRITES_JSON = '''import json, sys
from pathlib import Path
Path("bench/results").mkdir(parents=True, exist_ok=True)
Path("bench/results/{name}.json").write_text(json.dumps({{"args": sys.argv[1:]}}))
'''


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    """A repository root with benchmarks ``good`` (writes its JSON), ``crash``, ``silent`` and ``garbled``."""
    (tmp_path / "bench").mkdir()
    (tmp_path / "bench" / "bench_good.py").write_text(WRITES_JSON.format(name="good"))
    (tmp_path / "bench" / "bench_crash.py").write_text("raise SystemExit(7)\n")
    (tmp_path / "bench" / "bench_silent.py").write_text("pass\n")
    (tmp_path / "bench" / "bench_garbled.py").write_text(
        "from pathlib import Path\nPath('bench/results').mkdir(parents=True, exist_ok=True)\n"
        "Path('bench/results/garbled.json').write_text('{not json')\n")
    (tmp_path / "bench" / "helper.py").write_text("")  # not a benchmark: no bench_ prefix
    return tmp_path


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = bench.main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


@pytest.mark.parametrize("argv", [["--list"], []])
def test_list_names_every_bench_script(checkout: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    assert run(capsys, *argv, "--root", str(checkout)) == (0, "crash\ngarbled\ngood\nsilent\n", "")


def test_the_repository_benchmarks_are_listed(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run(capsys, "--list")
    assert status == 0
    assert out.split() == sorted(path.stem[len("bench_"):] for path in (bench.DEFAULT_ROOT / "bench").glob("bench_*.py"))


def test_a_benchmark_runs_from_the_root_with_its_arguments(checkout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = run(capsys, "--root", str(checkout), "good", "--frames", "5")
    assert (status, err) == (0, "")
    assert json.loads(out) == {"good": {"args": ["--frames", "5"]}}


@pytest.mark.parametrize("name", ["nope", "GOOD", "bench_good", "good.py"])
def test_an_unknown_benchmark_exits_2_naming_it_and_the_choices(checkout: Path, capsys: pytest.CaptureFixture[str],
                                                               name: str) -> None:
    status, out, err = run(capsys, "--root", str(checkout), name)
    assert (status, out) == (2, "")
    assert err == f"icl bench: unknown benchmark {name!r}; available: crash, garbled, good, silent, all, summary, check\n"


def test_a_root_without_benchmarks_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = run(capsys, "--root", str(tmp_path / "elsewhere"), "--list")
    assert (status, out) == (2, "")
    assert "no bench/bench_*.py under" in err and "elsewhere" in err


@pytest.mark.parametrize(("name", "reason"), [
    ("crash", "benchmark 'crash' exited with status 7"),
    ("silent", "benchmark 'silent' did not write"),
    ("garbled", "benchmark 'garbled' wrote"),
])
def test_a_failing_benchmark_exits_1_with_the_reason(checkout: Path, capsys: pytest.CaptureFixture[str],
                                                     name: str, reason: str) -> None:
    status, out, err = run(capsys, "--root", str(checkout), name)
    assert (status, out) == (1, "")
    assert err.startswith(f"icl bench: {reason}")
    assert name != "garbled" or "garbled.json, which is not JSON" in err


def test_all_runs_every_benchmark_and_reports_each_failure(checkout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = run(capsys, "--root", str(checkout), "all")
    assert status == 1
    results, collected = out.rstrip("\n").rsplit("\n", 1)  # the JSON, then where the headlines went
    assert json.loads(results) == {"good": {"args": []}}
    assert collected.startswith("headlines collected in") and (checkout / "bench" / "results.json").is_file()
    assert [line.split("'")[1] for line in err.splitlines()] == ["crash", "garbled", "silent"]


def test_a_stale_result_does_not_count_as_written(checkout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (checkout / "bench" / "results").mkdir()
    (checkout / "bench" / "results" / "silent.json").write_text('{"old": true}')
    status, out, err = run(capsys, "--root", str(checkout), "silent")
    assert (status, out) == (1, "") and "did not write" in err


def test_write_result_adds_the_machine_and_headline_and_summary_collects_every_benchmark(
        checkout: Path, capsys: pytest.CaptureFixture[str]) -> None:
    results = checkout / "bench" / "results"
    bench.write_result(results / "good.json", {"benchmark": "good"},
                       [bench.Figure("frames/s", 300.0, "frames/s", "the old way", 100.0)])
    written = json.loads((results / "good.json").read_text())
    assert written["headline"] == [{"figure": "frames/s", "value": 300.0, "unit": "frames/s",
                                    "baseline": "the old way", "baseline_value": 100.0, "ratio": 3.0,
                                    "better": "higher"}]
    assert {"platform", "python", "cpus", "load_average_1min"} <= set(written["machine"])
    assert not [path for path in results.iterdir() if path.name.endswith(".tmp")], "a temporary file was left"
    (results / "garbled.json").write_text("{not json")
    (results / "silent.json").write_text('{"old": "no headline"}')
    status, out, err = run(capsys, "--root", str(checkout), "summary")
    assert (status, err) == (0, "")
    collected = json.loads((checkout / "bench" / "results.json").read_text())
    assert json.loads(out) == collected
    assert collected["good"]["headline"][0]["ratio"] == 3.0
    assert "not written yet: icl bench crash" in collected["crash"]["missing"]
    assert "is not JSON" in collected["garbled"]["missing"]
    assert "has no headline: rerun icl bench silent" in collected["silent"]["missing"]
    table = (checkout / "docs" / "benchmarks.md").read_text().splitlines()
    assert "| good | frames/s | 300 frames/s | the old way | 100 frames/s | 3 |" in "\n".join(table)
    assert sum(line.startswith("|") for line in table) == 2 + 4  # header, rule, one row per benchmark


def test_the_repository_results_all_carry_a_headline() -> None:
    """Every committed ``bench/results/NAME.json`` of a benchmark was written with its headline
    (``make bench``), so ``docs/benchmarks.md`` shows each against its baseline."""
    for name in bench.available_benchmarks(bench.DEFAULT_ROOT):
        data = json.loads(bench.result_path(bench.DEFAULT_ROOT, name).read_text())
        assert data["headline"] and all(row["baseline_value"] > 0 for row in data["headline"]), name
