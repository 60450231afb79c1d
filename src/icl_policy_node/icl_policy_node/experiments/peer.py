"""The peer of the ``peer`` suite: Stable-Baselines3 DQN (``MultiInputPolicy``) as a user would run it.

It trains on ``gymnasium.make("icl_sim_node:ICLKitchen-v0")`` (the final stage's own action space) the final
stage of the same instruction, objects, layout and step limit as our run, without curriculum,
for as many env steps as our run took (``task["peer"]["env_steps"]``), stopping at
``max_seconds`` of wall time if that comes first. The model as it was when its wall time reached
our run's (``model_wall_time.zip``) and at the end (``model.zip``) are evaluated greedily on
held-out start poses with SB3's own ``evaluate_policy``; ``checkpoints/peer.json`` records the
env steps, episodes and seconds each had, and ``sb3_log/progress.csv`` is SB3's own log of the run. SB3 defaults otherwise, but a replay buffer of at most :data:`PEER_BUFFER` transitions (its
default million image pairs would not fit in memory: at 128 px one transition holds two
49 KB images).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import gymnasium

from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training.curriculum import resolve_objects
from icl_policy_node.training.stats import spl_term
from icl_policy_node.experiments.evaluation_record import write_evaluation

#: Replay capacity of the SB3 peer (50,000 transitions of 128 px images: about 5 GB).
PEER_BUFFER = 50_000


def make_env(config: TrainConfig, start_set: str, maxtime: int) -> Any:
    """The gymnasium env of the run's final stage, in a Monitor: one stage, so its own
    ``Discrete(plan.n_actions)`` actions (5 for the paper's example), as our trainer has."""
    from stable_baselines3.common.monitor import Monitor

    objects = resolve_objects(config.task.objects) if config.task.objects else None
    env = gymnasium.make("icl_sim_node:ICLKitchen-v0", layout=config.task.layout, instruction=config.task.instruction,
                         targets=objects, image_size=config.task.image_size, max_steps=maxtime, reward=config.reward,
                         max_tokens=config.model.max_tokens, start_set=start_set,
                         max_episode_steps=maxtime)
    return Monitor(env)


def run_peer(task: dict[str, Any]) -> tuple[bool, int]:
    """Train (unless ``model.zip`` exists) and run the missing evaluations; returns (trained, evaluated)."""
    run_dir = Path(task["run_dir"])
    config = TrainConfig.from_dict(task["config"])
    trained = not (run_dir / "checkpoints" / "model.zip").is_file()
    if trained:
        _train(config, task["peer"], run_dir)
    evaluated = 0
    for spec in task["evaluations"]:
        path = run_dir / "evals" / f"{spec['name']}.json"
        if not path.is_file():
            write_evaluation(path, _evaluate(run_dir / "checkpoints" / spec["checkpoint"], config, task), spec, task)
            evaluated += 1
    return trained, evaluated


def _train(config: TrainConfig, peer: dict[str, Any], run_dir: Path) -> None:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    checkpoints = run_dir / "checkpoints"
    checkpoints.mkdir(parents=True, exist_ok=True)
    (run_dir / "peer_task.json").write_text(json.dumps({"config": config.to_dict(), "peer": peer}, indent=2))
    env = make_env(config, "train", config.task.maxtime)
    record: dict[str, Any] = {"target_env_steps": int(peer["env_steps"]), "our_seconds": float(peer["wall_seconds"]),
                              "max_seconds": float(peer["max_seconds"])}

    class Clock(BaseCallback):
        """Saves the model when its wall time reaches ours; stops at the cap."""

        def _on_training_start(self) -> None:
            self.started = time.perf_counter()

        def _on_step(self) -> bool:
            elapsed = time.perf_counter() - self.started
            if "wall_time_env_steps" not in record and elapsed >= record["our_seconds"]:
                self.model.save(checkpoints / "model_wall_time.zip")
                record.update(wall_time_env_steps=self.num_timesteps, wall_time_episodes=len(env.get_episode_rewards()))
            return elapsed < record["max_seconds"]

    model = DQN("MultiInputPolicy", env, seed=config.seed, buffer_size=min(config.dqn.replay_capacity, PEER_BUFFER),
                device="cpu", verbose=0)
    model.set_logger(configure(str(run_dir / "sb3_log"), ["csv"]))  # SB3's own curve, in the run folder
    started = time.perf_counter()
    model.learn(total_timesteps=record["target_env_steps"], callback=Clock())
    seconds = time.perf_counter() - started
    if "wall_time_env_steps" not in record:  # it finished our env steps before our wall time
        model.save(checkpoints / "model_wall_time.zip")
        record.update(wall_time_env_steps=model.num_timesteps, wall_time_episodes=len(env.get_episode_rewards()))
    model.save(checkpoints / "model.zip")
    record.update(env_steps=int(model.num_timesteps), episodes=len(env.get_episode_rewards()),
                  seconds=round(seconds, 1), capped=model.num_timesteps < record["target_env_steps"],
                  steps_per_second=round(model.num_timesteps / max(seconds, 1e-9), 1))
    (checkpoints / "peer.json").write_text(json.dumps(record, indent=2))
    env.close()


def _evaluate(path: Path, config: TrainConfig, task: dict[str, Any]) -> dict[str, Any]:
    from stable_baselines3 import DQN
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([lambda: make_env(config, "heldout", task["eval_maxtime"])])
    env.seed(task["eval_seed"])
    episodes: list[tuple[bool, float]] = []

    def on_step(local: dict[str, Any], _: dict[str, Any]) -> None:
        if local["done"]:
            info = local["info"]
            success = bool(info.get("is_success", False))
            episodes.append((success, spl_term(success, info.get("shortest_path_length"), int(info.get("steps", 0)))))

    _, lengths = evaluate_policy(DQN.load(path, device="cpu"), env, n_eval_episodes=task["eval_episodes"],
                                 deterministic=True, return_episode_rewards=True, callback=on_step)
    env.close()
    n = len(episodes)
    return {"checkpoint": str(path), "layout": config.task.layout, "poses": "heldout", "stage": None,
            "stage_text": config.task.instruction, "episodes": n, "success_rate": sum(s for s, _ in episodes) / n,
            "spl": sum(v for _, v in episodes) / n, "mean_length": float(sum(lengths) / len(lengths)), "per_object": {}}
