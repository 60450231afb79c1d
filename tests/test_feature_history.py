"""``history_frames``: the MDQN reads the last k frames' features. The stack itself, the backend
wrapper, bad values, and a trained history model through the trainer, ``icl evaluate``, ``Policy``
and the policy node."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.plan import Plan
from icl_policy_node.core.feature_history import MAX_HISTORY_FRAMES, FeatureHistory, newest_frame, stacked_dim
from icl_policy_node.core.loop_guard import LoopGuard
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training import train_cli
from icl_policy_node.training.history_backend import HistoryBackend, with_feature_history
from icl_policy_node.training.backend import StepResult
from policy_fixtures import TINY_TRAINING


def frame(value: float, dim: int = 2) -> np.ndarray:
    return np.full(dim, value, np.float32)


def test_the_stack_is_newest_first_and_an_episode_starts_with_its_first_frame_repeated() -> None:
    history = FeatureHistory(3)
    assert history.push(frame(1)).tolist() == [1, 1, 1, 1, 1, 1]
    assert history.push(frame(2)).tolist() == [2, 2, 1, 1, 1, 1]
    assert history.push(frame(3)).tolist() == [3, 3, 2, 2, 1, 1]
    assert history.push(frame(4)).tolist() == [4, 4, 3, 3, 2, 2], "the oldest frame drops out"
    history.reset()
    assert history.push(frame(9)).tolist() == [9] * 6


def test_peek_and_copy_leave_the_history_as_it_was() -> None:
    history = FeatureHistory(2)
    history.push(frame(1))
    trial = history.copy()
    assert trial.push(frame(5)).tolist() == [5, 5, 1, 1]
    assert history.peek(frame(7)).tolist() == [7, 7, 1, 1] == history.peek(frame(7)).tolist()
    assert history.push(frame(2)).tolist() == [2, 2, 1, 1], "neither the copy nor peek changed it"
    assert FeatureHistory(1).push(frame(3)).tolist() == [3, 3], "one frame: the features themselves"
    assert stacked_dim(128, 4) == 512
    rows = np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]])
    assert newest_frame(rows, 2).tolist() == [[1, 2], [5, 6]] and newest_frame(rows[0], 4).tolist() == [1, 2, 3, 4]


@pytest.mark.parametrize("frames", [0, -1, MAX_HISTORY_FRAMES + 1, 2.5, "2", True, None])
def test_a_history_of_a_bad_length_is_refused_naming_it(frames: Any) -> None:
    with pytest.raises(ValueError, match=f"history frames must be an integer in 1..{MAX_HISTORY_FRAMES}, got "):
        FeatureHistory(frames)


class CountingBackend:
    """Two environments whose features are (env, step) at every step."""

    n_envs, feature_dim = 2, 2

    def __init__(self) -> None:
        self.steps = [0, 0]
        self.closed = False
        self.layout = "kitchen"

    def reset(self, env: int, plan: Plan, seed: int, layout: str | None = None) -> tuple[np.ndarray, dict]:
        self.steps[env] = 0
        return np.array([env, 0], np.float32), {"layout": layout}

    def step(self, env: int, action: int) -> StepResult:
        self.steps[env] += 1
        return StepResult(np.array([env, self.steps[env]], np.float32), -0.05, False, False, {"event": "moved"})

    def close(self) -> None:
        self.closed = True


def test_the_backend_wrapper_stacks_each_environment_on_its_own_episode() -> None:
    inner = CountingBackend()
    assert with_feature_history(inner, 1) is inner, "one frame: the backend itself"
    backend = with_feature_history(inner, 3)
    assert isinstance(backend, HistoryBackend) and backend.feature_dim == 6 and backend.n_envs == 2
    features, info = backend.reset(0, PAPER_PLAN, 0, "gen:1")
    assert features.tolist() == [0, 0] * 3 and info == {"layout": "gen:1"}
    backend.reset(1, PAPER_PLAN, 0)
    step = backend.step(0, 0)
    assert step.features.tolist() == [0, 1, 0, 0, 0, 0] and (step.reward, step.info) == (-0.05, {"event": "moved"})
    assert backend.step(1, 0).features.tolist() == [1, 1, 1, 0, 1, 0], "environment 1 has its own history"
    assert backend.step(0, 0).features.tolist() == [0, 2, 0, 1, 0, 0]
    assert backend.reset(0, PAPER_PLAN, 1)[0].tolist() == [0, 0] * 3, "a reset starts the stack again"
    assert backend.layout == "kitchen", "other attributes are the wrapped backend's"
    backend.close()
    assert inner.closed


@pytest.mark.parametrize("value", [0, MAX_HISTORY_FRAMES + 1, -3])
def test_the_config_refuses_a_history_out_of_range(value: int) -> None:
    with pytest.raises(ConfigError, match="history_frames"):
        TrainConfig().replace(**{"model.history_frames": value})


@pytest.mark.parametrize("value", ["0", "two", "2.5", "nan", "99999999999999999999"])
def test_the_cli_refuses_a_bad_history_with_exit_status_2(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert train_cli.main(["--set", f"history_frames={value}", "--runs-dir", "/nonexistent/never-made"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("icl train: ") and "history_frames" in error and "Traceback" not in error
    assert not Path("/nonexistent/never-made").exists()


@pytest.fixture(scope="module")
def history_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A seconds-long run of the paper's instruction whose MDQN reads the last 3 frames."""
    from icl_policy_node.training.training_run import start_run

    folder = tmp_path_factory.mktemp("history_run")
    result = start_run(TrainConfig().replace(seed=3, **TINY_TRAINING, **{"run.runs_dir": str(folder), "model.history_frames": 3}),
                       show_progress=False, run_dir=folder / "run")
    summary = json.loads((result.run_dir / "summary.json").read_text())
    assert [row["episodes"] for row in summary["final_model_by_stage"]] == [2, 2, 2, 2], \
        "the final-model checks played through the history backend"
    yield result.model_path


