"""A suite's outputs, read back from its run folders: ``summary.json``, PNG figures and ``table.md``.

Every number comes from the files the runs wrote (``config.json``, ``metrics.csv``, the final
checkpoint's record of its stages, ``evals/*.json``), so a summary can be rebuilt at any time.
Success over seeds is pooled (every seed's evaluation episodes) with a 95 % Wilson interval; the
per-seed values are kept next to it. Curves are the rolling training success of each seed, shown
as the mean over seeds with a min-max band.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icl_common.core.atomic_files import write_text_atomically  # noqa: E402
from icl_instruction_node.core.catalogue import PAPER_OBJECTS  # noqa: E402
from icl_instruction_node.core.parser import PAPER_PLAN, parse_instruction  # noqa: E402
from icl_instruction_node.core.plan import InstructionError  # noqa: E402

from icl_policy_node.core.train_config import TrainConfig  # noqa: E402
from icl_policy_node.training.metrics import read_metrics, rolling_mean  # noqa: E402
from icl_policy_node.training.stats import seed_band, wilson_interval  # noqa: E402
from icl_policy_node.experiments.runner import MODEL_FILE, PEER_MODEL_FILE, Outcome, run_key  # noqa: E402

#: Config fields each run's summary reads back from its config.json (what the variants change).
READBACK = {"instruction": "task.instruction", "objects": "task.objects", "curriculum": "curriculum.enabled",
            "layout": "task.layout", "maxtime": "task.maxtime", "epsilon_start": "exploration.epsilon_start",
            "epsilon_restart": "exploration.epsilon_restart", "stage_episodes": "curriculum.stage_episodes",
            "min_stage_episodes": "curriculum.min_stage_episodes", "seed": "seed"}
Row = tuple[str, dict[str, Any] | None]


def read_run(folder: Path, key: str, outcome: Outcome | None) -> dict[str, Any]:
    """One run's record: its outcome now, config read back, totals and evaluations."""
    from icl_policy_node.experiments.suites import outcome_record, run_totals

    run_dir = folder / "runs" / key
    record: dict[str, Any] = {"run_dir": str(run_dir), **(outcome_record(outcome) if outcome else {})}
    config_path = run_dir / "config.json"
    if config_path.is_file():
        config = TrainConfig.from_dict(json.loads(config_path.read_text()))
        fields = config.fields()
        record["config"] = {label: fields[name] for label, name in READBACK.items()} | {"reward": config.reward.to_dict()}
    if (run_dir / MODEL_FILE).is_file() or (run_dir / PEER_MODEL_FILE).is_file():
        record["totals"] = run_totals(run_dir)
    record["evals"] = {path.stem: _compact(json.loads(path.read_text()))
                       for path in sorted((run_dir / "evals").glob("*.json"))}
    return record


def _compact(report: dict[str, Any]) -> dict[str, Any]:
    keys = ("episodes", "successes", "success_rate", "success_ci95", "spl", "mean_length", "mean_oracle_length",
            "stage", "stage_text",
            "layout", "poses", "eval_maxtime", "per_object")
    return {k: report[k] for k in keys if k in report}


def pooled(runs: dict[str, Any], name: str, evaluation: str, seeds: list[int]) -> dict[str, Any] | None:
    """Success of one evaluation of run ``name`` over the seeds that have it (None: none has)."""
    found = [(seed, runs[run_key(name, seed)]["evals"][evaluation]) for seed in seeds
             if evaluation in runs.get(run_key(name, seed), {}).get("evals", {})]
    if not found:
        return None
    successes, episodes = sum(e["successes"] for _, e in found), sum(e["episodes"] for _, e in found)
    played = [runs[run_key(name, s)]["totals"]["episodes"] for s, _ in found
              if "totals" in runs[run_key(name, s)] and "episodes" in runs[run_key(name, s)]["totals"]]
    return {"run": name, "evaluation": evaluation, "seeds": [s for s, _ in found],
            "per_seed": [e["success_rate"] for _, e in found], "successes": successes, "episodes": episodes,
            "rate": successes / episodes, "ci": list(wilson_interval(successes, episodes)),
            "spl": float(np.mean([e["spl"] for _, e in found])),
            "mean_length": float(np.mean([e["mean_length"] for _, e in found])),
            "played_mean": float(np.mean(played)) if played else None}


