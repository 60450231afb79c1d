"""``icl evaluate CHECKPOINT``: greedy, seeded episodes -> success, SPL, length per object, or over a grid.

Without a grid the episodes play on one layout; with ``--layouts`` / ``--instructions`` they play a
grid over layouts and instructions.

SPL (success weighted by path length) = mean over episodes of S * L* / max(L*, L), with L* the
oracle's shortest action count from the episode's start state and L the agent's. By default the
episodes start from the held-out start poses, which training never used: ``episodes`` of them drawn
with seeds, or with ``--every-start`` each (object, start pose) of the set once, which for a greedy
policy in this deterministic world is the set's exact success, with no sampling error.

The grid (:func:`evaluate_grid`) plays ``episodes_per_layout`` episodes in each layout, round-robin
over the instructions the layout has every object of (one count over all layouts: 20 layouts x 10
episodes are 200 episodes cycling through the instructions); a (layout, instruction) cell whose layout lacks an
object of the instruction is skipped and reported. Each episode falls in one split: **held-out
layout** (a layout the checkpoint did not train in, whatever its pair), **held-out pair** (a
training layout, an (object, receptacle) pair the run's config held out of training) or
**in-distribution** (the rest).
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple, Sequence

import numpy as np
import torch

from icl_common.core.atomic_files import write_text_atomically
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_instruction_node.core.templates import Pair, load_instructions, pair_name, pair_of
from icl_sim_node.core.episode import START_SETS
from icl_sim_node.core.layouts import get_layout, parse_layouts
from icl_sim_node.core.world import Pose

from icl_policy_node.training.history_backend import with_feature_history
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.training.backend import EnvBackend
from icl_policy_node.core.checkpoint import CheckpointError
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.curriculum import heldout_pairs, resolve_objects, training_layouts
from icl_policy_node.core.loop_guard import LoopGuard
from icl_policy_node.core.policy import Policy
from icl_policy_node.training.rollout import Episode, Rollout
from icl_policy_node.training.stats import spl_term, wilson_interval

#: The splits of a grid's episodes, in table order (see the module docstring).
IN_DISTRIBUTION, HELDOUT_PAIR, HELDOUT_LAYOUT = "in-distribution", "held-out pair", "held-out layout"
SPLITS: tuple[str, ...] = (IN_DISTRIBUTION, HELDOUT_PAIR, HELDOUT_LAYOUT)


class EpisodeResult(NamedTuple):
    """One greedy episode: success, its SPL term, the agent's and the oracle's action counts, and
    whether it failed on a wrong action (a pick, place or pour the plan does not make) rather than
    succeeding or running out of steps."""

    success: bool
    spl: float
    length: int
    oracle_length: int
    failed: bool


@dataclass(frozen=True)
class EvaluationReport:
    """Results of :func:`evaluate`; ``per_object`` maps object -> the summary row of its episodes
    (:meth:`GridReport.summary`'s: episodes, successes, success_rate, success_ci, spl, mean_length,
    failure_rate); ``failure_rate``: the share of episodes ended by a wrong action (see
    :class:`EpisodeResult`), the rest of the failures ran out of steps."""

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
    failure_rate: float
    per_object: dict[str, dict[str, Any]]
    loop_guard: bool = False  # the policy acted through a LoopGuard (not plain greedy)
    every_start: bool = False  # each (object, start pose) of the set once, not seeded draws

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return asdict(self)

    def _stage_line(self) -> str:
        """The stage and its text; with several objects, the text with ``<object>`` for each of them."""
        if len(self.per_object) < 2:
            return f"stage {self.stage}: {self.stage_text}"
        text = self.stage_text
        for name in sorted(self.per_object, key=len, reverse=True):
            text = text.replace(name, "<object>")
        return f"stage {self.stage}: {text} (<object>: {', '.join(self.per_object)})"

    def table(self) -> str:
        """A plain-text table of the overall and per-object numbers."""
        lines = [f"{self.checkpoint} | layout {self.layout} | {'every one of the ' if self.every_start else ''}"
                 f"{self.poses} poses" + (" | loop guard" if self.loop_guard else ""),
                 self._stage_line(),
                 f"{'object':<12}{'episodes':>9}{'success':>9}{'SPL':>7}{'wrong':>7}"]
        for name, row in self.per_object.items():
            lines.append(f"{name:<12}{row['episodes']:>9.0f}{row['success_rate']:>9.3f}{row['spl']:>7.3f}"
                         f"{row['failure_rate']:>7.3f}")
        lines.append(f"{'all':<12}{self.episodes:>9d}{self.success_rate:>9.3f}{self.spl:>7.3f}"
                     f"{self.failure_rate:>7.3f}   mean length {self.mean_length:.1f}")
        return "\n".join(lines)


@dataclass(frozen=True)
class GridEpisode:
    """One episode of :func:`evaluate_grid`."""

    layout: str
    object: str
    receptacle: str
    instruction: str  # the instruction as written (its stage ``GridReport.stage`` was played)
    split: str  # one of SPLITS
    success: bool
    spl: float
    length: int
    oracle_length: int
    failed: bool  # ended by a wrong action (see EpisodeResult)


@dataclass(frozen=True)
class SkippedCell:
    """A (layout, instruction) cell not played: the layout lacks ``missing``."""

    layout: str
    instruction: str
    missing: tuple[str, ...]


@dataclass(frozen=True)
class GridReport:
    """Results of :func:`evaluate_grid`: every episode, the skipped cells, and summary rows
    (:meth:`summary`) per layout, object, receptacle and split."""

    checkpoint: str
    poses: str
    stage: int  # 1-based
    episodes_per_layout: int
    seed: int
    layouts: tuple[str, ...]
    training_layouts: tuple[str, ...]
    heldout_pairs: tuple[str, ...]  # "object:receptacle"
    instructions: tuple[str, ...]
    episodes: tuple[GridEpisode, ...]
    skipped: tuple[SkippedCell, ...]
    loop_guard: bool = False  # the policy acted through a LoopGuard (not plain greedy)

    def summary(self) -> dict[str, Any]:
        """Rows ``{episodes, successes, success_rate, success_ci (95 % Wilson), spl, mean_length,
        failure_rate}`` (``failure_rate``: ended by a wrong action, see :class:`EpisodeResult`):
        ``overall``, and ``per_split`` / ``per_layout`` / ``per_object`` / ``per_receptacle``."""
        return {"overall": _row(self.episodes),
                "per_split": {split: _row(e for e in self.episodes if e.split == split) for split in SPLITS},
                "per_layout": _rows(self.episodes, lambda e: e.layout),
                "per_object": _rows(self.episodes, lambda e: e.object),
                "per_receptacle": _rows(self.episodes, lambda e: e.receptacle)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form (lists, not tuples: it equals its own JSON read back), with the summary."""
        return {**{name: value for name, value in vars(self).items() if name not in ("episodes", "skipped")},
                **{name: list(getattr(self, name)) for name in ("layouts", "training_layouts", "heldout_pairs",
                                                                  "instructions")},
                "episodes": [asdict(e) for e in self.episodes],
                "skipped": [{**asdict(cell), "missing": list(cell.missing)} for cell in self.skipped],
                "summary": self.summary()}

    def tables(self) -> str:
        """Plain-text tables: overall and per split, per layout, per object, per receptacle."""
        summary = self.summary()
        header = (f"{self.checkpoint} | stage {self.stage} | {self.poses} poses | {len(self.layouts)} layouts x "
                  f"{self.episodes_per_layout} episodes | {len(self.instructions)} instructions | "
                  f"{len(self.skipped)} cells skipped" + (" | loop guard" if self.loop_guard else ""))
        sections = [_table("split", {"all": summary["overall"], **summary["per_split"]})]
        sections += [_table(title, summary[f"per_{title}"]) for title in ("layout", "object", "receptacle")]
        return "\n\n".join([header, *sections])


