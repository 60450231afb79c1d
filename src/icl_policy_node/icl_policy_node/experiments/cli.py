"""``icl experiments``: the paper's claims as experiment suites, with seeds, budgets and verdicts.

  icl experiments run SUITE [SUITE ...] [--seeds 3] [--budget quick|standard|paper] [--workers 1]
                      [--ray ADDRESS|auto|local] [--out results]
  icl experiments report [--out results] [--doc docs/results.md]
  icl experiments list

Suites: stages (Fig. 5 and forgetting), baseline (Fig. 6, stages 2-4), reward-shaping (Fig. 7),
objects (Figs. 8-9), sensitivity (Fig. 10), generalization, peer (SB3 DQN), table1 (every Table I
instruction), or "all". Each writes
results/<suite>/ (run folders, summary.json, PNG figures, table.md); re-running skips finished
runs and resumes killed ones. docs/experiments.md has the details, docs/results.md the verdicts.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Sequence

from icl_instruction_node.core.plan import InstructionError

from icl_policy_node.core.train_config import PRESETS, ConfigError
from icl_policy_node.experiments.runner import LocalExecutor, RayExecutor, SuiteError
from icl_policy_node.experiments.campaign import run_suite
from icl_policy_node.experiments.suites import BUDGETS, SUITES, check_request


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="icl experiments", description=__doc__.splitlines()[0].replace("``", ""),
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[2:]))
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run (or complete) suites")
    run.add_argument("suites", nargs="+", help=f"{', '.join(SUITES)} or all")
    run.add_argument("--seeds", type=int, default=3, help="seeds 1..N (default 3)")
    run.add_argument("--budget", default="standard", help=f"{', '.join(BUDGETS)} (default standard)")
    run.add_argument("--workers", type=int, default=1, help="local worker processes (0: in this process)")
    run.add_argument("--ray", metavar="ADDRESS", help="run on a Ray cluster: HOST:PORT, ray://HOST:PORT, auto, local")
    run.add_argument("--out", default="results", help="results root (default results/)")
    run.add_argument("--preset", default="default", help=f"base config: {', '.join(PRESETS)}")
    run.add_argument("--encoder-weights", help="reuse one pretrained sim encoder instead of pretraining per run")
    report = commands.add_parser("report", help="write docs/results.md from the summaries")
    report.add_argument("--out", default="results", help="results root (default results/)")
    report.add_argument("--doc", default="docs/results.md")
    commands.add_parser("list", help="the suites and budgets")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``icl experiments``; bad input is one line on stderr and exit status 2."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    if args.command == "list":
        for name, suite in SUITES.items():
            print(f"{name:<15} {suite.figures:<26} {suite.title}")
        for name, budget in BUDGETS.items():
            print(f"budget {name:<9} {budget.note}")
        return 0
    if args.command == "report":
        from icl_policy_node.experiments.results_doc import render

        Path(args.doc).write_text(render(Path(args.out)))
        print(f"wrote {args.doc}")
        return 0
    names = list(SUITES) if args.suites == ["all"] else args.suites
    try:
        check_request(names, args.seeds, args.budget)
        executor = RayExecutor(args.ray) if args.ray else LocalExecutor(args.workers)
        changes = {"encoder.weights": args.encoder_weights} if args.encoder_weights else {}
        failed = 0
        for name in names:
            summary = run_suite(name, args.budget, args.seeds, Path(args.out), executor, args.preset, changes)
            failed += len(summary["failed"])
            print(json.dumps({"suite": name, "folder": summary["folder"], "failed": summary["failed"],
                              "wall_seconds": summary["wall_seconds"]}))
    except (SuiteError, ConfigError, InstructionError) as error:
        print(f"icl experiments: {error}", file=sys.stderr)
        return 2
    return 1 if failed else 0