def stage_curves(folder: Path, name: str, seeds: list[int], stage: int, window: int,
                 x: str = "stage_episode") -> list[tuple[np.ndarray, np.ndarray]]:
    """Per seed: (x, rolling training success) over the rows of ``stage`` in metrics.csv; ``x`` is
    ``stage_episode`` or ``played`` (episodes played in the whole run so far, checks included)."""
    curves = []
    for seed in seeds:
        path = folder / "runs" / run_key(name, seed) / "metrics.csv"
        if not path.is_file():
            continue
        rows = [row for row in read_metrics(path) if row["stage"] == stage]
        if rows:
            xs = [row["stage_episode"] if x == "stage_episode" else row["episode"] + row["check_episodes"]
                  for row in rows]
            curves.append((np.array(xs), rolling_mean(np.array([row["success"] for row in rows]), window)))
    return curves


def _band(axes: Any, curves: list[tuple[np.ndarray, np.ndarray]], label: str) -> None:
    grid, mean, low, high, _ = seed_band(curves)
    if len(grid):
        line, = axes.plot(grid, mean, label=f"{label} (n={len(curves)})")
        axes.fill_between(grid, low, high, color=line.get_color(), alpha=0.2)


def _finish(figure: Any, axes_list: Any, path: Path, xlabel: str = "episode of the stage",
            ylabel: str = "training success (rolling)") -> str:
    for axes in np.ravel(axes_list):
        axes.set_ylim(-0.02, 1.02)
        axes.grid(alpha=0.3)
        axes.set_xlabel(xlabel, fontsize=8)
        axes.set_ylabel(ylabel, fontsize=8)
        if axes.get_legend_handles_labels()[0]:
            axes.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path.name


def _bars(path: Path, rows: list[Row], title: str) -> str:
    present = [(label, result) for label, result in rows if result]
    figure, axes = plt.subplots(figsize=(max(4, 0.9 * len(present) + 2), 3.2))
    for index, (label, result) in enumerate(present):
        low, high = result["ci"]
        axes.bar(index, result["rate"], color="tab:blue", alpha=0.7)
        axes.errorbar(index, result["rate"], yerr=[[result["rate"] - low], [high - result["rate"]]], color="k",
                      capsize=4)
        axes.scatter([index] * len(result["per_seed"]), result["per_seed"], color="k", s=8, zorder=3)
    axes.set_xticks(range(len(present)), [label for label, _ in present], rotation=20, fontsize=7)
    axes.set_ylabel("held-out success (95 % CI, dots: seeds)", fontsize=8)
    axes.set_ylim(0, 1.02)
    axes.set_title(title, fontsize=9)
    axes.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path.name


# --- per suite: results, table rows and figures -------------------------------------------------

def _forgetting(runs: dict, name: str, seeds: list[int], n: int) -> dict[str, dict[str, Any]]:
    return {str(k): {str(j): pooled(runs, name, f"after{k}_on{j}", seeds) for j in range(1, k + 1)}
            for k in range(1, n + 1)}


def _forgetting_figure(path: Path, after: dict[str, dict[str, dict[str, Any]]], title: str) -> str:
    figure, axes = plt.subplots(figsize=(5, 3.2))
    n = len(after)
    for j in range(1, n + 1):
        points = [(k, after[str(k)][str(j)]) for k in range(j, n + 1) if after[str(k)][str(j)]]
        if points:
            ks = [k for k, _ in points]
            rates = np.array([r["rate"] for _, r in points])
            errors = np.array([[r["rate"] - r["ci"][0], r["ci"][1] - r["rate"]] for _, r in points]).T
            axes.errorbar(ks, rates, yerr=errors, marker="o", capsize=3, label=f"stage {j}'s text")
    axes.set_xticks(range(1, n + 1))
    axes.set_title(title, fontsize=9)
    return _finish(figure, axes, path, "after training stage", "held-out greedy success (95 % CI, seeds pooled)")


