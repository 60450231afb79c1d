"""The JSON file of one held-out evaluation of a suite's run (ours or the peer's)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from icl_common.core.atomic_files import write_text_atomically

from icl_policy_node.training.stats import wilson_interval


def write_evaluation(path: Path, report: dict[str, Any], spec: dict[str, Any], task: dict[str, Any]) -> None:
    """An evaluation's JSON: the report, its successes and 95 % Wilson interval, and its settings."""
    successes = int(round(report["success_rate"] * report["episodes"]))
    report = {**report, "successes": successes, "success_ci95": list(wilson_interval(successes, report["episodes"])),
              "spec": spec, "eval_maxtime": task["eval_maxtime"], "eval_seed": task["eval_seed"]}
    write_text_atomically(path, json.dumps(report, indent=2))  # a killed evaluation leaves no half-written JSON
