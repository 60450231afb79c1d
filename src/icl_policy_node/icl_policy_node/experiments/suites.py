"""The experiment suites of the paper's claims (docs/experiments.md): their runs, budgets and summaries.

Each suite is a set of runs per seed (:class:`~icl_policy_node.experiments.runner.RunSpec`) on
one base config (a preset plus a :class:`Budget`), with held-out evaluations; :func:`run_suite`
runs them (locally or on Ray, skipping finished runs) and writes ``<root>/<suite>/summary.json``,
its figures and ``table.md`` (:mod:`icl_policy_node.experiments.report`).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from icl_instruction_node.core.catalogue import PAPER_OBJECTS, PAPER_PICKABLE
from icl_instruction_node.core.parser import PAPER_INSTRUCTION, PAPER_PLAN, TABLE_I
from icl_sim_node.core.layouts import KITCHEN_LAYOUTS, get_layout

from icl_policy_node.core.train_config import TrainConfig, preset
from icl_policy_node.experiments.runner import MODEL_FILE, EvalSpec, Outcome, RunSpec, SuiteError

STAGE2 = PAPER_PLAN.stages[1]  # "find the bread, take it": the stage the sensitivity analysis compares
STAGE1 = PAPER_PLAN.stages[0]
#: The seed of every evaluation's episodes (the same start poses and targets for every variant).
EVAL_SEED = 0
#: Paraphrases of the paper's instruction that training never saw (the generalization suite).
PARAPHRASES: tuple[str, ...] = (
    "locate the bread, grab it, walk to the refrigerator, and put it inside",
    "search for the bread, pick it up, head to the fridge, place it in the fridge",
    "Find the loaf of bread. Take it. Go to the fridge. Put the bread inside.",
    "look for the vase, take it, move to the fridge and drop it",
    "first find the bowl, then grab it, then navigate to the fridge, finally put it into the fridge",
    "please find the bread and pick it up, then go to the refrigerator and place it inside of it",
)


@dataclass(frozen=True)
class Budget:
    """Episode budget and evaluation size of a suite's runs (``changes`` apply to the preset)."""

    name: str
    changes: dict[str, Any]
    eval_episodes: int
    peer_max_seconds: float  # wall-clock cap of the SB3 peer's run
    note: str


_DEFAULT = preset("default")
BUDGETS: dict[str, Budget] = {b.name: b for b in (
    Budget("quick", {"task.layout": "tiny", "task.image_size": 64, "encoder.pretrain_frames": 60, "encoder.pretrain_epochs": 1,
                     "curriculum.stage_episodes": 6, "curriculum.min_stage_episodes": 0, "run.n_envs": 2, "optimisation.learning_starts": 8, "optimisation.batch_size": 8,
                     "task.maxtime": 25, "dqn.replay_capacity": 2_000, "run.checkpoint_every": 1_000, "checks.success_window": 4,
                     "checks.every": 4, "curriculum.stage_retries": 0, "run.final_eval_episodes": 10}, 10, 20.0,
           "pipeline check only: tiny layout, 6 episodes per stage, 10 evaluation episodes; no evidence"),
    Budget("standard", {"curriculum.stage_episodes": _DEFAULT.curriculum.stage_episodes, "curriculum.min_stage_episodes": _DEFAULT.curriculum.min_stage_episodes},
           200, 3_600.0, "the default preset's budget: up to 3,000 episodes per stage, 200 evaluation episodes"),
    Budget("paper", {"curriculum.stage_episodes": 12_000}, 500, 14_400.0,
           "the paper's 12,000 episodes per stage, 500 evaluation episodes"),
)}


@dataclass(frozen=True)
class SuitePlan:
    """A suite's runs on a base config, and what its summary and figures group them by."""

    specs: list[RunSpec]
    groups: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    """One experiment suite: the paper's figures it reproduces and the runs it needs."""

    name: str
    title: str
    figures: str
    base: dict[str, Any]
    plan: Callable[[TrainConfig], SuitePlan]
    pending: tuple[str, ...] = ()


def forgetting_evals(n_stages: int) -> tuple[EvalSpec, ...]:
    """After each stage k (``stage<k>.pt``), every stage j <= k's text: ``after<k>_on<j>``."""
    return tuple(EvalSpec(f"after{k}_on{j}", f"stage{k}.pt", stage=j)
                 for k in range(1, n_stages + 1) for j in range(1, k + 1))


