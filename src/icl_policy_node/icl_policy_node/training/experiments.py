"""``icl experiments``: the paper's experiments, each a few training runs compared on one figure.

* ``baseline``: curriculum (stage 1 then 2) vs no curriculum (stage 2 from scratch, same budget),
  both with the paper's neutral reward (positive shaping pays for "find" even without a curriculum)
* ``reward_shaping``: positive vs neutral reward (curriculum, stage 2)
* ``objects``: "find" over 3 vs 9 objects (stage 1)
* ``maxtime``: 100 / 200 / 400 steps per episode (stage 2)
* ``epsilon``: 0.9 / 0.75 / 0.5 start of the exploration rate (stage 2)
* ``reward_scaling``: incremental / norm / div10 (stage 2)

Each experiment writes ``<out>/<name>.png`` (success over the last 100 training episodes of the
compared stage, against the episodes of the whole run) and ``<out>/<name>.json`` (per variant:
run folder, episodes, final training success, greedy held-out success and SPL, seconds).
``--budget`` scales every episode budget (1.0 = the preset's), so a reduced version fits a small
machine.
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icl_instruction_node.core.catalogue import PAPER_OBJECTS, PICKABLE  # noqa: E402

from icl_policy_node.core.train_config import PRESETS, ConfigError, TrainConfig, preset  # noqa: E402
from icl_policy_node.training.evaluate import evaluate  # noqa: E402
from icl_policy_node.training.metrics import read_metrics, rolling_mean  # noqa: E402
from icl_policy_node.training.training_run import start_run  # noqa: E402

LOG = logging.getLogger("icl.experiments")
STAGE2 = "find the bread, take it"
STAGE1 = "find the bread"


@dataclass(frozen=True)
class Experiment:
    """Variants (label -> config changes) trained on one instruction and compared on its last stage."""

    name: str
    instruction: str
    variants: dict[str, dict[str, Any]]


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("baseline", STAGE2, {"ICL": {"reward.shaping": "neutral"},
                                    "no curriculum": {"curriculum": False, "reward.shaping": "neutral"}}),
    Experiment("reward_shaping", STAGE2, {"positive": {"reward.shaping": "positive"},
                                          "neutral": {"reward.shaping": "neutral"}}),
    Experiment("objects", STAGE1, {"3 objects": {"objects": PAPER_OBJECTS}, "9 objects": {"objects": PICKABLE}}),
    Experiment("maxtime", STAGE2, {f"maxtime {m}": {"maxtime": m} for m in (100, 200, 400)}),
    Experiment("epsilon", STAGE2, {f"epsilon {e}": {"epsilon_start": e, "epsilon_restart": min(e, 0.5)}
                                   for e in (0.9, 0.75, 0.5)}),
    Experiment("reward_scaling", STAGE2, {s: {"reward.scaling": s} for s in ("incremental", "norm", "div10")}),
)}


def scaled(config: TrainConfig, budget: float) -> TrainConfig:
    """``config`` with its episode budgets (and checkpoint interval) scaled by ``budget``."""
    if budget <= 0:
        raise ConfigError(f"budget must be > 0, got {budget}")
    return config.replace(stage_episodes=max(1, math.ceil(config.stage_episodes * budget)),
                          min_stage_episodes=math.ceil(config.min_stage_episodes * budget),
                          checkpoint_every=max(1, math.ceil(config.checkpoint_every * budget)))


def run_experiment(experiment: Experiment, base: TrainConfig, out_dir: Path, eval_episodes: int) -> dict[str, Any]:
    """Train every variant, evaluate it greedily, write the PNG and JSON; returns the summary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"experiment": experiment.name, "instruction": experiment.instruction, "variants": {}}
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for label, changes in experiment.variants.items():
        config = base.replace(instruction=experiment.instruction, exp_name=f"{experiment.name}-{_slug(label)}",
                              **changes)
        LOG.info("experiment %s, variant %s", experiment.name, label)
        result = start_run(config, show_progress=False)
        rows = read_metrics(result.run_dir / "metrics.csv")
        last_stage = max(row["stage"] for row in rows)
        final = [row for row in rows if row["stage"] == last_stage]
        curves[label] = (np.array([row["episode"] for row in final]),
                         rolling_mean(np.array([row["success"] for row in final]), config.success_window))
        report = evaluate(result.model_path, episodes=eval_episodes)
        summary["variants"][label] = {
            "changes": {k: list(v) if isinstance(v, tuple) else v for k, v in changes.items()},
            "run_dir": str(result.run_dir), "episodes": len(rows), "final_stage_episodes": len(final),
            "final_train_success": float(curves[label][1][-1]), "greedy_success": report.success_rate,
            "greedy_spl": report.spl, "per_object": report.per_object, "seconds": round(result.seconds, 1)}
    _plot(experiment, curves, out_dir / f"{experiment.name}.png")
    (out_dir / f"{experiment.name}.json").write_text(json.dumps(summary, indent=2))
    return summary


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label)


def _plot(experiment: Experiment, curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path) -> None:
    figure, axes = plt.subplots(figsize=(6, 3.5))
    for label, (episodes, success) in curves.items():
        axes.plot(episodes, success, label=label)
    axes.set_xlabel("episode (whole run)")
    axes.set_ylabel("success (last 100 episodes)")
    axes.set_ylim(-0.02, 1.02)
    axes.grid(alpha=0.3)
    axes.legend()
    axes.set_title(f"{experiment.name}: {experiment.instruction}", fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main(argv: Sequence[str] | None = None) -> int:
    """``icl experiments [NAME ...] --budget 0.2 --out experiments/``."""
    parser = argparse.ArgumentParser(prog="icl experiments", description=__doc__.splitlines()[0].replace("``", ""),
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[2:]).replace("``", ""))
    parser.add_argument("names", nargs="*", help=f"experiments to run (default: all): {', '.join(EXPERIMENTS)}")
    parser.add_argument("--budget", type=float, default=1.0, help="scale of every episode budget")
    parser.add_argument("--preset", default="default", help=f"base config: {', '.join(PRESETS)}")
    parser.add_argument("--layout", help="world layout (default: the preset's)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--encoder-weights", help="reuse a pretrained sim encoder instead of pretraining per run")
    parser.add_argument("--runs-dir", default="runs/experiments")
    parser.add_argument("--eval-episodes", type=int, default=60)
    parser.add_argument("--out", default="experiments", help="folder for the PNGs and JSON summaries")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    unknown = [name for name in args.names if name not in EXPERIMENTS]
    if unknown:
        print(f"icl experiments: unknown experiment(s) {unknown}; choose from: {', '.join(EXPERIMENTS)}",
              file=sys.stderr)
        return 2
    try:
        base = scaled(preset(args.preset), args.budget).replace(
            seed=args.seed, runs_dir=args.runs_dir,
            **({"layout": args.layout} if args.layout else {}),
            **({"encoder_weights": args.encoder_weights} if args.encoder_weights else {}))
    except ConfigError as error:
        print(f"icl experiments: {error}", file=sys.stderr)
        return 2
    for name in args.names or list(EXPERIMENTS):
        summary = run_experiment(EXPERIMENTS[name], base, Path(args.out), args.eval_episodes)
        print(json.dumps({k: {"greedy_success": v["greedy_success"], "final_train_success": v["final_train_success"]}
                          for k, v in summary["variants"].items()}))
    return 0