def _stages_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds, n = s["seeds"], PAPER_PLAN.n_stages
    after = _forgetting(runs, "icl", seeds, n)
    figure, grid = plt.subplots(2, 2, figsize=(8, 5.5))
    for k, axes in zip(range(1, n + 1), np.ravel(grid)):
        _band(axes, stage_curves(folder, "icl", seeds, k, window), "ICL")
        axes.set_title(f"Stage {k}: {PAPER_PLAN.stages[k - 1]}", fontsize=7)
    figures = [_finish(figure, grid, folder / "fig5_stages.png"),
               _forgetting_figure(folder / "forgetting.png", after,
                                  "Forgetting: earlier stages' texts after each stage")]
    rows = [(f"stage {k} after stage {k}", after[str(k)][str(k)]) for k in range(1, n + 1)]
    rows += [(f"stage {j} after stage {n}", after[str(n)][str(j)]) for j in range(1, n)]
    return {"after": after}, rows, figures


def _baseline_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    from icl_policy_node.experiments.suites import played_through

    seeds, results, rows = s["seeds"], {}, []
    figure, grid = plt.subplots(1, 3, figsize=(12, 3.4))
    for k, axes in zip(s["groups"]["stages"], np.ravel(grid)):
        scratch = f"scratch-stage{k}"
        played = {"icl": [played_through(runs[run_key("icl", x)]["totals"], k) for x in seeds
                          if "totals" in runs.get(run_key("icl", x), {})],
                  "scratch": [runs[run_key(scratch, x)]["totals"]["episodes"] for x in seeds
                              if "totals" in runs.get(run_key(scratch, x), {})]}
        icl = pooled(runs, "icl", f"stage{k}", seeds)
        if icl and played["icl"]:
            icl["played_mean"] = float(np.mean(played["icl"]))  # through stage k, not the whole run
        results[f"stage{k}"] = {"icl": icl, "scratch": pooled(runs, scratch, "final", seeds), "played": played}
        rows += [(f"stage {k}: ICL", results[f"stage{k}"]["icl"]),
                 (f"stage {k}: no curriculum", results[f"stage{k}"]["scratch"])]
        _band(axes, stage_curves(folder, "icl", seeds, k, window, "played"), "ICL (stage k episodes)")
        _band(axes, stage_curves(folder, scratch, seeds, k, window, "played"), "no curriculum")
        axes.set_title(f"Stage {k}: {PAPER_PLAN.stages[k - 1]}", fontsize=7)
    return results, rows, [_finish(figure, grid, folder / "fig6_baseline.png", "episodes played in the run")]


def _reward_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds, n, results, rows = s["seeds"], PAPER_PLAN.n_stages, {}, []
    figure, axes = plt.subplots(figsize=(6, 3.4))
    for shaping in ("positive", "neutral"):
        after = _forgetting(runs, shaping, seeds, n)
        stage2 = [runs[run_key(shaping, x)]["totals"]["stages"][1]["episodes"] for x in seeds
                  if "totals" in runs.get(run_key(shaping, x), {})]
        results[shaping] = {"after": after, "stage2_episodes": stage2}
        rows += [(f"{shaping}: stage {j} after stage {n}", after[str(n)][str(j)]) for j in range(1, n + 1)]
        _band(axes, stage_curves(folder, shaping, seeds, 2, window), shaping)
    axes.set_title(f"Stage 2: {PAPER_PLAN.stages[1]}", fontsize=9)
    figures = [_finish(figure, axes, folder / "fig7_reward_shaping.png")]
    figures.append(_bars(folder / "forgetting_after_stage4.png",
                         [(f"{sh} on stage {j}", results[sh]["after"][str(n)][str(j)])
                          for sh in ("positive", "neutral") for j in range(1, n + 1)],
                         "After stage 4: success on each stage's text"))
    return results, rows, figures


