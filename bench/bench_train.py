"""Training speed: environment steps with the frozen-feature cache against rendering and encoding
every step, and DQN updates with the fused Adam step against torch's default one (same run).

Env cases step the in-process backend of the kitchen with seeded random actions (``--steps`` steps,
8 environments, stage-1 plan): ``cached`` (the trainer's path: features looked up per state key,
after one warm-up pass over the same action sequence) and baseline ``render_encode`` (every step
renders the camera frame and runs the sim CNN on it, what a trainer without the cache would do).
Update cases time ``--updates`` Double-DQN updates of the full MDQN (batch 128, 5 actions) with
``fused`` Adam (the trainer's) and baseline ``default`` Adam. One torch thread, as in training.
Writes bench/results/train.json.
"""
from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from icl_instruction_node.parser import parse_instruction
from icl_policy_node.backend import InProcessBackend
from icl_policy_node.config import TrainConfig
from icl_policy_node.dqn import DQNLearner
from icl_policy_node.encoders import SimCNN, build_encoder
from icl_policy_node.model import build_q_network
from icl_policy_node.replay import Batch

RESULT = Path(__file__).resolve().parent / "results" / "train.json"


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
                backend.cache.encoder.encode(np.array(backend.world.render_state(backend.states[env]))[None])
            if result.terminated:
                backend.reset(env, plan, env)
    return actions.size / (time.perf_counter() - start)


def update_rate(fused: bool, updates: int) -> float:
    """Double-DQN updates per second with fused or default Adam."""
    rng = np.random.default_rng(0)
    network = build_q_network(128, rng.normal(size=(40, 50)).astype(np.float32), 5)
    learner = DQNLearner(network, "adam", 5e-4)
    learner.optimizer = torch.optim.Adam(network.parameters(), lr=5e-4, fused=fused)
    size = 128
    tokens = rng.integers(1, 40, (9, 16))[rng.integers(0, 9, size)]
    batch = Batch(rng.normal(size=(size, 128)).astype(np.float32), tokens, rng.integers(0, 5, size),
                  rng.normal(size=size).astype(np.float32), rng.normal(size=(size, 128)).astype(np.float32),
                  np.full(size, 0.9, dtype=np.float32))
    learner.update(batch)
    start = time.perf_counter()
    for _ in range(updates):
        learner.update(batch)
    return updates / (time.perf_counter() - start)


def main() -> None:
    """Run the cases and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="vector steps per env case (x 8 environments)")
    parser.add_argument("--updates", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    config = TrainConfig(n_envs=8)
    encoder = build_encoder("sim", SimCNN().state_dict())
    actions = np.random.default_rng(0).integers(0, 3, (args.steps, config.n_envs))
    backend = InProcessBackend.from_config(config, encoder)
    step_rate(backend, actions, encode_every_step=False)  # warm-up: fills the feature cache
    cached = step_rate(backend, actions, encode_every_step=False)
    uncached = step_rate(backend, actions, encode_every_step=True)
    backend.close()
    fused, default = update_rate(True, args.updates), update_rate(False, args.updates)
    result = {
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "torch_threads": 1},
        "env_steps_per_s": {"cached": round(cached), "render_encode": round(uncached),
                            "speedup": round(cached / uncached, 1), "distinct_states": len(backend.cache)},
        "dqn_updates_per_s": {"fused_adam": round(fused, 1), "default_adam": round(default, 1),
                              "speedup": round(fused / default, 2), "batch_size": 128},
    }
    RESULT.parent.mkdir(parents=True, exist_ok=True)
    RESULT.write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
