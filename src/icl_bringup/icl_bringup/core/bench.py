"""``icl bench NAME``: run ``bench/bench_NAME.py`` of the source checkout and show its JSON.

Every ``bench/bench_*.py`` is a benchmark; ``icl bench --list`` names them and ``icl bench all``
(``make bench``) runs each in turn. A benchmark is run as a script from the repository root (found
relative to this package, which is installed editable) and writes ``bench/results/NAME.json``
with :func:`write_result`: the machine, and a ``headline`` of :class:`Figure` rows (each figure
against the baseline measured in the same run); this command prints that file. Arguments after
the name go to the script (``icl bench mcap --frames 50``). After ``all`` (or with ``icl bench
summary``, which runs nothing) the headlines of every result are collected into
``bench/results.json`` and the table of ``docs/benchmarks.md``.

``icl bench check`` (``make bench-check``) is the guard against slowdowns: it re-runs the quick
benchmarks (:data:`QUICK_CHECKS`, about a minute and a half) into a temporary folder, leaving the
committed results as they are, and compares each headline ratio with the committed one in
``bench/results/NAME.json``. Where a ratio got worse by more than the tolerance
(:data:`CHECK_TOLERANCE`, ``--tolerance``) in each of :data:`CHECK_ATTEMPTS` runs it fails and
names the figure. A ratio is a figure over a baseline of the same run, so a machine that is slower
overall moves both; a busy one still moves the ratios, hence the wide default and the second run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

from icl_common.core.atomic_files import write_text_atomically

#: The source checkout: src/icl_bringup/icl_bringup/core/bench.py -> five levels up.
DEFAULT_ROOT = Path(__file__).resolve().parents[4]
PREFIX = "bench_"
#: Where :func:`summarize` writes, relative to the repository root.
SUMMARY_FILE, TABLE_FILE = Path("bench/results.json"), Path("docs/benchmarks.md")
#: The benchmarks ``icl bench check`` re-runs, with the arguments that keep each to seconds (its
#: headline ratios do not depend on how many frames or steps are timed).
QUICK_CHECKS: dict[str, tuple[str, ...]] = {
    "latency": ("--runs", "3", "--frames", "100", "--warmup", "10"),
    "mcap": ("--frames", "100", "--repeats", "3"),
    "env": ("--sizes", "128"),
}
#: How much worse than the committed ratio a re-measured one may be before ``icl bench check``
#: fails: 0.5 = 50 % (p95 latencies over DDS on a shared 2-core machine move by that much).
CHECK_TOLERANCE = 0.5
#: Runs of a benchmark with a figure beyond the tolerance; each figure's best ratio counts, so a
#: busy spell of the machine fails a figure only if it lasts through every run, a slowdown always.
CHECK_ATTEMPTS = 2


@dataclass(frozen=True)
class Figure:
    """One headline figure of a benchmark, against the baseline measured in the same run."""

    figure: str
    value: float
    unit: str
    baseline: str
    baseline_value: float

    @property
    def ratio(self) -> float:
        """``value / baseline_value`` (how many times the baseline)."""
        return round(self.value / self.baseline_value, 3) if self.baseline_value else float("nan")

    @property
    def better(self) -> str:
        """Which way the ratio improves: ``higher`` for a rate (a unit per second), else ``lower``
        (a time)."""
        return better_direction(self.unit)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, with the ratio and which way it improves."""
        return asdict(self) | {"ratio": self.ratio, "better": self.better}


def better_direction(unit: str) -> str:
    """``higher`` for a rate (``steps/s``, ``MB/s``), ``lower`` for anything else (``ms``, ``s``)."""
    return "higher" if unit.endswith("/s") else "lower"


def machine_info() -> dict[str, Any]:
    """What ran the benchmark: platform, Python, CPUs and the 1-minute load average at the end."""
    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "cpu_model": _cpu_model(), "load_average_1min": load_average()}


def _cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor()


def load_average() -> float:
    """The 1-minute load average (other jobs on a shared machine show here)."""
    return round(os.getloadavg()[0], 2)


