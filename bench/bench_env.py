"""Env steps per second with the frame cache against rendering every frame, at 128² and 224².

The same seeded random action sequence (the paper's 4-stage task in the "kitchen" layout,
resetting when an episode ends) is played three times per image size, in one run:

- ``uncached``: ``render_cache_size=0``, every observation is rendered (the baseline; timed on
  a second pass, so that it pays for rendering only, not for first visibility measurements);
- ``cache_first_pass``: with the cache, everything starting empty (frames and visibility);
- ``cache_warm``: the same sequence again on the filled cache (every frame a hit).

The oracle and start poses are built before timing.
Writes ``bench/results/env.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from icl_bringup.core.bench import Figure, write_result
from icl_sim_node.core.env import ICLKitchenEnv

RESULT = Path(__file__).resolve().parent / "results" / "env.json"


def play(env: ICLKitchenEnv, actions: np.ndarray, seed: int) -> float:
    """Seconds to play ``actions`` (resetting with consecutive seeds when an episode ends)."""
    env.reset(seed=seed)
    episode = seed
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            episode += 1
            env.reset(seed=episode)
    return time.perf_counter() - start


def measure(size: int, steps: int, seed: int) -> dict[str, float]:
    """Steps per second of the three variants at ``size`` x ``size``."""
    actions = np.random.default_rng(seed).integers(0, 5, size=steps)
    cached = ICLKitchenEnv(layout="kitchen", image_size=size, render_cache_size=1 << 20)
    uncached = ICLKitchenEnv(layout="kitchen", image_size=size, render_cache_size=0)
    for env in (cached, uncached):  # build the oracle and the start poses outside the timing
        env.reset(seed=seed)
    play(uncached, actions, seed)  # fills its visibility cache
    uncached_s = play(uncached, actions, seed)
    cold_s = play(cached, actions, seed)
    frames = cached.world.cache_info()["frames"]
    warm_s = play(cached, actions, seed)
    cached.close()
    uncached.close()
    return {
        "uncached_steps_per_s": round(steps / uncached_s, 1),
        "cache_first_pass_steps_per_s": round(steps / cold_s, 1),
        "cache_warm_steps_per_s": round(steps / warm_s, 1),
        "speedup_warm_vs_uncached": round(uncached_s / warm_s, 2),
        "speedup_first_pass_vs_uncached": round(uncached_s / cold_s, 2),
        "distinct_frames_rendered": frames,
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write its JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500, help="actions per variant and size (default 1500)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 224])
    args = parser.parse_args(argv)
    results = {
        "benchmark": "env",
        "task": "kitchen layout, paper instruction stage 4, seeded random actions",
        "steps": args.steps,
        "seed": args.seed,
        "sizes": {str(size): measure(size, args.steps, args.seed) for size in args.sizes},
    }
    headline = [Figure(f"env steps/s with the render cache, {size}²", figures["cache_warm_steps_per_s"], "steps/s",
                       "rendering every step", figures["uncached_steps_per_s"])
                for size, figures in results["sizes"].items()]
    write_result(RESULT, results, headline)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