def played_through(totals: dict[str, Any], stage: int) -> int:
    """Episodes a run played (training and greedy checks) in its first ``stage`` stages."""
    return sum(int(s["episodes"]) for s in totals["stages"][:stage])


def _stages(base: TrainConfig) -> SuitePlan:
    return SuitePlan([RunSpec("icl", {}, forgetting_evals(PAPER_PLAN.n_stages))])


def _scratch_budget(stage: int) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """No curriculum over ``stage`` stages plays stage_episodes x stage: match the ICL run's episodes."""
    return lambda totals: {"curriculum.stage_episodes": max(1, math.ceil(played_through(totals, stage) / stage))}


def _baseline(base: TrainConfig) -> SuitePlan:
    compared = (2, 3, 4)
    specs = [RunSpec("icl", {}, tuple(EvalSpec(f"stage{k}", f"stage{k}.pt") for k in compared))]
    specs += [RunSpec(f"scratch-stage{k}", {"task.instruction": PAPER_PLAN.stages[k - 1], "curriculum.enabled": False},
                      (EvalSpec("final"),), depends_on="icl", derive=_scratch_budget(k)) for k in compared]
    return SuitePlan(specs, {"stages": list(compared)})


def _reward_shaping(base: TrainConfig) -> SuitePlan:
    return SuitePlan([RunSpec(shaping, {"reward.shaping": shaping}, forgetting_evals(PAPER_PLAN.n_stages))
                      for shaping in ("positive", "neutral")])


def _objects(base: TrainConfig) -> SuitePlan:
    many = tuple(name for name in PAPER_PICKABLE if name in get_layout(base.task.layout).objects)
    specs = [RunSpec(f"{len(objects)}-objects", {"task.objects": objects}, (EvalSpec("final"),))
             for objects in (PAPER_OBJECTS, many)]
    return SuitePlan(specs, {"few": specs[0].name, "many": specs[1].name, "many_objects": list(many)})


#: The sensitivity analysis's panels (Fig. 10): parameter -> (config key, values).
SENSITIVITY = {"maxtime": ("task.maxtime", (100, 200, 400)), "epsilon": ("exploration.epsilon_restart", (0.9, 0.75, 0.5)),
               "reward scaling": ("reward.scaling", ("incremental", "norm", "div10"))}


def _sensitivity(base: TrainConfig) -> SuitePlan:
    """Nine variants of stage 2 (the epsilon is the start of stage 2, the stage compared); variants
    with the same config (the base values of each panel) share one run."""
    specs: list[RunSpec] = []
    seen: dict[str, str] = {}
    panels: dict[str, list[list[Any]]] = {}
    for panel, (key, values) in SENSITIVITY.items():
        for value in values:
            identity = base.replace(**{key: value}).to_json()
            if identity not in seen:
                seen[identity] = f"{panel.replace(' ', '-')}-{value}"
                specs.append(RunSpec(seen[identity], {key: value}, (EvalSpec("final"),)))
            panels.setdefault(panel, []).append([value, seen[identity]])
    return SuitePlan(specs, {"panels": panels, "keys": {p: k for p, (k, _) in SENSITIVITY.items()}})


def _generalization(base: TrainConfig) -> SuitePlan:
    others = [name for name in KITCHEN_LAYOUTS if name != base.task.layout][:2]
    evals = (EvalSpec("heldout_poses"),) + tuple(EvalSpec(f"layout_{name}", layout=name, poses="all")
                                                 for name in others)
    return SuitePlan([RunSpec("icl", {}, evals)], {"layouts": others, "paraphrases": list(PARAPHRASES)})


def _peer(base: TrainConfig) -> SuitePlan:
    ours = RunSpec("icl", {}, (EvalSpec("final"),))
    peer = RunSpec("sb3-dqn", {}, (EvalSpec("equal_wall_time", "model_wall_time.zip"),
                                   EvalSpec("equal_env_steps", "model.zip")),
                   depends_on="icl", derive=lambda totals: {"env_steps": totals["env_steps"],
                                                            "wall_seconds": totals["seconds"]},
                   kind="sb3")
    return SuitePlan([ours, peer])


