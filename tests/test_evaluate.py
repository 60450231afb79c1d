"""``icl evaluate``: seeded greedy episodes -> success, SPL against the oracle, per-object table, JSON."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from policy_fixtures import choose_actions

from icl_sim_node.core.world import KitchenWorld, WorldConfig
from icl_policy_node.training import evaluate as evaluate_module
from icl_policy_node.training.inprocess_backend import InProcessBackend
from icl_sim_node.core.episode import StartSampler
from icl_policy_node.core.checkpoint import save_checkpoint
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.core.policy import Policy
from test_checkpoint import make_checkpoint

CONFIG = TrainConfig().replace(**{"task.layout": "tiny", "task.image_size": 64, "task.objects": ("bread", "vase"), "task.maxtime": 30})


@pytest.fixture
def checkpoint_path(tmp_path: Path) -> Path:
    return save_checkpoint(tmp_path / "model.pt", make_checkpoint(n_actions=4, stage=1, config=CONFIG))


def test_held_out_poses_are_fixed_and_disjoint_from_training() -> None:
    with KitchenWorld(WorldConfig(layout="tiny", image_size=64)) as world:
        split = {name: StartSampler(world, 0.2).poses(name) for name in ("train", "heldout", "all")}
        again = {name: StartSampler(world, 0.2).poses(name) for name in ("train", "heldout", "all")}
        assert split == again
        assert not set(split["train"]) & set(split["heldout"])
        assert sorted(split["train"] + split["heldout"]) == split["all"] == sorted(world.free_poses())
        assert len(split["heldout"]) == round(0.2 * len(split["all"]))


def test_report_of_an_untrained_model(checkpoint_path: Path) -> None:
    report = evaluate_module.evaluate(checkpoint_path, episodes=6, seed=1)
    assert (report.layout, report.poses, report.stage, report.episodes) == ("tiny", "heldout", 2, 6)
    assert report.stage_text == "find the bread, take it"
    assert set(report.per_object) == {"bread", "vase"}
    assert all(row["episodes"] == 3 for row in report.per_object.values())
    assert 0.0 <= report.spl <= report.success_rate <= 1.0
    assert report.success_rate + report.failure_rate <= 1.0  # a wrong action is not a success
    assert report.failure_rate == sum(row["failure_rate"] for row in report.per_object.values()) / 2
    assert 1 <= report.mean_length <= 30
    assert evaluate_module.evaluate(checkpoint_path, episodes=6, seed=1) == report  # seeded
    assert "bread" in report.table() and "SPL" in report.table()


def test_an_oracle_policy_has_success_and_spl_one(checkpoint_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    backends: list[InProcessBackend] = []
    original = InProcessBackend.from_config.__func__

    def capture(cls: type, *args: object, **kwargs: object) -> InProcessBackend:
        backend = original(cls, *args, **kwargs)
        backends.append(backend)
        return backend

    def oracle_action(self: Policy, features: object, plan: object, guard: object = None) -> tuple[int, list[float]]:
        return backends[0].episodes[0].oracle_actions()[0], []

    monkeypatch.setattr(InProcessBackend, "from_config", classmethod(capture))
    choose_actions(monkeypatch, lambda: oracle_action(None, None, None)[0])
    report = evaluate_module.evaluate(checkpoint_path, episodes=8, seed=0, stage=2)
    assert report.success_rate == 1.0
    assert report.spl == pytest.approx(1.0)


def test_cli_prints_table_and_json(checkpoint_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "report.json"
    assert evaluate_module.main([str(checkpoint_path), "--episodes", "2", "--stage", "1", "--objects", "vase",
                                 "--poses", "train", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["stage"] == 1 and report["poses"] == "train" and list(report["per_object"]) == ["vase"]
    assert "mean length" in capsys.readouterr().out


def test_cli_bad_input_is_a_clear_error(checkpoint_path: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.pt"
    broken.write_bytes(checkpoint_path.read_bytes()[:100])
    assert evaluate_module.main([str(broken)]) == 2
    assert "corrupt or truncated" in capsys.readouterr().err
    assert evaluate_module.main([str(checkpoint_path), "--objects", "spoon"]) == 2
    assert "spoon" in capsys.readouterr().err
    assert evaluate_module.main([str(checkpoint_path), "--stage", "7"]) == 2
    assert "stage 7 out of range; this checkpoint's plan has stages 1..4" in capsys.readouterr().err
    assert evaluate_module.main([str(checkpoint_path), "--every-start", "--layouts", "tiny"]) == 2
    assert "--every-start works on one layout" in capsys.readouterr().err


def test_every_start_plays_each_object_once_from_each_start_pose_of_the_set(
        checkpoint_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--every-start``: one episode per (object, start pose) of the set, each pose the start rule
    allows once; the seeded draws of ``--episodes`` are not played."""
    starts: list[tuple[str, object]] = []
    honest_reset = InProcessBackend.reset

    def reset(self: InProcessBackend, env: int, plan: object, seed: int, layout: object = None,
              start: object = None) -> object:
        features, info = honest_reset(self, env, plan, seed, layout, start)
        starts.append((plan.subtasks[0].object, self.episodes[env].state.pose))
        return features, info

    monkeypatch.setattr(InProcessBackend, "reset", reset)
    report = evaluate_module.evaluate(checkpoint_path, episodes=3, poses="train", every_start=True)
    policy = Policy.from_checkpoint(checkpoint_path, "cpu")
    with KitchenWorld(WorldConfig(layout="tiny", image_size=64)) as world:
        sampler = StartSampler(world, CONFIG.task.holdout_fraction)
        expected = [(name, pose) for name in ("bread", "vase")
                    for pose in sampler.starts(policy.plan.stage(1).retarget(name), "train")]
    assert starts == expected and len(set(starts)) == len(starts) > 6
    assert report.every_start and report.episodes == len(expected)
    assert {name: row["episodes"] for name, row in report.per_object.items()} == {
        name: sum(1 for played, _ in expected if played == name) for name in ("bread", "vase")}
    assert "every one of the train poses" in report.table()


def test_the_report_header_names_every_object_it_evaluated() -> None:
    row = {"episodes": 2, "success_rate": 0.5, "spl": 0.4, "failure_rate": 0.0}
    report = evaluate_module.EvaluationReport("model.pt", "kitchen", "heldout", 4,
                                              "find the bowl, take it, go to the fridge, and place the bowl inside",
                                              6, 0.5, 0.4, 30.0, 12.0, 0.0,
                                              {"bowl": row, "bread": row, "vase": row})
    assert report.table().splitlines()[1] == ("stage 4: find the <object>, take it, go to the fridge, and place the "
                                              "<object> inside (<object>: bowl, bread, vase)")
    alone = evaluate_module.EvaluationReport("model.pt", "kitchen", "heldout", 1, "find the bread", 2, 0.5, 0.4,
                                             30.0, 12.0, 0.0, {"bread": row})
    assert alone.table().splitlines()[1] == "stage 1: find the bread"