def write_result(path: Path, result: dict[str, Any], headline: Sequence[Figure]) -> None:
    """Write a benchmark's JSON atomically (temp file, then rename): ``result`` with the machine
    and the headline figures."""
    document = {**result, "machine": machine_info(), "headline": [figure.to_dict() for figure in headline]}
    write_text_atomically(path, json.dumps(document, indent=2) + "\n")


def summarize(root: Path) -> dict[str, Any]:
    """Collect the headline of every ``bench/results/NAME.json`` under ``root`` into
    ``bench/results.json`` and the table of ``docs/benchmarks.md``; returns the collection. A
    result without a headline (written before headlines existed) is listed as such."""
    collected: dict[str, Any] = {}
    for name in available_benchmarks(root):
        path = result_path(root, name)
        if not path.exists():
            collected[name] = {"missing": f"{path.relative_to(root)} not written yet: icl bench {name}"}
            continue
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            collected[name] = {"missing": f"{path.relative_to(root)} is not JSON ({error})"}
            continue
        if not isinstance(data, dict) or not isinstance(data.get("headline"), list):
            collected[name] = {"missing": f"{path.relative_to(root)} has no headline: rerun icl bench {name}"}
            continue
        collected[name] = {"headline": data["headline"], "machine": data.get("machine", {})}
    write_text_atomically(root / SUMMARY_FILE, json.dumps(collected, indent=2) + "\n")
    write_text_atomically(root / TABLE_FILE, _table(collected))
    return collected


def _table(collected: dict[str, Any]) -> str:
    lines = ["# Benchmarks", "",
             "Generated by `make bench` (`icl bench all`; `icl bench summary` rebuilds it from the results",
             "without running anything) from `bench/results/*.json`; every figure against a baseline",
             "measured in the same run. Method and caveats per benchmark: [bench/README.md](../bench/README.md).", "",
             "`make bench-check` (`icl bench check`, about 1.5 min) re-runs the quick ones (latency, mcap, env at",
             f"128²) and fails, naming the figure, where a ratio is more than {CHECK_TOLERANCE:.0%} worse than here;",
             "run it before every stop. The load column is the 1-minute load average on the machine's CPUs.", "",
             "| benchmark | figure | value | baseline (same run) | baseline value | ratio | machine |",
             "|---|---|---|---|---|---|---|"]
    for name, entry in collected.items():
        if "missing" in entry:
            lines.append(f"| {name} | – | {entry['missing']} | | | | |")
            continue
        machine = entry["machine"]
        where = f"{machine.get('cpus', '?')} CPUs, load {machine.get('load_average_1min', '?')}"
        for row in entry["headline"]:
            lines.append(f"| {name} | {row['figure']} | {row['value']:g} {row['unit']} | {row['baseline']} | "
                         f"{row['baseline_value']:g} {row['unit']} | {row['ratio']:g} | {where} |")
    return "\n".join(lines) + "\n"


def available_benchmarks(root: Path) -> dict[str, Path]:
    """Benchmark name -> script, for every ``bench/bench_*.py`` under ``root``."""
    return {path.stem[len(PREFIX):]: path for path in sorted((root / "bench").glob(f"{PREFIX}*.py"))}


def result_path(root: Path, name: str) -> Path:
    """Where benchmark ``name`` writes its JSON."""
    return root / "bench" / "results" / f"{name}.json"


def run_benchmark(root: Path, name: str, script: Path, extra_args: Sequence[str], result: Path | None = None,
                  quiet: bool = False) -> dict:
    """Run one benchmark script from ``root``; return the JSON it wrote (to ``result``, by default
    :func:`result_path`). ``quiet``: without the script's standard output.

    Raises RuntimeError, naming the benchmark, if the script fails, writes no new result or
    writes one that is not JSON.
    """
    result = result_path(root, name) if result is None else result
    before = result.stat().st_mtime_ns if result.exists() else None
    completed = subprocess.run([sys.executable, str(script), *extra_args], cwd=root,
                               stdout=subprocess.DEVNULL if quiet else None)
    if completed.returncode != 0:
        raise RuntimeError(f"benchmark {name!r} exited with status {completed.returncode}")
    if not result.exists() or result.stat().st_mtime_ns == before:
        raise RuntimeError(f"benchmark {name!r} did not write {result}")
    try:
        return json.loads(result.read_text())
    except json.JSONDecodeError as error:
        raise RuntimeError(f"benchmark {name!r} wrote {result}, which is not JSON ({error})") from error


