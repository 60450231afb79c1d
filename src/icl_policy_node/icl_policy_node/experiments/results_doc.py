"""``docs/results.md``, generated from the suites' ``summary.json`` files: each claim of the paper,
our measured result (seeds, intervals, budget) and a verdict by the rule of
:data:`icl_policy_node.training.stats.VERDICT_RULES`. A suite without a summary at the standard or
paper budget is listed as not run: no number is shown that no run produced.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from icl_policy_node.training.stats import (INCONCLUSIVE, VERDICT_RULES, compare_verdict, speed_verdict,
                                            threshold_verdict)
from icl_policy_node.experiments.report import format_result

#: An absolute claim ("the agent learns / keeps / handles the task") holds at this held-out success.
LEARNED = 0.8
EVIDENCE_BUDGETS = ("paper", "standard")


@dataclass(frozen=True)
class Claim:
    """One statement of the paper, the suite that tests it and how its verdict is computed."""

    suite: str
    figure: str
    quote: str
    judge: Callable[[dict[str, Any]], tuple[str, str]]  # summary -> (measured, verdict)
    note: str = ""  # how the suite tests it, where that is not obvious



def _training_time(summary: dict[str, Any]) -> str:
    """The mean training seconds of a suite's finished runs, and how many there are."""
    seconds = [run["totals"]["seconds"] for run in summary.get("runs", {}).values() if run.get("totals")]
    return f"{sum(seconds) / len(seconds):.0f} s ({len(seconds)} runs)" if seconds else "–"

def _stage4(s: dict) -> tuple[str, str]:
    result = s["results"]["after"]["4"]["4"]
    return f"stage 4 held-out success {format_result(result)}", _threshold(result)


def _threshold(result: dict | None) -> str:
    return threshold_verdict(result, LEARNED) if result else INCONCLUSIVE


def _compare(a: dict | None, b: dict | None) -> str:
    return compare_verdict(a, b) if a and b else INCONCLUSIVE


def _worst(verdicts: list[str]) -> str:
    for verdict in ("does not hold", INCONCLUSIVE):
        if verdict in verdicts:
            return verdict
    return "holds"


def _baseline(s: dict) -> tuple[str, str]:
    parts, verdicts = [], []
    for key, entry in s["results"].items():
        parts.append(f"{key}: ICL {format_result(entry['icl'])} vs no curriculum {format_result(entry['scratch'])} "
                     f"(episodes played {entry['played']['icl']} vs {entry['played']['scratch']})")
        verdicts.append(_compare(entry["icl"], entry["scratch"]))
    return "; ".join(parts) + f" — per stage: {', '.join(verdicts)}", _worst(verdicts)


def _forgetting(shaping: str | None) -> Callable[[dict], tuple[str, str]]:
    def judge(s: dict) -> tuple[str, str]:
        after = s["results"][shaping]["after"] if shaping else s["results"]["after"]
        results = [after["4"][str(j)] for j in (1, 2, 3)]
        text = ", ".join(f"stage {j} {format_result(r)}" for j, r in zip((1, 2, 3), results))
        return f"after stage 4, success on the earlier stages' texts: {text}", _worst([_threshold(r) for r in results])
    return judge


def _shaping(s: dict) -> tuple[str, str]:
    positive, neutral = (s["results"][k]["after"]["4"]["4"] for k in ("positive", "neutral"))
    episodes = {k: s["results"][k]["stage2_episodes"] for k in ("positive", "neutral")}
    return (f"stage-2 episodes to pass (per seed): positive {episodes['positive']}, neutral {episodes['neutral']}; "
            f"stage 4 success positive {format_result(positive)} vs neutral {format_result(neutral)}"), \
        speed_verdict(episodes["positive"], episodes["neutral"])


def _objects(s: dict) -> tuple[str, str]:
    few, many = s["groups"]["few"], s["groups"]["many"]
    result = s["results"][many]
    return f"{few} {format_result(s['results'][few])}, {many} {format_result(result)}", _threshold(result)