def _row(episodes: Iterable[EpisodeResult | GridEpisode]) -> dict[str, Any]:
    """One summary row of ``episodes`` (see :meth:`GridReport.summary`; also every row of an
    :class:`EvaluationReport`)."""
    items = list(episodes)
    successes = sum(e.success for e in items)
    return {"episodes": len(items), "successes": successes,
            "success_rate": successes / len(items) if items else 0.0,
            "success_ci": list(wilson_interval(successes, len(items))),
            "spl": _mean(e.spl for e in items), "mean_length": _mean(e.length for e in items),
            "failure_rate": _mean(e.failed for e in items)}


def _rows(episodes: Sequence[GridEpisode], key: Callable[[GridEpisode], str]) -> dict[str, dict[str, Any]]:
    """A summary row per value of ``key``, in order of first appearance."""
    groups: dict[str, list[GridEpisode]] = defaultdict(list)
    for episode in episodes:
        groups[key(episode)].append(episode)
    return {name: _row(items) for name, items in groups.items()}


def _table(title: str, rows: dict[str, dict[str, Any]]) -> str:
    """One plain-text table of summary rows."""
    width = max(len(title), *map(len, rows)) + 2
    lines = [f"{title:<{width}}{'episodes':>9}{'success':>9}{'95 % CI':>15}{'SPL':>7}{'length':>8}{'wrong':>7}"]
    for name, row in rows.items():
        low, high = row["success_ci"]
        lines.append(f"{name:<{width}}{row['episodes']:>9d}{row['success_rate']:>9.3f}"
                     f"{f'{low:.2f}-{high:.2f}':>15}{row['spl']:>7.3f}{row['mean_length']:>8.1f}"
                     f"{row['failure_rate']:>7.3f}")
    return "\n".join(lines)


