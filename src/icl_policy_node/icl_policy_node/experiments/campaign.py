"""Running a suite: every run and evaluation of its plan, per seed, on an executor (resumable:
finished runs are skipped), then its summary, figures and table."""
from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from icl_common.core.atomic_files import write_text_atomically

from icl_policy_node.experiments.report import write_outputs
from icl_policy_node.experiments.runner import (SUITE_FILE, LocalExecutor, RayExecutor, RunSpec, code_version,
                                                execute, run_key, suite_folder)
from icl_policy_node.experiments.suites import BUDGETS, EVAL_SEED, SUITES, base_config, check_request, run_totals


def run_suite(name: str, budget_name: str = "standard", seeds: int = 3, root: Path = Path("results"),
              executor: LocalExecutor | RayExecutor | None = None, preset_name: str = "default",
              changes: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run (or complete) one suite and write its summary, figures and table; returns the summary."""
    check_request([name], seeds, budget_name)
    suite, budget = SUITES[name], BUDGETS[budget_name]
    version = code_version()
    folder = suite_folder(Path(root), name, budget_name, version)
    base = base_config(suite, budget, preset_name, changes)
    plan = suite.plan(base)
    folder.mkdir(parents=True, exist_ok=True)
    write_text_atomically(folder / SUITE_FILE, json.dumps({"suite": name, "budget": budget_name, "code_version": version,
                                                 "preset": preset_name}, indent=2))
    started = time.perf_counter()

    def make_task(spec: RunSpec, seed: int, derived: dict[str, Any]) -> dict[str, Any]:
        config = base.replace(**spec.changes, **({} if spec.kind == "sb3" else derived), seed=seed,
                              **{"run.exp_name": f"{name}-{spec.name}", "run.runs_dir": str(folder / "runs")})
        return {"kind": spec.kind, "run_dir": str(folder / "runs" / run_key(spec.name, seed)),
                "config": config.to_dict(), "evaluations": [asdict(e) for e in spec.evaluations],
                "eval_episodes": budget.eval_episodes, "eval_seed": EVAL_SEED, "eval_maxtime": base.task.maxtime,
                "peer": {**derived, "max_seconds": budget.peer_max_seconds}}

    outcomes = execute(plan.specs, range(1, seeds + 1), make_task, executor or LocalExecutor(1), run_totals,
                       Path(root), version)
    header = {"suite": name, "title": suite.title, "paper_figures": suite.figures, "code_version": version,
              "budget": {"name": budget_name, "note": budget.note, "eval_episodes": budget.eval_episodes,
                         "stage_episodes": base.curriculum.stage_episodes, "min_stage_episodes": base.curriculum.min_stage_episodes,
                         "layout": base.task.layout, "eval_maxtime": base.task.maxtime, "preset": preset_name,
                         "success_window": base.checks.success_window},
              "seeds": list(range(1, seeds + 1)), "pending": list(suite.pending), "groups": plan.groups,
              "wall_seconds": round(time.perf_counter() - started, 1), "folder": str(folder)}
    return write_outputs(folder, header, plan, outcomes)
