"""Training speed of the default preset against the previous way, each pair measured in one run.

* ``env_steps_per_s``: the in-process backend of the kitchen stepped with seeded random actions
  (``--steps`` steps, 8 environments, stage-1 plan): ``cached`` (the trainer's path: features looked
  up per state key, after one warm-up pass) against ``render_encode`` (every step renders the frame
  and runs the sim CNN on it).
* ``dqn_updates_per_s``: Double-DQN updates of the full MDQN (5 actions): ``previous`` (batch 128,
  one float32 online forward over s and s' with autograd through both halves, ``unique(dim=0)``)
  against ``default`` (the preset's batch and update: one graph for Q(s, .) only, row-hash unique,
  bfloat16 autocast where native, its target update), in rounds that alternate the two; medians.
* ``distinct_states``: the default update on *replayed* minibatches (rows drawn with replacement
  from the kitchen's own transitions under random actions, as a replay buffer holds them: states
  repeat) forwarding each distinct (state, instruction) once and gathering, against forwarding
  every row (``row_by_row``); with the batches' distinct share; alternating rounds, medians.
* ``update_precision``: the default preset's update at its batch in float32 against bfloat16
  autocast forced on (``native_bfloat16`` says whether this CPU has bfloat16 kernels; the trainer
  uses bfloat16 only where it does), and ``update_threads``: the default update with one torch
  thread against one per CPU; both in alternating rounds, medians.
* ``learning`` (``--learning EPISODES``): env steps per second of a stage-1 run ("find the bread",
  no greedy checks) that learns, with the previous preset and update against the default preset.
* ``stages`` (``--stages``): wall time until each stage of the paper's example reaches greedy
  held-out success >= 0.95 (``icl evaluate`` of the stage's checkpoint on 150 held-out episodes),
  one full training run each way, the same pretrained encoder for both.

One torch thread (``--threads``) for the update cases and the default's runs; the previous way's
runs use one thread, as it did. The JSON (bench/results/train.json) records the load average
before and after each case: only numbers measured on an idle machine compare.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from torch.nn import functional as F

from icl_bringup.core.bench import Figure, load_average, write_result
from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.core.devices import native_bfloat16
from icl_policy_node.core.encoders import SimCNN, build_encoder
from icl_policy_node.core.model import MultimodalQNetwork, build_q_network, distinct_states
from icl_policy_node.core.train_config import TrainConfig, preset
from icl_policy_node.training import dqn as dqn_module, trainer as trainer_module
from icl_policy_node.training.dqn import DQNLearner, double_dqn_targets
from icl_policy_node.training.evaluate import evaluate
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.training.pretrain import pretrain_sim_encoder, save_encoder
from icl_policy_node.training.replay_buffer import Batch
from icl_policy_node.training.training_run import start_run

RESULT = Path(__file__).resolve().parent / "results" / "train.json"
#: The default preset's values before the speed and stability work (the "previous way"):
#: the update, the target, one torch thread, no guide, retries or failed starts, checks played to
#: ``maxtime`` and decided on their first 100 episodes, epsilon decaying over 20 % of a stage. (That
#: the budget counts the checks' episodes holds both ways.)
PREVIOUS_DEFAULT: dict[str, Any] = {"optimisation.batch_size": 128, "optimisation.updates_per_step": 0.25, "dqn.target_tau": 0.0,
                                    "dqn.target_sync_updates": 250, "optimisation.bf16_updates": False, "optimisation.learning_rate_drop": 1.0,
                                    "run.torch_threads": 1, "exploration.guide_fraction": 0.0, "curriculum.stage_retries": 0,
                                    "checks.cycle_stop": False, "checks.confirm_episodes": 0, "dqn.advantage_alpha": 0.0,
                                    "exploration.failed_start_fraction": 0.0, "exploration.epsilon_decay_fraction": 0.2,
                                    "dqn.policy_network": "online"}


def step_rate(backend: InProcessBackend, actions: np.ndarray, encode_every_step: bool) -> float:
    """Environment steps per second over ``actions`` (n_steps x n_envs)."""
    plan = parse_instruction("find the bread")
    for env in range(backend.n_envs):
        backend.reset(env, plan, env)
    start = time.perf_counter()
    for row in actions:
        for env, action in enumerate(row):
            result = backend.step(env, int(action))
            if encode_every_step:
                world = backend.layouts[backend.layout].world
                backend.encoder.encode(np.array(world.render_state(backend.episodes[env].state))[None])
            if result.terminated:
                backend.reset(env, plan, env)
    return actions.size / (time.perf_counter() - start)


class PreviousLearner(DQNLearner):
    """The update as it was before the speed work (same math, float32, hard target sync)."""

    def td_loss(self, batch: Batch) -> torch.Tensor:
        """One online forward over s and s' (autograd through both halves) and one target forward."""
        features, next_features, tokens = map(torch.from_numpy, (batch.features, batch.next_features, batch.tokens))
        both = _previous_forward(self.online, torch.cat([features, next_features]), torch.cat([tokens, tokens]))
        q, next_q_online = both[: len(features)], both[len(features):].detach()
        with torch.no_grad():
            targets = double_dqn_targets(torch.from_numpy(batch.rewards), torch.from_numpy(batch.discounts),
                                         next_q_online, _previous_forward(self.target, next_features, tokens))
        chosen = q.gather(1, torch.from_numpy(batch.actions).unsqueeze(1)).squeeze(1)
        return F.smooth_l1_loss(chosen, targets)


