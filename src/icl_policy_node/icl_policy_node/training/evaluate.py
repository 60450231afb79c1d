"""``icl evaluate CHECKPOINT``: greedy, seeded episodes on a layout -> success, SPL, length, per object.

SPL (success weighted by path length) = mean over episodes of S * L* / max(L*, L), with L* the
oracle's shortest action count from the episode's start state and L the agent's. By default the
episodes start from the held-out start poses, which training never used.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import torch

from icl_instruction_node.core.plan import InstructionError
from icl_sim_node.core.episode import START_SETS

from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.core.checkpoint import CheckpointError
from icl_policy_node.training.curriculum import resolve_objects
from icl_policy_node.core.policy import Policy
from icl_policy_node.training.stats import spl_term


@dataclass(frozen=True)
class EvaluationReport:
    """Results of :func:`evaluate`; ``per_object`` maps object -> {episodes, success_rate, spl}."""

    checkpoint: str
    layout: str
    poses: str
    stage: int  # 1-based
    stage_text: str
    episodes: int
    success_rate: float
    spl: float
    mean_length: float
    mean_oracle_length: float  # the oracle's shortest action count from the start states
    per_object: dict[str, dict[str, float]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return asdict(self)

    def table(self) -> str:
        """A plain-text table of the overall and per-object numbers."""
        lines = [f"{self.checkpoint} | layout {self.layout} | {self.poses} poses",
                 f"stage {self.stage}: {self.stage_text}",
                 f"{'object':<12}{'episodes':>9}{'success':>9}{'SPL':>7}"]
        for name, row in self.per_object.items():
            lines.append(f"{name:<12}{row['episodes']:>9.0f}{row['success_rate']:>9.3f}{row['spl']:>7.3f}")
        lines.append(f"{'all':<12}{self.episodes:>9d}{self.success_rate:>9.3f}{self.spl:>7.3f}"
                     f"   mean length {self.mean_length:.1f}")
        return "\n".join(lines)


def evaluate(checkpoint_path: str | Path, episodes: int = 100, seed: int = 0, layout: str | None = None,
             poses: str = "heldout", objects: Sequence[str] | None = None, stage: int | None = None,
             maxtime: int | None = None, device: str = "auto") -> EvaluationReport:
    """Run ``episodes`` greedy episodes of the checkpoint (round-robin over ``objects``) on ``device``.

    ``stage`` is 1-based (default: the stage the checkpoint was trained to); ``objects`` default to
    the training objects; ``layout`` and ``maxtime`` to the training config's.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    torch.set_num_threads(1)
    policy = Policy.from_checkpoint(checkpoint_path, device)
    config = policy.config.replace(**({"layout": layout} if layout else {}))
    if stage is not None and not 1 <= stage <= policy.plan.n_stages:
        raise ValueError(f"stage {stage} out of range; this checkpoint's plan has stages 1..{policy.plan.n_stages}")
    stage_index = policy.checkpoint.stage if stage is None else stage - 1
    stage_plan = policy.plan.stage(stage_index)
    names = tuple(objects) if objects else (resolve_objects(config.objects) if config.objects
                                             else (policy.plan.subtasks[0].object,))
    limit = maxtime or config.maxtime
    backend = InProcessBackend.from_config(config, policy.encoder, start_set=poses, n_envs=1)
    results: dict[str, list[tuple[bool, float, int, int]]] = {name: [] for name in names}
    try:
        for episode in range(episodes):
            name = names[episode % len(names)]
            plan = stage_plan.retarget(name)
            features, start = backend.reset(0, plan, seed + episode)
            optimal = start["shortest_path_length"]
            success, length = False, 0
            while length < limit:
                action, _ = policy.act_features(features, plan)
                result = backend.step(0, action)
                features, length = result.features, length + 1
                if result.terminated:
                    success = result.success
                    break
            results[name].append((success, spl_term(success, optimal, length), length, optimal))
    finally:
        backend.close()
    every = [item for rows in results.values() for item in rows]
    per_object = {name: {"episodes": float(len(rows)), "success_rate": _mean(r[0] for r in rows),
                         "spl": _mean(r[1] for r in rows)} for name, rows in results.items()}
    return EvaluationReport(str(checkpoint_path), config.layout, poses, stage_index + 1, stage_plan.model_text, len(every),
                            _mean(r[0] for r in every), _mean(r[1] for r in every), _mean(r[2] for r in every),
                            _mean(r[3] for r in every), per_object)


def _mean(values: Any) -> float:
    items = [float(v) for v in values]
    return sum(items) / len(items) if items else 0.0


def main(argv: Sequence[str] | None = None) -> int:
    """``icl evaluate CHECKPOINT [--episodes N] [--poses heldout|train|all] ...``; prints a table and JSON."""
    parser = argparse.ArgumentParser(prog="icl evaluate", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("checkpoint")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--layout", help="layout to evaluate on (default: the training layout)")
    parser.add_argument("--poses", default="heldout", choices=START_SETS, help="start poses (default: held out)")
    parser.add_argument("--objects", help="objects to evaluate, e.g. 'bowl,bread' or 9 (default: training objects)")
    parser.add_argument("--stage", type=int, help="1-based curriculum stage (default: the checkpoint's)")
    parser.add_argument("--maxtime", type=int, help="step limit (default: the training config's)")
    parser.add_argument("--device", default="auto", help="where the networks run: auto (a GPU if present), cpu or cuda")
    parser.add_argument("--json", metavar="PATH", help="also write the JSON report to PATH")
    args = parser.parse_args(argv)
    try:
        objects = resolve_objects(args.objects) if args.objects else None
        report = evaluate(args.checkpoint, args.episodes, args.seed, args.layout, args.poses, objects,
                          args.stage, args.maxtime, args.device)
    except (CheckpointError, InstructionError, ValueError) as error:
        print(f"icl evaluate: {error}", file=sys.stderr)
        return 2
    text = json.dumps(report.to_dict(), indent=2)
    if args.json:
        Path(args.json).write_text(text)
    print(report.table())
    print(text)
    return 0