def _panel(panel: str, better: str, worse: str, speed: bool = False) -> Callable[[dict], tuple[str, str]]:
    """``better`` beats ``worse`` in held-out success, or (``speed``) in stage-2 episodes to pass."""
    def judge(s: dict) -> tuple[str, str]:
        entries = s["results"][panel]
        text = ", ".join(f"{panel} {value}: {format_result(entry)} (stage-2 episodes {entry.get('stage2_episodes')})"
                         for value, entry in entries.items())
        if speed:
            return text, speed_verdict(entries[better]["stage2_episodes"], entries[worse]["stage2_episodes"])
        return text, _compare(entries[better] if "ci" in entries[better] else None,
                              entries[worse] if "ci" in entries[worse] else None)
    return judge


def _scaling(s: dict) -> tuple[str, str]:
    entries = s["results"]["reward scaling"]
    best = entries["incremental"] if "ci" in entries["incremental"] else None
    verdicts = [_compare(best, entries[o] if "ci" in entries[o] else None) for o in ("norm", "div10")]
    return ", ".join(f"{k}: {format_result(v)}" for k, v in entries.items()), _worst(verdicts)


def _generalization(s: dict) -> tuple[str, str]:
    r = s["results"]
    layouts = [(k, v) for k, v in r.items() if k.startswith("layout_")]
    phrasings = r["phrasings"]
    text = (f"held-out poses {format_result(r['heldout_poses'])}; "
            + "; ".join(f"{k.removeprefix('layout_')} {format_result(v)}" for k, v in layouts)
            + f"; unseen phrasings: {phrasings['parsed_to_trained_plan']} of {phrasings['of']} parse to the trained "
              "plan (the MDQN reads the plan's canonical text, so those behave exactly as the canonical one); "
              "held-out (object, receptacle) pairs and generated layouts are not measured by this suite")
    return text, _worst([_threshold(v) for _, v in layouts])


def _peer(s: dict) -> tuple[str, str]:
    r = s["results"]
    reached = "; ".join(f"seed {seed}: {t['env_steps']} of our {t['target_env_steps']} env steps in {t['seconds']} s"
                        f"{' (stopped at its time cap)' if t['capped'] else ''}, {t['wall_time_env_steps']} at our "
                        f"wall time {t['our_seconds']} s" for seed, t in zip(s["seeds"], r["sb3_totals"]) if t)
    text = (f"ours {format_result(r['ours'])}; SB3 DQN at our wall time {format_result(r['sb3_equal_wall_time'])}, "
            f"at our env steps {format_result(r['sb3_equal_env_steps'])} ({reached})")
    return text, _worst([_compare(r["ours"], r["sb3_equal_wall_time"]), _compare(r["ours"], r["sb3_equal_env_steps"])])


CLAIMS: tuple[Claim, ...] = (
    Claim("stages", "Fig. 5", "Despite this difficulty, the agent demonstrated the capability to learn and execute "
          "meaningful instructions, such as \"find the bread, take it, go to the fridge, and place the bread inside\".",
          _stage4),
    Claim("baseline", "Fig. 6", "Without curriculum learning, the agent struggles to learn how to accomplish the task "
          "described in human instructions, highlighting the importance of providing a structured learning framework",
          _baseline),
    Claim("stages", "conclusion", "We also observed that our curriculum along with the incremental reward design can "
          "help assist in mitigating the risk of catastrophic forgetting", _forgetting(None),
          f"After stage 4, every earlier stage's text must still reach a held-out success of {LEARNED}."),
    Claim("reward-shaping", "Fig. 7", "the utilization of positive reward only slightly enhances learning convergence "
          "compared to neutral reward.", _shaping),
    Claim("reward-shaping", "Sec. V-B", "This strategy is particularly effective in mitigating catastrophic forgetting "
          "by encouraging the retention of existing knowledge and skills", _forgetting("positive")),
    Claim("objects", "Figs. 8-9", "Despite the increased complexity of handling a broader range of objects, the "
          "learning curves indicate that our agent maintains its ability to accomplish tasks effectively.", _objects),
    Claim("sensitivity", "Fig. 10", "increasing the agent's step limit (maxtime) resulted in better performance",
          _panel("maxtime", "400", "100")),
    Claim("sensitivity", "Fig. 10", "Reducing epsilon resulted in improved results in term of learning speed",
          _panel("epsilon", "0.5", "0.9", speed=True)),
    Claim("sensitivity", "Fig. 10", "utilizing reward incremental, which adds positive rewards for task completion, "
          "significantly outperformed other reward scaling methods", _scaling),
    Claim("generalization", "abstract", "equips mobile robots with the generalization capability required for "
          "navigating through dynamic indoor environments", _generalization),
    Claim("peer", "abstract", "robots trained with our ICL-enhanced DRL framework outperform those trained without "
          "curriculum learning", _peer, "Tested against a standard DQN without curriculum: Stable-Baselines3's, on the "
          "same gymnasium env, budget and final stage."),
)