@dataclass(frozen=True)
class CheckRow:
    """One headline ratio of ``icl bench check``: the committed one against the one just measured."""

    benchmark: str
    figure: str  # "figure / baseline"
    committed: float
    measured: float | None  # None: the re-run has no such figure
    better: str
    tolerance: float

    @property
    def change(self) -> float:
        """How much worse the ratio got, as a fraction of the committed one (negative: better)."""
        if self.measured is None or not self.committed:
            return math.inf
        worse = self.committed - self.measured if self.better == "higher" else self.measured - self.committed
        return worse / self.committed

    @property
    def ok(self) -> bool:
        """Whether the ratio is no more than ``tolerance`` worse than the committed one (a figure
        the quick run does not measure, e.g. another image size, is not checked)."""
        return self.measured is None or self.change <= self.tolerance

    def better_of(self, other: "CheckRow") -> "CheckRow":
        """This row or ``other`` (the same figure measured again), whichever ratio is better."""
        return other if self.measured is None or other.change < self.change else self

    def line(self) -> str:
        """One line for the terminal."""
        if self.measured is None:
            return f"skip  {self.benchmark}: {self.figure}: not measured by the quick run"
        change = f"{abs(self.change):.0%} {'worse' if self.change > 0 else 'better'}"
        return (f"{'ok   ' if self.ok else 'WORSE'} {self.benchmark}: {self.figure}: ratio {self.committed:g} "
                f"committed, now {self.measured:g}, {change} ({self.better} is better)")


def headline_ratios(document: Any) -> dict[str, tuple[float, str]]:
    """``"figure / baseline" -> (ratio, better)`` of a result's headline (a figure may appear
    against several baselines)."""
    rows = document.get("headline") if isinstance(document, dict) else None
    if not isinstance(rows, list):
        return {}
    return {f"{row['figure']} / {row['baseline']}": (float(row["ratio"]), row.get("better") or
                                                     better_direction(row.get("unit", "")))
            for row in rows if isinstance(row, dict) and {"figure", "baseline", "ratio"} <= row.keys()}


def compare_headlines(name: str, committed: Any, measured: Any, tolerance: float = CHECK_TOLERANCE) -> list[CheckRow]:
    """One :class:`CheckRow` per committed headline ratio of benchmark ``name``."""
    now = headline_ratios(measured)
    return [CheckRow(name, key, ratio, now.get(key, (None,))[0], better, tolerance)
            for key, (ratio, better) in headline_ratios(committed).items()]


def check(root: Path, names: Sequence[str], tolerance: float = CHECK_TOLERANCE,
          attempts: int = CHECK_ATTEMPTS) -> list[CheckRow]:
    """Re-run the benchmarks ``names`` (those of :data:`QUICK_CHECKS` with its arguments) into a
    temporary folder and compare them with the committed results under ``root``; one with a
    figure beyond ``tolerance`` runs again, up to ``attempts`` runs, and each figure keeps its best
    ratio. A benchmark that fails to run, or has no committed result, raises RuntimeError naming it."""
    rows: list[CheckRow] = []
    scripts = available_benchmarks(root)
    with tempfile.TemporaryDirectory(prefix="icl-bench-check-") as folder:
        for name in names:
            committed_path = result_path(root, name)
            if name not in scripts or not committed_path.exists():
                raise RuntimeError(f"benchmark {name!r} has no script or no committed {committed_path}")
            committed = json.loads(committed_path.read_text())
            # a copy of the script writes its result next to itself, in the temporary folder
            copy = Path(folder) / "bench" / scripts[name].name
            copy.parent.joinpath("results").mkdir(parents=True, exist_ok=True)
            shutil.copy(scripts[name], copy)
            best: list[CheckRow] = []
            for _ in range(max(1, attempts)):
                measured = run_benchmark(root, name, copy, QUICK_CHECKS.get(name, ()),
                                         result=copy.parent / "results" / f"{name}.json", quiet=True)
                again = compare_headlines(name, committed, measured, tolerance)
                best = [old.better_of(new) for old, new in zip(best, again)] if best else again
                if all(row.ok for row in best):
                    break
            rows += best
    return rows