def table1_run(number: int) -> str:
    """The run name of Table I's instruction ``number`` (1-based)."""
    return f"table1-{number}"


def _table1(base: TrainConfig) -> SuitePlan:
    """One run per Table I instruction, on its own object only (the instructions name different
    kinds of objects, so they are not retargeted to the paper's three)."""
    specs = [RunSpec(table1_run(n), {"task.instruction": text, "task.objects": ()}, (EvalSpec("final"),))
             for n, text in enumerate(TABLE_I, start=1)]
    return SuitePlan(specs, {"instructions": list(TABLE_I)})


SUITES: dict[str, Suite] = {s.name: s for s in (
    Suite("stages", "The four ICL stages of the paper's example, and forgetting", "Fig. 5",
          {"task.instruction": PAPER_INSTRUCTION}, _stages),
    Suite("baseline", "ICL against no curriculum at stages 2, 3 and 4, same episodes played", "Fig. 6",
          {"task.instruction": PAPER_INSTRUCTION, "reward.shaping": "neutral"}, _baseline),
    Suite("reward-shaping", "Positive against neutral reward shaping, with forgetting", "Fig. 7 and the conclusion",
          {"task.instruction": PAPER_INSTRUCTION}, _reward_shaping),
    Suite("objects", "3 against 9 objects (stage 1, find), per-object success", "Figs. 8 and 9",
          {"task.instruction": STAGE1}, _objects),
    Suite("sensitivity", "Maxtime, epsilon start and reward scaling at stage 2", "Fig. 10",
          {"task.instruction": STAGE2}, _sensitivity),
    Suite("generalization", "Held-out start poses, other fixed layouts, unseen phrasings", "Sec. V-C",
          {"task.instruction": PAPER_INSTRUCTION}, _generalization,
          pending=("held-out (object, receptacle) pairs", "held-out generated layouts",
                   "the generalist's evaluation")),
    Suite("peer", "Stable-Baselines3 DQN without curriculum against our ICL trainer", "none (a peer baseline)",
          {"task.instruction": PAPER_INSTRUCTION}, _peer),
    Suite("table1", "Every instruction of the paper's Table I, one ICL run each", "Table I", {"task.layout": "kitchen"},
          _table1),
)}


def check_request(names: list[str], seeds: int, budget: str) -> None:
    """A :class:`SuiteError` naming the problem for an unknown suite or budget, or seeds < 1."""
    unknown = [name for name in names if name not in SUITES]
    if unknown:
        raise SuiteError(f"unknown suite(s) {', '.join(map(repr, unknown))}; choose from: {', '.join(SUITES)}")
    if seeds < 1:
        raise SuiteError(f"--seeds must be >= 1, got {seeds}")
    if budget not in BUDGETS:
        raise SuiteError(f"unknown budget {budget!r}; choose from: {', '.join(BUDGETS)}")


def base_config(suite: Suite, budget: Budget, preset_name: str = "default",
                changes: dict[str, Any] | None = None) -> TrainConfig:
    """The preset with the budget's, the suite's and the caller's changes."""
    return preset(preset_name).replace(**budget.changes).replace(**suite.base).replace(**(changes or {}))


def run_totals(run_dir: Path) -> dict[str, Any]:
    """What a finished run played: per stage (the trainer's record in model.pt) and in all."""
    from icl_policy_node.core.checkpoint import load_checkpoint

    peer = run_dir / "checkpoints" / "peer.json"
    if peer.is_file():
        return json.loads(peer.read_text())
    progress = json.loads(load_checkpoint(run_dir / MODEL_FILE).training_state["progress"])
    stages = progress["stage_results"]
    return {"stages": stages, "episodes": sum(int(s["episodes"]) for s in stages),
            "env_steps": int(progress["env_steps"]), "seconds": round(float(progress["wall_time"]), 1)}


def outcome_record(outcome: Outcome) -> dict[str, Any]:
    """The JSON-able part of an outcome a summary keeps."""
    return {"status": outcome.status, "error": outcome.error, "trained_now": outcome.trained,
            "evaluated_now": outcome.evaluated, "reused_from": outcome.reused_from, "seconds_now": outcome.seconds}
