"""``icl bench NAME``: run ``bench/bench_NAME.py`` of the source checkout and show its JSON.

Every ``bench/bench_*.py`` is a benchmark; ``icl bench --list`` names them and ``icl bench all``
runs each in turn. A benchmark is run as a script from the repository root (found relative to
this package, which is installed editable) and writes ``bench/results/NAME.json``; this command
prints that file. Arguments after the name go to the script (``icl bench mcap --frames 50``).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Sequence

#: The source checkout: src/icl_bringup/icl_bringup/core/bench.py -> five levels up.
DEFAULT_ROOT = Path(__file__).resolve().parents[4]
PREFIX = "bench_"


def available_benchmarks(root: Path) -> dict[str, Path]:
    """Benchmark name -> script, for every ``bench/bench_*.py`` under ``root``."""
    return {path.stem[len(PREFIX):]: path for path in sorted((root / "bench").glob(f"{PREFIX}*.py"))}


def result_path(root: Path, name: str) -> Path:
    """Where benchmark ``name`` writes its JSON."""
    return root / "bench" / "results" / f"{name}.json"


def run_benchmark(root: Path, name: str, script: Path, extra_args: Sequence[str]) -> dict:
    """Run one benchmark script from ``root``; return the JSON it wrote.

    Raises RuntimeError, naming the benchmark, if the script fails, writes no new result or
    writes one that is not JSON.
    """
    result = result_path(root, name)
    before = result.stat().st_mtime_ns if result.exists() else None
    completed = subprocess.run([sys.executable, str(script), *extra_args], cwd=root)
    if completed.returncode != 0:
        raise RuntimeError(f"benchmark {name!r} exited with status {completed.returncode}")
    if not result.exists() or result.stat().st_mtime_ns == before:
        raise RuntimeError(f"benchmark {name!r} did not write {result}")
    try:
        return json.loads(result.read_text())
    except json.JSONDecodeError as error:
        raise RuntimeError(f"benchmark {name!r} wrote {result}, which is not JSON ({error})") from error


def main(argv: Sequence[str] | None = None) -> int:
    """Run the named benchmark (or ``all``), or list them with ``--list``."""
    parser = argparse.ArgumentParser(prog="icl bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", nargs="?", help="benchmark name (bench/bench_NAME.py) or 'all'")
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
    if args.name != "all" and args.name not in benchmarks:
        print(f"icl bench: unknown benchmark {args.name!r}; available: {', '.join(benchmarks)}, all", file=sys.stderr)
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
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