def _previous_forward(network: MultimodalQNetwork, features: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
    unique, inverse = torch.unique(tokens, dim=0, return_inverse=True)
    return network.q_from_text(features, network.encode_text(unique)[inverse])


class RowByRowLearner(DQNLearner):
    """The default update forwarding every minibatch row, repeated states included."""

    def td_loss(self, batch: Batch) -> torch.Tensor:
        gathered = dqn_module.split_distinct_states
        dqn_module.split_distinct_states = lambda states, tokens: (torch.arange(len(states)), len(tokens),
                                                                   len(tokens), torch.arange(len(states)))
        try:
            return super().td_loss(batch)
        finally:
            dqn_module.split_distinct_states = gathered


def replayed_batches(backend: InProcessBackend, actions: np.ndarray, size: int, count: int) -> list[Batch]:
    """``count`` minibatches of ``size`` rows drawn with replacement from the kitchen's transitions
    under ``actions`` (n_steps x n_envs, stage-1 plan), the instructions and the rest of
    :func:`random_batch`'s."""
    plan = parse_instruction("find the bread")
    features = [backend.reset(env, plan, env)[0] for env in range(backend.n_envs)]
    states, next_states = [], []
    for row in actions:
        for env, action in enumerate(row):
            result = backend.step(env, int(action))
            states.append(features[env])
            next_states.append(result.features)
            features[env] = backend.reset(env, plan, env)[0] if result.terminated else result.features
    states_array, next_array = np.stack(states), np.stack(next_states)
    rng = np.random.default_rng(0)
    batches = []
    for _ in range(count):
        rows = rng.integers(0, len(states), size)
        batches.append(dataclasses.replace(random_batch(rng, size), features=states_array[rows],
                                           next_features=next_array[rows]))
    return batches


def distinct_share(batches: list[Batch]) -> float:
    """The mean share of distinct (state, instruction) rows in ``batches``' states."""
    shares = [len(distinct_states(torch.from_numpy(b.features), torch.from_numpy(b.tokens))[0]) / len(b.tokens)
              for b in batches]
    return float(np.mean(shares))


@contextmanager
def previous_update(previous: bool) -> Iterator[None]:
    """Within the block, the trainer builds :class:`PreviousLearner` (``previous``) or the current one."""
    built = trainer_module.DQNLearner
    trainer_module.DQNLearner = PreviousLearner if previous else DQNLearner
    try:
        yield
    finally:
        trainer_module.DQNLearner = built


def random_batch(rng: np.random.Generator, size: int) -> Batch:
    """A minibatch of random features, 3 distinct instructions, 5 actions."""
    tokens = rng.integers(1, 40, (3, 16))
    tokens[:, 12:] = 0
    return Batch(rng.normal(size=(size, 128)).astype(np.float32), tokens[rng.integers(0, 3, size)],
                 rng.integers(0, 5, size), rng.normal(size=size).astype(np.float32),
                 rng.normal(size=(size, 128)).astype(np.float32), np.full(size, 0.9, dtype=np.float32))


def make_learner(config: TrainConfig, previous: bool, learner: type[DQNLearner] = DQNLearner) -> DQNLearner:
    """The learner of ``config`` (5 actions, random embeddings), the previous or the current update
    (of class ``learner``)."""
    network = build_q_network(128, np.random.default_rng(0).normal(size=(40, 50)).astype(np.float32), 5)
    if previous:
        return PreviousLearner(network, config.optimisation.optimizer, config.optimisation.learning_rate, config.optimisation.grad_clip,
                               config.dqn.target_sync_updates)
    return learner(network, config.optimisation.optimizer, config.optimisation.learning_rate, config.optimisation.grad_clip, config.dqn.target_sync_updates,
                   target_tau=config.dqn.target_tau, bf16=config.optimisation.bf16_updates)


def update_rates(configs: dict[str, tuple[TrainConfig, bool]], updates: int, rounds: int) -> dict[str, float]:
    """Median updates/s per case over ``rounds`` alternating rounds of ``updates`` updates each."""
    return time_updates({name: (make_learner(config, previous), config.optimisation.batch_size, 1)
                         for name, (config, previous) in configs.items()}, updates, rounds)


def time_updates(cases: dict[str, tuple[DQNLearner, int, int]], updates: int, rounds: int,
                 batches: list[Batch] | None = None) -> dict[str, float]:
    """Median updates/s per case (learner, batch size, torch threads) over alternating rounds, on
    four ``batches`` (default: :func:`random_batch` ones of each case's size)."""
    rng = np.random.default_rng(0)
    batches = {name: batches or [random_batch(rng, size) for _ in range(4)] for name, (_, size, _) in cases.items()}
    times: dict[str, list[float]] = {name: [] for name in cases}
    threads = torch.get_num_threads()
    try:
        for warm_up in (True,) + (False,) * rounds:  # warm-up: allocations, oneDNN primitives
            for name, (learner, _, case_threads) in cases.items():
                torch.set_num_threads(case_threads)
                start = time.perf_counter()
                for batch in batches[name] if warm_up else (batches[name][i % 4] for i in range(updates)):
                    learner.update(batch)
                if not warm_up:
                    times[name].append(updates / (time.perf_counter() - start))
    finally:
        torch.set_num_threads(threads)
    return {name: statistics.median(rates) for name, rates in times.items()}


def forced_precision_learner(config: TrainConfig, bf16: bool) -> DQNLearner:
    """The default update with bfloat16 autocast forced on or off, whatever this CPU has."""
    learner = make_learner(config, previous=False)
    learner.bf16 = bf16
    return learner


def learning_rate_case(config: TrainConfig, previous: bool, episodes: int, folder: Path) -> dict[str, float]:
    """Env steps/s of a stage-1 run of ``episodes`` episodes that learns (no greedy checks)."""
    config = config.replace(**{"task.instruction": "find the bread", "curriculum.stage_episodes": episodes, "curriculum.min_stage_episodes": episodes, "run.runs_dir": str(folder), "run.exp_name": "previous" if previous else "default"})
    with previous_update(previous):
        (stage,) = start_run(config, show_progress=False).stages
    return {"env_steps": stage["env_steps"], "seconds": stage["seconds"],
            "env_steps_per_s": round(stage["env_steps"] / stage["seconds"], 1),
            "updates": int(stage["env_steps"] * config.optimisation.updates_per_step)}


def stages_case(config: TrainConfig, previous: bool, folder: Path, pretrain_seconds: float) -> dict[str, Any]:
    """One full run of the paper's example; per stage its attempts, env steps/s (training and
    checks), wall time (pretraining included) and the greedy held-out success of its checkpoint
    on 150 episodes; the time each first reached 0.95."""
    config = config.replace(**{"run.runs_dir": str(folder), "run.exp_name": "previous" if previous else "default"})
    with previous_update(previous):
        result = start_run(config, show_progress=False)
    elapsed, stages, steps_before = pretrain_seconds, [], 0
    for stage in result.stages:
        elapsed += stage["seconds"]
        report = evaluate(result.run_dir / "checkpoints" / f"stage{stage['stage']}.pt", episodes=150,
                          stage=stage["stage"])
        steps, steps_before = stage["env_steps"] - steps_before, stage["env_steps"]  # the run's count is cumulative
        stages.append({"stage": stage["stage"], "episodes": stage["episodes"],
                       "check_episodes": stage["check_episodes"], "attempts": stage["attempts"],
                       "env_steps_per_s": round(steps / stage["seconds"], 1), "wall_s": round(elapsed, 1),
                       "heldout_success": round(report.success_rate, 3),
                       "wall_s_to_0.95": round(elapsed, 1) if report.success_rate >= 0.95 else None})
    return {"run_dir": str(result.run_dir), "wall_s": round(elapsed, 1), "stages": stages}


def main(argv: list[str] | None = None) -> int:
    """Run the cases and write the JSON; 0, or exit 2 naming a bad flag."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="vector steps per env case (x 8 environments)")
    parser.add_argument("--updates", type=int, default=20, help="updates per round of an update case")
    parser.add_argument("--rounds", type=int, default=9, help="alternating rounds of the update cases")
    parser.add_argument("--learning", type=int, default=0, metavar="EPISODES",
                        help="also time a learning stage-1 run of EPISODES episodes each way")
    parser.add_argument("--stages", action="store_true", help="also time full runs of the paper's example each way")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", type=Path, default=RESULT, help="where the JSON goes")
    args = parser.parse_args(argv)
    for flag in ("steps", "updates", "rounds", "threads"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag} must be >= 1, got {getattr(args, flag)}")
    if args.learning < 0:
        parser.error(f"--learning must be >= 0 episodes, got {args.learning}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    default = preset("default").replace(**{"run.torch_threads": args.threads, "run.device": "cpu"})
    previous = default.replace(**PREVIOUS_DEFAULT)
    result: dict[str, Any] = {"run.torch_threads": args.threads}
    config = TrainConfig().replace(**{"run.n_envs": 8})
    encoder = build_encoder("sim", SimCNN().state_dict())
    actions = np.random.default_rng(0).integers(0, 3, (args.steps, config.run.n_envs))
    backend = InProcessBackend.from_config(config, encoder)
    load = load_average()
    step_rate(backend, actions, encode_every_step=False)  # warm-up: fills the feature cache
    cached = step_rate(backend, actions, encode_every_step=False)
    uncached = step_rate(backend, actions, encode_every_step=True)
    replayed = replayed_batches(backend, actions, default.optimisation.batch_size, 4)
    backend.close()
    result["env_steps_per_s"] = {"cached": round(cached), "render_encode": round(uncached),
                                 "speedup": round(cached / uncached, 1), "distinct_states": backend.cache_states()[backend.layout],
                                 "load_before_after": [load, load_average()]}
    load = load_average()
    rates = update_rates({"previous": (previous, True), "default": (default, False)}, args.updates, args.rounds)
    result["dqn_updates_per_s"] = {
        "previous": round(rates["previous"], 1), "default": round(rates["default"], 1),
        "batch_previous_default": [previous.optimisation.batch_size, default.optimisation.batch_size],
        "samples_per_s_previous_default": [round(rates["previous"] * previous.optimisation.batch_size),
                                           round(rates["default"] * default.optimisation.batch_size)],
        "speedup_samples": round(rates["default"] * default.optimisation.batch_size / (rates["previous"] * previous.optimisation.batch_size), 2),
        "load_before_after": [load, load_average()]}
    load = load_average()
    rates = time_updates({"row_by_row": (make_learner(default, False, RowByRowLearner), default.optimisation.batch_size, args.threads),
                          "distinct": (make_learner(default, False), default.optimisation.batch_size, args.threads)},
                         args.updates, args.rounds, replayed)
    result["distinct_states"] = {"updates_per_s": {name: round(rate, 1) for name, rate in rates.items()},
                                 "distinct_share": round(distinct_share(replayed), 3),
                                 "speedup": round(rates["distinct"] / rates["row_by_row"], 2),
                                 "load_before_after": [load, load_average()]}
    load = load_average()
    rates = time_updates({"float32": (forced_precision_learner(default, False), default.optimisation.batch_size, args.threads),
                          "bfloat16": (forced_precision_learner(default, True), default.optimisation.batch_size, args.threads)},
                         args.updates, args.rounds)
    native = native_bfloat16(torch.device("cpu"))
    result["update_precision"] = {
        "native_bfloat16": native, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "batch": default.optimisation.batch_size, "samples_per_s": {name: round(rate * default.optimisation.batch_size) for name, rate in rates.items()},
        "trainer_uses": "bfloat16" if native else "float32",
        "load_before_after": [load, load_average()]}
    load = load_average()
    cpus = os.cpu_count() or 1
    rates = time_updates({"1": (make_learner(default, False), default.optimisation.batch_size, 1),
                          str(cpus): (make_learner(default, False), default.optimisation.batch_size, cpus)}, args.updates, args.rounds)
    result["update_threads"] = {"updates_per_s": {threads: round(rate, 1) for threads, rate in rates.items()},
                                "speedup": round(rates[str(cpus)] / rates["1"], 2),
                                "load_before_after": [load, load_average()]}
    with tempfile.TemporaryDirectory() as folder:
        encoder_path = Path(folder) / "encoder_sim.pt"
        started = time.perf_counter()
        if args.learning or args.stages:
            pretrained = pretrain_sim_encoder(default.task.layout, default.task.image_size, default.encoder.pretrain_frames,
                                              default.encoder.pretrain_epochs, default.seed)
            save_encoder(encoder_path, pretrained, default.task.layout)
        pretrain_seconds = time.perf_counter() - started
        default, previous = (c.replace(**{"encoder.weights": str(encoder_path)}) for c in (default, previous))
        if args.learning:
            load = load_average()
            result["learning"] = {name: learning_rate_case(config, name == "previous", args.learning, Path(folder))
                                  for name, config in (("previous", previous), ("default", default))}
            result["learning"]["load_before_after"] = [load, load_average()]
        if args.stages:
            load = load_average()
            result["stages"] = {"pretrain_s": round(pretrain_seconds, 1)} | {
                name: stages_case(config, name == "previous", Path(folder), pretrain_seconds)
                for name, config in (("previous", previous), ("default", default))}
            result["stages"]["load_before_after"] = [load, load_average()]
    updates = result["dqn_updates_per_s"]
    headline = [Figure("env steps/s with the feature cache", result["env_steps_per_s"]["cached"], "steps/s",
                       "rendering + encoding every step", result["env_steps_per_s"]["render_encode"]),
                Figure("DQN update samples/s, default preset", updates["samples_per_s_previous_default"][1],
                       "samples/s", "the previous default's update", updates["samples_per_s_previous_default"][0]),
                Figure("DQN updates/s on replayed minibatches, distinct states forwarded once",
                       result["distinct_states"]["updates_per_s"]["distinct"], "updates/s", "every row forwarded",
                       result["distinct_states"]["updates_per_s"]["row_by_row"]),
                Figure("DQN update samples/s, float32 at the default batch",
                       result["update_precision"]["samples_per_s"]["float32"], "samples/s",
                       "bfloat16 autocast (native: %s)" % result["update_precision"]["native_bfloat16"],
                       result["update_precision"]["samples_per_s"]["bfloat16"]),
                Figure(f"DQN updates/s with {cpus} torch threads", result["update_threads"]["updates_per_s"][str(cpus)],
                       "updates/s", "one thread", result["update_threads"]["updates_per_s"]["1"])]
    write_result(args.output, result, headline)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
