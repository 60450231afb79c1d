"""Training across layouts and instructions: per-episode sampling, held-out pairs, multi-layout
backend and pretraining, bad input, and the single-layout run left as it was."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import Plan
from icl_instruction_node.core.templates import DEFAULT_HELDOUT_PAIRS, pair_name, template_plan
from icl_policy_node.core.encoders import load_encoder
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training import pretrain, train_cli
from icl_policy_node.training.curriculum import build_stages, training_layouts, training_plans
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_policy_node.training.metrics import read_metrics
from icl_policy_node.training.training_run import check_config, prepare_encoder, start_run
from policy_fixtures import tiny_config

#: Four-subtask instructions over two objects and receptacles; bread:fridge is the pair held out.
PAIRS = (("bread", "fridge"), ("bread", "table"), ("vase", "fridge"), ("vase", "table"))
#: The tiny run's (object initial, length, success) per episode with learning off (learning_starts
#: beyond the run), without the guide and the failed starts (whose draws per training episode are
#: part of the stream): one layout and one instruction draw the same episodes as the plain run.
#: Greedy steps draw nothing from the stream (``epsilon_greedy`` at epsilon 0).
UNCHANGED_EPISODES = ("v3s b5s b3s v9s v5s v4s b3s b15s v5s b4s v25. v25. v25. b3s v4s v25. v25. v2s v12s b2s v1. "
                      "b1. b4s v2s b13s b5s v13. v25. b1. b25. v9. v7. v6. v2. b2s b1. b25. b25. b19. v4s ")


def instruction_file(folder: Path, texts: list[str]) -> str:
    """A file of instructions, one a line."""
    path = folder / "instructions.txt"
    path.write_text("# training instructions\n" + "\n".join(texts) + "\n")
    return str(path)


def generalist_config(folder: Path, encoder_file: Path, **changes: object) -> TrainConfig:
    """Two generated kitchens, four template instructions, one pair held out; short stages."""
    texts = [template_plan(*pair).text for pair in PAIRS]
    return tiny_config(folder, encoder_file, **changes, **{"task.layouts": "gen:0-1", "task.instructions": instruction_file(folder, texts), "task.heldout_pairs": "bread:fridge", "curriculum.stage_episodes": 8, "curriculum.min_stage_episodes": 0, "run.n_envs": 2, "optimisation.learning_starts": 32, "optimisation.batch_size": 16, "run.final_eval_episodes": 0})


@pytest.mark.slow
def test_episodes_sample_layouts_and_instructions_but_never_a_heldout_pair(
        tmp_path: Path, encoder_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    resets: list[tuple[str, str | None]] = []
    original = InProcessBackend.reset

    def spy(self: InProcessBackend, env: int, plan: Plan, seed: int,
            layout: str | None = None) -> tuple[np.ndarray, dict]:
        resets.append((plan.text, layout))
        return original(self, env, plan, seed, layout)

    monkeypatch.setattr(InProcessBackend, "reset", spy)
    result = start_run(generalist_config(tmp_path, encoder_file), show_progress=False, run_dir=tmp_path / "run")
    rows = read_metrics(result.run_dir / "metrics.csv")
    assert [stage["stage"] for stage in result.stages] == [1, 2, 3, 4]
    assert {row["layout"] for row in rows} == {"gen:0", "gen:1"}
    assert {layout for _, layout in resets} == {"gen:0", "gen:1"}
    assert {row["object"] for row in rows} == {"bread", "vase"}
    last = {text for text, _ in resets if text.count(",") == 3}  # the final stage's plans: whole instructions
    assert len(last) >= 2 and template_plan("bread", "fridge").text not in last
    assert not [text for text, _ in resets if text.startswith("find the bread, take it, go to the fridge")]
    saved = json.loads((result.run_dir / "config.json").read_text())
    assert saved["task"]["heldout_pairs"] == "bread:fridge" and saved["task"]["layout"] == "gen:0" and saved["task"]["objects"] == []


def test_templates_resolve_the_default_heldout_pairs_into_the_saved_config(tmp_path: Path) -> None:
    config, plan = check_config(TrainConfig().replace(**{"task.layouts": "gen:0-3", "task.instructions": "templates", "run.runs_dir": str(tmp_path)}))
    assert config.task.heldout_pairs == ",".join(map(pair_name, DEFAULT_HELDOUT_PAIRS))
    assert config.task.layout == "gen:0" and config.task.objects == () and plan.text == config.task.instruction
    assert training_layouts(config) == ("gen:0", "gen:1", "gen:2", "gen:3")
    trained = {(p.subtasks[0].object, p.subtasks[-1].receptacle) for p in training_plans(plan, config)}
    assert len(trained) == 63 - len(DEFAULT_HELDOUT_PAIRS) and not trained & set(DEFAULT_HELDOUT_PAIRS)
    assert TrainConfig.from_dict(json.loads(config.to_json())) == config  # what config.json saves reads back


def test_every_stage_has_a_plan_per_training_instruction(tmp_path: Path) -> None:
    config, plan = check_config(TrainConfig().replace(**{"task.instructions": "paper", "task.heldout_pairs": "vase:fridge", "run.runs_dir": str(tmp_path)}))
    stages = build_stages(plan, config)
    assert [stage.n_actions for stage in stages] == [3, 4, 4, 5]
    assert [stage.objects for stage in stages] == [("bowl", "bread")] * 4
    assert stages[0].plans[1].text == "find the bread"


def test_a_backend_builds_each_layout_on_first_use_and_closes_them_all(encoder_file: Path) -> None:
    config = TrainConfig().replace(**{"task.layout": "tiny", "task.image_size": 64, "run.n_envs": 2})
    backend = InProcessBackend.from_config(config, load_encoder("sim", str(encoder_file)))
    plan = parse_instruction("find the bread")
    features, info = backend.reset(0, plan, 1, "gen:0")
    assert set(backend.layouts) == {"tiny", "gen:0"} and info["layout"] == "gen:0"
    assert backend.reset(1, plan, 1)[1]["layout"] == "tiny"  # no layout: the backend's first
    assert backend.step(0, 1).features.shape == features.shape
    assert backend.cache_states()["gen:0"] >= 1
    closed: list[str] = []
    for name, place in backend.layouts.items():
        place.world.close = lambda name=name: closed.append(name)  # type: ignore[method-assign]
    backend.close()
    assert sorted(closed) == ["gen:0", "tiny"]


def test_the_sim_encoder_is_pretrained_on_frames_of_every_training_layout(monkeypatch: pytest.MonkeyPatch) -> None:
    collected: list[tuple[str, int]] = []
    original = pretrain.collect_frames

    def spy(layout: str, image_size: int, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        collected.append((layout, frames))
        return original(layout, image_size, frames, seed)

    monkeypatch.setattr(pretrain, "collect_frames", spy)
    encoder, result = prepare_encoder(TrainConfig().replace(**{"task.layouts": "gen:0-2", "task.image_size": 64, "encoder.pretrain_frames": 13, "encoder.pretrain_epochs": 1}))
    assert collected == [("gen:0", 5), ("gen:1", 4), ("gen:2", 4)] and result is not None and result.frames == 13
    assert pretrain.frames_per_layout(("a", "b", "c"), 2) == [("a", 1), ("b", 1)]


@pytest.mark.parametrize(("changes", "message"), [
    ({"task.layouts": "gen:10,gen:1500"}, "gen:1500 is held out"),
    ({"task.layouts": "gen:9-3"}, "reversed"),
    ({"task.layouts": "gen:0,gen:x"}, "seed 'x' is not allowed"),
    ({"task.layouts": "gen:0,nowhere"}, "unknown layout 'nowhere'"),
])
def test_bad_training_layouts_are_refused(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        TrainConfig().replace(**changes)


def test_bad_instruction_sets_and_heldout_pairs_are_refused(tmp_path: Path) -> None:
    def refused(**changes: object) -> str:
        with pytest.raises(ConfigError) as error:
            check_config(TrainConfig().replace(**changes, **{"run.runs_dir": str(tmp_path)}))
        return str(error.value)

    empty = tmp_path / "empty.txt"
    empty.write_text("# nothing\n")
    assert f"instruction set {str(empty)!r} is empty" in refused(**{"task.instructions": str(empty)})
    assert "'no-such-set' does not exist" in refused(**{"task.instructions": "no-such-set"})
    two = instruction_file(tmp_path, ["find the bread", "find the bread, take it"])
    assert "same stages" in refused(**{"task.instructions": two}) and "'find the bread, take it'" in refused(**{"task.instructions": two})
    assert "'vase:cabinet' is made by no training instruction" in refused(**{"task.instructions": "templates",
                                                                             "task.heldout_pairs": "vase:cabinet"})
    assert "cannot hold" in refused(**{"task.instructions": "templates", "task.heldout_pairs": "apple:coffee machine"})
    assert "malformed pair" in refused(**{"task.instructions": "templates", "task.heldout_pairs": "apple"})
    assert "hold out every instruction" in refused(**{"task.instructions": "paper",
                                                      "task.heldout_pairs": "bowl:fridge,bread:fridge,vase:fridge"})


def test_the_cli_refuses_a_bad_layout_range_with_exit_status_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert train_cli.main(["--layouts", "gen:9-3", "--instructions", "templates", "--no-progress"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("icl train: task.layouts: layout range 'gen:9-3' is reversed")
    assert train_cli.main(["--set", "task.heldout_pairs=apple:nowhere", "--instructions", "templates"]) == 2
    assert "unknown receptacle 'nowhere'" in capsys.readouterr().err


@pytest.mark.slow
def test_a_single_layout_run_samples_as_it_did_before(tmp_path: Path, encoder_file: Path) -> None:
    result = start_run(tiny_config(tmp_path, encoder_file, **{"optimisation.learning_starts": 10**6, "run.final_eval_episodes": 0, "exploration.guide_fraction": 0.0, "exploration.failed_start_fraction": 0.0}),
                       show_progress=False, run_dir=tmp_path / "run")
    rows = read_metrics(result.run_dir / "metrics.csv")
    episodes = "".join(f"{row['object'][0]}{row['length']:.0f}{'s' if row['success'] else '.'} " for row in rows)
    assert episodes == UNCHANGED_EPISODES and {row["layout"] for row in rows} == {"tiny"}


def test_the_ros_backend_refuses_to_move_an_episode_to_another_layout() -> None:
    from icl_policy_node.ros.ros_backend import RosBackend

    with pytest.raises(ValueError, match="cannot move an episode to layout 'gen:0'"):
        RosBackend.reset(object(), 0, parse_instruction("find the bread"), 0, "gen:0")  # type: ignore[arg-type]