def _check_main(root: Path, argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="icl bench check", description="re-run the quick benchmarks and compare "
                                     "each headline ratio with the committed one")
    parser.add_argument("--only", nargs="+", metavar="NAME", default=list(QUICK_CHECKS),
                        help=f"the benchmarks to check (default: the quick ones, {' '.join(QUICK_CHECKS)}; "
                             "another runs with its own default arguments)")
    parser.add_argument("--attempts", type=int, default=CHECK_ATTEMPTS,
                        help=f"runs of a benchmark with a figure beyond the tolerance; each figure's best counts "
                             f"(default {CHECK_ATTEMPTS})")
    parser.add_argument("--tolerance", type=float, default=CHECK_TOLERANCE,
                        help=f"how much worse a ratio may get, as a fraction (default {CHECK_TOLERANCE}: "
                             f"{CHECK_TOLERANCE * 100:g} %%)")
    args = parser.parse_args(list(argv))
    if not 0 <= args.tolerance < 100 or math.isnan(args.tolerance):
        parser.error(f"--tolerance must be a fraction in [0, 100), got {args.tolerance}")
    if not 1 <= args.attempts <= 10:
        parser.error(f"--attempts must be in 1..10, got {args.attempts}")
    load = load_average()
    if load > (os.cpu_count() or 1):
        print(f"icl bench check: the load average ({load}) is above the CPU count ({os.cpu_count()}); figures "
              "measured on a busy machine can fail on noise", file=sys.stderr)
    try:
        rows = check(root, args.only, args.tolerance, args.attempts)
    except RuntimeError as error:
        print(f"icl bench check: {error}", file=sys.stderr)
        return 1
    print("\n".join(row.line() for row in rows))
    worse = [row for row in rows if not row.ok]
    if worse:
        print(f"icl bench check: {len(worse)} ratio(s) got worse by more than {args.tolerance:.0%}: "
              + "; ".join(f"{row.benchmark}: {row.figure}" for row in worse), file=sys.stderr)
        return 1
    checked = sum(row.measured is not None for row in rows)
    print(f"icl bench check: {checked} ratios within {args.tolerance:.0%} of the committed ones")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the named benchmark (or ``all``), check them (``check``), or list them with ``--list``."""
    parser = argparse.ArgumentParser(prog="icl bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", nargs="?", help="benchmark name (bench/bench_NAME.py), 'all', 'summary' "
                                                "(collect the results into bench/results.json and docs/benchmarks.md) "
                                                "or 'check' (re-run the quick ones against the committed results; "
                                                "icl bench check --help)")
    parser.add_argument("script_args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark script")
    parser.add_argument("--list", action="store_true", help="list the available benchmarks")
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help=f"repository root (default {DEFAULT_ROOT})")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    benchmarks = available_benchmarks(args.root)
    if not benchmarks:
        print(f"icl bench: no bench/{PREFIX}*.py under {args.root}; run it from a source checkout or pass --root",
              file=sys.stderr)
        return 2
    if args.list or args.name is None:
        print("\n".join(benchmarks))
        return 0
    if args.name == "check":
        return _check_main(args.root, args.script_args)
    if args.name == "summary":
        print(json.dumps(summarize(args.root), indent=2))
        return 0
    if args.name != "all" and args.name not in benchmarks:
        print(f"icl bench: unknown benchmark {args.name!r}; available: {', '.join(benchmarks)}, all, summary, check",
              file=sys.stderr)
        return 2
    chosen = benchmarks if args.name == "all" else {args.name: benchmarks[args.name]}
    failures = 0
    for name, script in chosen.items():
        try:
            results = run_benchmark(args.root, name, script, args.script_args)
        except RuntimeError as error:
            print(f"icl bench: {error}", file=sys.stderr)
            failures += 1
            continue
        print(json.dumps({name: results}, indent=2))
    if args.name == "all":
        summarize(args.root)
        print(f"headlines collected in {args.root / SUMMARY_FILE} and {args.root / TABLE_FILE}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