@pytest.mark.slow
def test_a_history_model_trains_loads_and_needs_the_episodes_history(history_checkpoint: Path) -> None:
    from icl_policy_node.core.policy import Policy

    def camera_image(seed: int = 0) -> np.ndarray:
        return np.random.default_rng(seed).integers(0, 256, (128, 128, 3), dtype=np.uint8)

    policy = Policy.from_checkpoint(history_checkpoint)
    assert policy.history_frames == 3 and policy.input_dim == 3 * policy.encoder.feature_dim
    assert policy.network.trunk[0].in_features == 3 * policy.encoder.feature_dim + policy.config.model.lstm_hidden
    stage = PAPER_PLAN.stage(0)
    with pytest.raises(ValueError, match=r"this model reads the last 3 frames: pass the episode's FeatureHistory\(3\)"):
        policy.act(camera_image(), stage)
    with pytest.raises(ValueError, match="the history holds 2 frames but this model reads 3"):
        policy.act(camera_image(), stage, history=FeatureHistory(2))
    with pytest.raises(ValueError, match=r"the model's image input is \(\d+,\) \(3 frame\(s\) of \d+ features\), "
                                         r"got shape \(\d+,\)"):
        policy.act_features(policy.encode(camera_image()), stage)
    history = FeatureHistory(3)
    first, second = camera_image(1), camera_image(2)
    _, q_first = policy.act(first, stage, history=history)
    _, q_second = policy.act(second, stage, history=history)
    encoded = [policy.encode(image) for image in (first, second)]
    assert q_first == policy.act_features(np.concatenate([encoded[0]] * 3), stage)[1]
    assert q_second == policy.act_features(np.concatenate([encoded[1], encoded[0], encoded[0]]), stage)[1]
    guard = LoopGuard()  # it keys on the newest frame: the same view after other frames is a view seen before
    first_action, _ = policy.act_features(np.concatenate([encoded[0]] * 3), stage, guard)
    again, _ = policy.act_features(np.concatenate([encoded[0], encoded[1], encoded[1]]), stage, guard)
    assert again != first_action and guard.overrides <= 1


@pytest.mark.slow
def test_icl_evaluate_plays_a_history_model(history_checkpoint: Path) -> None:
    from icl_policy_node.training.evaluate import evaluate

    report = evaluate(history_checkpoint, episodes=3, stage=1)
    assert report.episodes == 3 and 0.0 <= report.success_rate <= 1.0


@pytest.mark.ros
@pytest.mark.slow
def test_the_policy_node_stacks_the_frames_it_acted_on_and_starts_again_each_episode(
        history_checkpoint: Path, ros_domain: int) -> None:
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from icl_policy_node.core.commands import image_fields
    from icl_policy_node.core.policy import Policy
    from icl_policy_node.ros.policy_node import PolicyNode
    from icl_sim_node.core.sim_state import SimState, TaskStatus
    from ros_harness import capture_publishers, node_in_process

    stage = PAPER_PLAN.stage(0)

    def image(value: int) -> np.ndarray:
        return np.full((128, 128, 3), value, np.uint8)

    def frame(sec: int, value: int) -> Image:
        message = Image(**image_fields(image(value)))
        message.header.stamp.sec = sec
        return message

    def document(step: int, sec: int, event: str = "action", episode: int = 1) -> String:
        return String(data=SimState(step, event, episode, stamp=(sec, 0), task=TaskStatus(stage, -1, 0)).to_json())

    def expected_q(values: list[int]) -> list[float]:
        history = FeatureHistory(3)
        for value in values:
            _, q_values = reference.act(image(value), stage, history=history)
        return [round(q, 4) for q in q_values]

    reference = Policy.from_checkpoint(history_checkpoint)
    with node_in_process(ros_domain, PolicyNode, "-p", f"checkpoint:={history_checkpoint}") as node:
        published = capture_publishers(node)
        node._on_plan(String(data=stage.to_json()))
        node._on_image(frame(1, 30))  # decided early, on a copy of the episode's history
        node._on_state(document(1, 1, "reset"))
        node._on_image(frame(2, 60))
        node._on_image(frame(3, 90))  # a second frame of the same view: never acted on
        node._on_state(document(2, 2))
        node._on_state(document(3, 5))
        node._on_image(frame(5, 120))
        statuses = [json.loads(message.data) for message in published["/policy/status"]]
        assert [status["q_values"] for status in statuses if status["q_values"]] == [
            expected_q([30]), expected_q([30, 60]), expected_q([30, 60, 120])]
        node._on_state(document(4, 9, episode=2))  # the sim's next episode: the stack starts again
        node._on_image(frame(9, 200))
        assert json.loads(published["/policy/status"][-1].data)["q_values"] == expected_q([200])