def _objects_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds, few, many = s["seeds"], s["groups"]["few"], s["groups"]["many"]
    results = {name: pooled(runs, name, "final", seeds) for name in (few, many)}
    per_object: dict[str, dict[str, Any]] = {}
    for seed in seeds:
        final = runs.get(run_key(many, seed), {}).get("evals", {}).get("final", {})
        for obj, row in final.get("per_object", {}).items():
            entry = per_object.setdefault(obj, {"successes": 0, "episodes": 0})
            entry["successes"] += int(round(row["success_rate"] * row["episodes"]))
            entry["episodes"] += int(row["episodes"])
    for entry in per_object.values():
        entry["rate"] = entry["successes"] / entry["episodes"]
        entry["ci"] = list(wilson_interval(entry["successes"], entry["episodes"]))
    results["per_object"] = per_object
    figure, axes = plt.subplots(figsize=(6, 3.4))
    for name in (few, many):
        _band(axes, stage_curves(folder, name, seeds, 1, window), name)
    axes.set_title(f"Stage 1: {PAPER_PLAN.stages[0]} (retargeted)", fontsize=9)
    figures = [_finish(figure, axes, folder / "fig8_objects.png")]
    figure, axes = plt.subplots(figsize=(7, 3.6))
    for obj in s["groups"]["many_objects"]:
        curves = []
        for seed in seeds:
            path = folder / "runs" / run_key(many, seed) / "metrics.csv"
            rows_obj = [r for r in read_metrics(path) if r["object"] == obj] if path.is_file() else []
            if rows_obj:
                curves.append((np.array([r["stage_episode"] for r in rows_obj]),
                               rolling_mean(np.array([r["success"] for r in rows_obj]), max(1, window // 4))))
        _band(axes, curves, obj)
    axes.set_title(f"{many}: success per object", fontsize=9)
    figures.append(_finish(figure, axes, folder / "fig9_per_object.png"))
    rows = [(few, results[few]), (many, results[many])]
    rows += [(f"{many}: {obj}", per_object[obj]) for obj in sorted(per_object)]
    return results, rows, figures


def _sensitivity_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds, results, rows = s["seeds"], {}, []
    figure, grid = plt.subplots(3, 3, figsize=(11, 8))
    for row_axes, (panel, entries) in zip(grid, s["groups"]["panels"].items()):
        results[panel] = {}
        for axes, (value, name) in zip(row_axes, entries):
            stage2 = [runs[run_key(name, x)]["totals"]["stages"][-1]["episodes"] for x in seeds
                      if "totals" in runs.get(run_key(name, x), {})]
            results[panel][str(value)] = {**(pooled(runs, name, "final", seeds) or {}), "run": name,
                                          "stage2_episodes": stage2}
            rows.append((f"{panel} {value}", pooled(runs, name, "final", seeds)))
            _band(axes, stage_curves(folder, name, seeds, 2, window), "stage 2")
            axes.set_title(f"{panel.capitalize()} {value}", fontsize=9)
    return results, rows, [_finish(figure, grid, folder / "fig10_sensitivity.png")]


def _generalization_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds = s["seeds"]
    results: dict[str, Any] = {"heldout_poses": pooled(runs, "icl", "heldout_poses", seeds)}
    for layout in s["groups"]["layouts"]:
        results[f"layout_{layout}"] = pooled(runs, "icl", f"layout_{layout}", seeds)
    trained = {PAPER_PLAN.retarget(name) for name in PAPER_OBJECTS}
    phrasings = []
    for text in s["groups"]["paraphrases"]:
        try:
            plan = parse_instruction(text)
            phrasings.append({"text": text, "model_text": plan.model_text, "same_plan": plan in trained})
        except InstructionError as error:
            phrasings.append({"text": text, "model_text": None, "same_plan": False, "error": str(error)})
    results["phrasings"] = {"items": phrasings, "parsed_to_trained_plan": sum(p["same_plan"] for p in phrasings),
                            "of": len(phrasings)}
    rows = [("held-out start poses", results["heldout_poses"])]
    rows += [(f"layout {layout} (never trained on)", results[f"layout_{layout}"]) for layout in s["groups"]["layouts"]]
    return results, rows, [_bars(folder / "generalization.png", rows, "Generalization (held-out evaluations)")]


def _peer_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    seeds = s["seeds"]
    results = {"ours": pooled(runs, "icl", "final", seeds),
               "sb3_equal_wall_time": pooled(runs, "sb3-dqn", "equal_wall_time", seeds),
               "sb3_equal_env_steps": pooled(runs, "sb3-dqn", "equal_env_steps", seeds),
               "ours_totals": [runs[run_key("icl", x)].get("totals") for x in seeds],
               "sb3_totals": [runs.get(run_key("sb3-dqn", x), {}).get("totals") for x in seeds]}
    rows = [("ours (ICL, curriculum)", results["ours"]), ("SB3 DQN at our wall time", results["sb3_equal_wall_time"]),
            ("SB3 DQN at our env steps (or its cap)", results["sb3_equal_env_steps"])]
    return results, rows, [_bars(folder / "peer.png", rows, "Our ICL trainer against SB3 DQN (final stage)")]


def _table1_suite(folder: Path, s: dict, runs: dict, window: int) -> tuple[dict, list[Row], list[str]]:
    from icl_policy_node.experiments.suites import table1_run

    seeds, results, rows = s["seeds"], {}, []
    for number, text in enumerate(s["groups"]["instructions"], start=1):
        name = table1_run(number)
        result = pooled(runs, name, "final", seeds)
        totals = [runs[run_key(name, seed)].get("totals") for seed in seeds]
        oracle = [e["mean_oracle_length"] for seed in seeds
                  for e in [runs.get(run_key(name, seed), {}).get("evals", {}).get("final", {})]
                  if "mean_oracle_length" in e]
        results[str(number)] = {"instruction": text, "result": result,
                                "stages": parse_instruction(text).stages,
                                "oracle_length": float(np.mean(oracle)) if oracle else None,
                                "seconds": [t["seconds"] for t in totals if t]}
        rows.append((f"{number}. {text}", result))
    return results, rows, [_bars(folder / "table1.png", rows, "Table I: held-out success per instruction")]


BUILDERS: dict[str, Callable[..., tuple[dict, list[Row], list[str]]]] = {
    "stages": _stages_suite, "baseline": _baseline_suite, "reward-shaping": _reward_suite,
    "objects": _objects_suite, "sensitivity": _sensitivity_suite, "generalization": _generalization_suite,
    "peer": _peer_suite, "table1": _table1_suite}


def format_result(result: dict[str, Any] | None) -> str:
    """``0.853 [0.80, 0.89]`` (success with its 95 % interval), or ``not run``."""
    if not result or "ci" not in result:
        return "not run"
    return f"{result['rate']:.3f} [{result['ci'][0]:.2f}, {result['ci'][1]:.2f}]"


def table(summary: dict[str, Any], rows: list[Row]) -> str:
    """The suite's markdown table."""
    budget = summary["budget"]
    lines = [f"# {summary['suite']}: {summary['title']} ({summary['paper_figures']})", "",
             f"Budget `{budget['name']}` ({budget['note']}); seeds {summary['seeds']}; code version "
             f"`{summary['code_version']}`; evaluation: {budget['eval_episodes']} held-out episodes per seed, step "
             f"limit {budget['eval_maxtime']}.", "",
             "| variant | success [95 % Wilson, seeds pooled] | per seed | SPL | mean length "
             "| episodes the run played (mean) |",
             "|---|---|---|---|---|---|"]
    for label, result in rows:
        if not result or "ci" not in result:
            lines.append(f"| {label} | not run | | | | |")
            continue
        per_seed = ", ".join(f"{v:.2f}" for v in result.get("per_seed", []))
        spl = f"{result['spl']:.3f}" if "spl" in result else ""
        length = f"{result['mean_length']:.1f}" if "mean_length" in result else ""
        played = f"{result['played_mean']:.0f}" if result.get("played_mean") is not None else ""
        lines.append(f"| {label} | {format_result(result)} | {per_seed} | {spl} | {length} | {played} |")
    failed = [f"- `{key}`: {run['error']}" for key, run in summary["runs"].items() if run.get("status") == "failed"]
    if failed:
        lines += ["", "Failed runs:", *failed]
    if summary["pending"]:
        lines += ["", "Not measured by this suite yet: " + "; ".join(summary["pending"]) + "."]
    return "\n".join(lines) + "\n"


def write_outputs(folder: Path, header: dict[str, Any], plan: Any, outcomes: dict[str, Outcome]) -> dict[str, Any]:
    """Read every run back, then write ``summary.json``, the figures and ``table.md``; returns the summary."""
    keys = [run_key(spec.name, seed) for seed in header["seeds"] for spec in plan.specs]
    runs = {key: read_run(folder, key, outcomes.get(key)) for key in keys}
    summary = {**header, "runs": runs}
    results, rows, figures = BUILDERS[header["suite"]](folder, summary, runs, header["budget"]["success_window"])
    summary.update(results=results, figures=figures, table="table.md",
                   failed=[key for key, run in runs.items() if run.get("status") == "failed"])
    (folder / "table.md").write_text(table(summary, rows))
    write_text_atomically(folder / "summary.json", json.dumps(summary, indent=2, default=str))
    return summary