def _evaluation_backend(policy: Policy, layout: str, poses: str) -> EnvBackend:
    """One environment in ``layout`` whose episodes start in ``poses`` and whose features are the
    policy's image input (stacked over its :attr:`~Policy.history_frames`)."""
    backend = InProcessBackend.from_config(policy.config.replace(**{"task.layout": layout}), policy.encoder, start_set=poses,
                                           n_envs=1)
    return with_feature_history(backend, policy.history_frames)


class PolicyActor:
    """A greedy :class:`Policy` acting on one plan (its actions allowed) as a rollout's actor."""

    def __init__(self, policy: Policy, plan: Plan) -> None:
        self.policy = policy
        self.allowed = np.zeros(policy.n_actions, dtype=bool)
        plan_actions = policy.allowed_actions(plan)
        self.allowed[:len(plan_actions)] = plan_actions

    @torch.inference_mode()
    def q_values(self, features: np.ndarray, tokens: np.ndarray) -> np.ndarray:
        """N x n_actions Q-values of the policy's network (its instruction encodings kept per text)."""
        image = torch.from_numpy(np.asarray(features, dtype=np.float32)).to(self.policy.device)
        return self.policy.network.q_from_text(image, self.policy.text_encodings.rows(tokens)).cpu().numpy()


def play_episode(policy: Policy, backend: EnvBackend, plan: Plan, seed: int, limit: int,
                 loop_guard: bool = False, stop_at_cycle: bool = True, start: Pose | None = None) -> EpisodeResult:
    """One greedy episode of ``plan`` (with ``loop_guard``, through a fresh :class:`LoopGuard`) in the
    backend's environment 0, from ``start`` (an in-process backend's) or else a start drawn with
    ``seed``, cut off after ``limit`` actions, played by the trainer's :class:`Rollout`.

    Without the guard the policy is frozen and memoryless, so once the episode's situation comes
    back (:class:`CycleWatch`) it would repeat itself until ``limit`` without ending; with
    ``stop_at_cycle`` it stops there and reports exactly that (length ``limit``, not ended), in
    fewer steps."""
    features, info = backend.reset(0, plan, seed, **({} if start is None else {"start": start}))
    episode = Episode(0, info.get("layout", ""), [0, None, seed], policy.tokens(plan)[0], features,
                      int(info["shortest_path_length"]), policy_guard=LoopGuard() if loop_guard else None)
    if stop_at_cycle and not loop_guard:
        episode.watch_cycles(info)
    rollout = Rollout(backend, limit, 1, 1.0, policy.encoder.feature_dim, np.random.default_rng(0))
    actor, result = PolicyActor(policy, plan), None
    while result is None:
        result = rollout.step([episode], [0], actor)[0]
    length = limit if episode.cycled else episode.steps
    return EpisodeResult(result.success, spl_term(result.success, episode.shortest, length), length,
                         episode.shortest, result.terminated and not result.success)