def find_summaries(root: Path, evidence: tuple[str, ...] = EVIDENCE_BUDGETS) -> dict[str, dict[str, Any]]:
    """Per suite, the summary with evidence: the first of ``evidence`` budgets that has one (newest
    first); summaries of other budgets (quick) rank last and are only listed."""
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(root.glob("*/summary.json"), key=lambda p: p.stat().st_mtime, reverse=True):
        summary = json.loads(path.read_text())
        rank = evidence.index(summary["budget"]["name"]) if summary["budget"]["name"] in evidence else len(evidence)
        current = found.get(summary["suite"])
        if current is None or rank < current["_rank"]:
            found[summary["suite"]] = {**summary, "_rank": rank, "_path": str(path)}
    return found


def render(root: Path, evidence: tuple[str, ...] = EVIDENCE_BUDGETS) -> str:
    """The text of docs/results.md (verdicts from the ``evidence`` budgets' summaries only)."""
    from icl_policy_node.experiments.suites import SUITES

    summaries = find_summaries(root, evidence)
    lines = ["# Results: the paper's claims tested", "",
             "Generated by `icl experiments report` from `results/*/summary.json`; do not edit by hand. "
             "How the suites run: docs/experiments.md.", "", "## Verdict rule", "",
             f"{VERDICT_RULES} The threshold of the absolute claims is a held-out success of {LEARNED}.", "",
             "## Suites", "",
             "| suite | figures | budget | seeds | code version | training time per run (mean; runs) |",
             "|---|---|---|---|---|---|"]
    for name, suite in SUITES.items():
        s = summaries.get(name)
        if s is None or s["_rank"] >= len(evidence):
            note = f"only at `{s['budget']['name']}` (no evidence)" if s else "not run"
            lines.append(f"| {name} | {suite.figures} | {note} | | | |")
        else:
            lines.append(f"| {name} | {suite.figures} | `{s['budget']['name']}` | {len(s['seeds'])} | "
                         f"`{s['code_version']}` | {_training_time(s)} |")
    lines += ["", "The training time is each run's own (trainer loop, from its last checkpoint; the encoder's "
              "pretraining and the evaluations are not in it), so it does not depend on how often a suite was "
              "invoked or how many runs shared the machine.", "", "## Claims", ""]
    for claim in CLAIMS:
        s = summaries.get(claim.suite)
        lines += [f"### {claim.figure} ({claim.suite})", "", f"> {claim.quote}", ""]
        lines += [claim.note, ""] if claim.note else []
        if s is None or s["_rank"] >= len(evidence):
            lines += [f"**Not run yet** at the standard budget: `icl experiments run {claim.suite} --budget standard`.",
                      ""]
            continue
        measured, verdict = claim.judge(s)
        failed = f" Failed runs: {', '.join(s['failed'])}." if s.get("failed") else ""
        lines += [f"Measured (budget `{s['budget']['name']}`, seeds {s['seeds']}, {s['budget']['eval_episodes']} "
                  f"held-out episodes per seed, 95 % Wilson intervals): {measured}.{failed}", "",
                  f"**Verdict: {verdict}.** Table and figures: `{Path(s['_path']).parent}/`.", ""]
    return "\n".join(lines)