def _load(checkpoint_path: str | Path, episodes: int, stage: int | None, device: str) -> tuple[Policy, int]:
    """The policy and the 0-based stage to play (default: the checkpoint's); bad values are errors."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    torch.set_num_threads(1)
    policy = Policy.from_checkpoint(checkpoint_path, device)
    return policy, _stage_index(policy, stage)


def _stage_index(policy: Policy, stage: int | None) -> int:
    """The 0-based index of the 1-based ``stage`` (None: the checkpoint's); out of range is an error."""
    if stage is not None and not 1 <= stage <= policy.plan.n_stages:
        raise ValueError(f"stage {stage} out of range; this checkpoint's plan has stages 1..{policy.plan.n_stages}")
    return policy.checkpoint.stage if stage is None else stage - 1


def _training_objects(policy: Policy, config: TrainConfig) -> tuple[str, ...]:
    """The objects the checkpoint trained on (its plan's object when the config names none)."""
    return resolve_objects(config.task.objects) if config.task.objects else (policy.plan.subtasks[0].object,)


def evaluate(checkpoint_path: str | Path, episodes: int = 100, seed: int = 0, layout: str | None = None,
             poses: str = "heldout", objects: Sequence[str] | None = None, stage: int | None = None,
             maxtime: int | None = None, device: str = "auto", loop_guard: bool = False,
             every_start: bool = False) -> EvaluationReport:
    """Run ``episodes`` greedy episodes of the checkpoint (round-robin over ``objects``) on ``device``
    (with ``loop_guard``, each through a :class:`LoopGuard`); with ``every_start``, instead, one
    episode of each object from each start pose of ``poses`` (``episodes`` and ``seed`` unused).

    ``stage`` is 1-based (default: the stage the checkpoint was trained to); ``objects`` default to
    the training objects; ``layout`` and ``maxtime`` to the training config's.
    """
    (report,) = evaluate_stages(checkpoint_path, (stage,), episodes, seed, layout, poses, objects, maxtime, device,
                                loop_guard, every_start)
    return report


def evaluate_stages(checkpoint_path: str | Path, stages: Sequence[int | None], episodes: int = 100, seed: int = 0,
                    layout: str | None = None, poses: str = "heldout", objects: Sequence[str] | None = None,
                    maxtime: int | None = None, device: str = "auto", loop_guard: bool = False,
                    every_start: bool = False) -> list[EvaluationReport]:
    """:func:`evaluate` of each of ``stages`` (1-based, None: the checkpoint's), with the checkpoint
    loaded once and one backend, so the stages share its feature cache and start sampler."""
    policy, _ = _load(checkpoint_path, episodes, None, device)
    indices = [_stage_index(policy, stage) for stage in stages]
    config = policy.config.replace(**({"task.layout": layout} if layout else {}))
    names = tuple(objects) if objects else _training_objects(policy, config)
    backend = _evaluation_backend(policy, config.task.layout, poses)
    try:
        return [_evaluate_stage(policy, backend, index, names, episodes, seed, maxtime or config.task.maxtime, poses,
                                loop_guard, str(checkpoint_path), every_start) for index in indices]
    finally:
        backend.close()


def _evaluate_stage(policy: Policy, backend: EnvBackend, stage_index: int, names: Sequence[str], episodes: int,
                    seed: int, limit: int, poses: str, loop_guard: bool, checkpoint: str,
                    every_start: bool = False) -> EvaluationReport:
    """The report of ``episodes`` episodes of stage ``stage_index`` (round-robin over ``names``), or
    with ``every_start`` of one episode per object and start pose."""
    stage_plan = policy.plan.stage(stage_index)
    results: dict[str, list[EpisodeResult]] = {name: [] for name in names}
    if every_start:
        for name in names:
            plan = stage_plan.retarget(name)
            results[name] = [play_episode(policy, backend, plan, 0, limit, loop_guard, start=start)
                             for start in backend.start_poses(plan)]
    else:
        for episode in range(episodes):
            name = names[episode % len(names)]
            results[name].append(play_episode(policy, backend, stage_plan.retarget(name), seed + episode, limit,
                                              loop_guard))
    every = [item for rows in results.values() for item in rows]
    overall = _row(every)
    return EvaluationReport(checkpoint, backend.layout, poses, stage_index + 1, stage_plan.model_text, len(every),
                            overall["success_rate"], overall["spl"], overall["mean_length"],
                            _mean(r.oracle_length for r in every), overall["failure_rate"],
                            {name: _row(rows) for name, rows in results.items()}, loop_guard, every_start)


def training_split(config: TrainConfig) -> tuple[tuple[str, ...], tuple[Pair, ...]]:
    """The layouts a run trained in (its config's ``layouts`` if it has them, else ``layout``) and the
    (object, receptacle) pairs it held out (its ``heldout_pairs``, else none)."""
    return training_layouts(config), heldout_pairs(config)


def _grid_plans(policy: Policy, plans: Sequence[Plan] | None, objects: Sequence[str] | None) -> tuple[Plan, ...]:
    """The grid's plans (see :func:`evaluate_grid`); none left is a ``ValueError``."""
    if plans is None:
        return tuple(policy.plan.retarget(name) for name in objects or _training_objects(policy, policy.config))
    kept = tuple(plan for plan in plans if not objects or plan.subtasks[0].object in objects)
    if not kept:
        about = f" about {', '.join(objects)}" if objects else ""
        raise ValueError(f"no instructions{about} to evaluate")
    return kept


def _check_plans(plans: Sequence[Plan], stage_index: int, policy: Policy) -> None:
    """A ``ValueError`` naming the first plan the grid cannot play at ``stage_index``."""
    for plan in plans:
        pair_of(plan)
        if plan.n_stages <= stage_index:
            raise ValueError(f"instruction {plan.text!r} has {plan.n_stages} stage(s); stage {stage_index + 1} "
                             f"asked (choose --stage 1..{plan.n_stages})")
        needed = plan.stage(stage_index).n_actions
        if needed > policy.n_actions:
            raise ValueError(f"instruction {plan.text!r} needs {needed} actions at stage {stage_index + 1}; "
                             f"this model has {policy.n_actions}")


def _missing(plan: Plan, present: set[str]) -> tuple[str, ...]:
    """The objects ``plan`` names that are not in ``present``, in plan order."""
    names = dict.fromkeys(name for subtask in plan.subtasks for name in subtask.names)
    return tuple(name for name in names if name not in present)


def _split(layout: str, training_layouts: Sequence[str], heldout_pairs: Sequence[Pair], pair: Pair) -> str:
    """The split of an episode of ``pair`` in ``layout`` (see the module docstring)."""
    if layout not in training_layouts:
        return HELDOUT_LAYOUT
    return HELDOUT_PAIR if pair in heldout_pairs else IN_DISTRIBUTION


def _play_layout(policy: Policy, layout: str, plans: Sequence[Plan], stage_index: int, first: int, count: int,
                 seed: int, limit: int, poses: str, split: Callable[[Pair], str],
                 loop_guard: bool) -> list[GridEpisode]:
    """Episodes ``first`` .. ``first + count - 1`` of a grid, all in ``layout``, round-robin over ``plans``."""
    backend = _evaluation_backend(policy, layout, poses)
    episodes = []
    try:
        for index in range(first, first + count):
            plan = plans[index % len(plans)]
            pair = pair_of(plan)
            result = play_episode(policy, backend, plan.stage(stage_index), seed + index, limit, loop_guard)
            episodes.append(GridEpisode(layout, *pair, plan.text, split(pair), *result))
    finally:
        backend.close()
    return episodes


def evaluate_grid(checkpoint_path: str | Path, layouts: str | Sequence[str] | None = None,
                  plans: Sequence[Plan] | None = None, episodes_per_layout: int = 10, seed: int = 0,
                  stage: int | None = None, maxtime: int | None = None, device: str = "auto",
                  poses: str = "heldout", objects: Sequence[str] | None = None,
                  loop_guard: bool = False) -> GridReport:
    """Greedy episodes of the checkpoint over ``layouts`` (a ``parse_layouts`` spec or names; default:
    the training layouts) and ``plans`` (default: the checkpoint's instruction over ``objects``, else
    its training objects; given plans are kept only where their object is one of ``objects``); see
    the module docstring. Episode ``i`` of the whole grid is seeded ``seed + i``.

    ``stage`` is 1-based (default: the checkpoint's) and is played of every plan; ``maxtime`` defaults
    to the training config's. No plans, a plan the model cannot play, or a grid whose every cell is
    skipped is a ``ValueError`` naming why.
    """
    names = parse_layouts(layouts) if layouts is not None else None
    policy, stage_index = _load(checkpoint_path, episodes_per_layout, stage, device)
    plans = _grid_plans(policy, plans, objects)
    _check_plans(plans, stage_index, policy)
    trained_layouts, held_out = training_split(policy.config)
    names = names or trained_layouts
    limit = maxtime or policy.config.task.maxtime
    episodes: list[GridEpisode] = []
    skipped: list[SkippedCell] = []
    for layout_index, layout in enumerate(names):
        present = set(get_layout(layout).objects)
        lacking = [(plan, _missing(plan, present)) for plan in plans]  # not a dict: paraphrases are equal plans
        skipped += [SkippedCell(layout, plan.text, missing) for plan, missing in lacking if missing]
        playable = [plan for plan, missing in lacking if not missing]
        if playable:
            split = functools.partial(_split, layout, trained_layouts, held_out)
            episodes += _play_layout(policy, layout, playable, stage_index, layout_index * episodes_per_layout,
                                     episodes_per_layout, seed, limit, poses, split, loop_guard)
    if not episodes:
        reasons = "; ".join(f"{cell.layout} lacks {', '.join(cell.missing)}" for cell in skipped[:3])
        raise ValueError(f"every (layout, instruction) cell was skipped: {reasons}")
    return GridReport(str(checkpoint_path), poses, stage_index + 1, episodes_per_layout, seed, names,
                      trained_layouts, tuple(map(pair_name, held_out)), tuple(plan.text for plan in plans),
                      tuple(episodes), tuple(skipped), loop_guard)


def _mean(values: Any) -> float:
    items = [float(v) for v in values]
    return sum(items) / len(items) if items else 0.0


def _parser() -> argparse.ArgumentParser:
    """The ``icl evaluate`` argument parser."""
    parser = argparse.ArgumentParser(prog="icl evaluate", description=__doc__.splitlines()[0].replace("``", ""))
    parser.add_argument("checkpoint")
    parser.add_argument("--episodes", type=int, default=100,
                        help="episodes (default 100); with --layouts or --instructions: per layout")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--layout", help="layout to evaluate on (default: the training layout)")
    parser.add_argument("--layouts", help="a grid over layouts, e.g. gen:1000-1019,kitchen")
    parser.add_argument("--instructions", help="a grid over instructions: templates, paper or a file of one "
                                               "instruction a line (default: the checkpoint's)")
    parser.add_argument("--poses", default="heldout", choices=START_SETS, help="start poses (default: held out)")
    parser.add_argument("--objects", help="objects to evaluate, e.g. 'bowl,bread' or 9 (default: training objects); "
                                          "with --instructions: keep the instructions about these objects")
    parser.add_argument("--stage", type=int, help="1-based curriculum stage (default: the checkpoint's)")
    parser.add_argument("--maxtime", type=int, help="step limit (default: the training config's)")
    parser.add_argument("--device", default="auto", help="where the networks run: auto (a GPU if present), cpu or cuda")
    parser.add_argument("--loop-guard", action="store_true",
                        help="act through the loop guard (no repeated action on a view seen before while an "
                             "untried one is left; docs/learning.md) instead of plain greedy")
    parser.add_argument("--every-start", action="store_true",
                        help="one episode of each object from each start pose of --poses instead of --episodes "
                             "seeded draws: the exact success on those poses (not with a grid)")
    parser.add_argument("--json", metavar="PATH", help="also write the JSON report to PATH")
    return parser


def _report(args: argparse.Namespace) -> EvaluationReport | GridReport:
    """The report the arguments ask for: :func:`evaluate`, or :func:`evaluate_grid` with a grid flag."""
    if args.layout is not None and args.layouts is not None:
        raise ValueError("--layout and --layouts exclude each other; list every layout in --layouts")
    objects = resolve_objects(args.objects) if args.objects else None
    if args.layouts is None and args.instructions is None:
        return evaluate(args.checkpoint, args.episodes, args.seed, args.layout, args.poses, objects,
                        args.stage, args.maxtime, args.device, args.loop_guard, args.every_start)
    if args.every_start:
        raise ValueError("--every-start works on one layout and the checkpoint's instruction; "
                         "drop --layouts / --instructions, or --every-start")
    plans = None if args.instructions is None else load_instructions(args.instructions)
    layouts = args.layout if args.layouts is None else args.layouts
    return evaluate_grid(args.checkpoint, layouts, plans, args.episodes, args.seed, args.stage, args.maxtime,
                         args.device, args.poses, objects, args.loop_guard)


def main(argv: Sequence[str] | None = None) -> int:
    """``icl evaluate CHECKPOINT [--episodes N] [--poses heldout|train|all] [--layouts SPEC]
    [--instructions templates|paper|FILE] ...``; prints the tables (and, without a grid, the JSON)."""
    args = _parser().parse_args(argv)
    try:
        report = _report(args)
    except (CheckpointError, InstructionError, ValueError) as error:
        print(f"icl evaluate: {error}", file=sys.stderr)
        return 2
    text = json.dumps(report.to_dict(), indent=2)
    if args.json:
        write_text_atomically(Path(args.json), text)
    if isinstance(report, GridReport):
        print(report.tables())
    else:
        print(report.table())
        print(text)
    return 0
