"""``icl evaluate --layouts ... --instructions ...``: the grid over layouts and instructions."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from policy_fixtures import choose_actions

from icl_instruction_node.core.templates import load_instructions
from icl_policy_node.core.checkpoint import save_checkpoint
from icl_policy_node.core.policy import Policy
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.training import evaluate as evaluate_module
from icl_policy_node.training.inprocess_backend import InProcessBackend
from test_checkpoint import make_checkpoint

#: Trained in "tiny" (which lacks most of the paper's objects), short episodes.
CONFIG = TrainConfig().replace(**{"task.layout": "tiny", "task.image_size": 64, "task.objects": ("bread", "vase"), "task.maxtime": 6})
TEMPLATES = load_instructions("templates")


@pytest.fixture(scope="module")
def checkpoint_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("grid") / "model.pt"
    return save_checkpoint(path, make_checkpoint(n_actions=5, stage=3, config=CONFIG))


@pytest.fixture(scope="module")
def report(checkpoint_path: Path) -> evaluate_module.GridReport:
    return evaluate_module.evaluate_grid(checkpoint_path, "tiny,gen:1000", TEMPLATES, episodes_per_layout=3, seed=4)


def test_episodes_cycle_through_the_playable_instructions_per_layout(report: evaluate_module.GridReport) -> None:
    assert (report.stage, report.layouts, report.training_layouts) == (4, ("tiny", "gen:1000"), ("tiny",))
    assert Counter(e.layout for e in report.episodes) == {"tiny": 3, "gen:1000": 3}
    # one count over the grid: gen:1000 (all objects) goes on with templates 3..5
    assert [e.instruction for e in report.episodes if e.layout == "gen:1000"] == [p.text for p in TEMPLATES[3:6]]
    assert all(1 <= e.length <= 6 and 0.0 <= e.spl <= float(e.success) for e in report.episodes)


def test_a_layout_without_an_object_skips_its_cells(report: evaluate_module.GridReport) -> None:
    tiny_objects = {"bowl", "bread", "vase", "apple"}
    skipped = {cell.instruction for cell in report.skipped}
    assert all(cell.layout == "tiny" for cell in report.skipped)
    assert skipped == {p.text for p in TEMPLATES if p.subtasks[0].object not in tiny_objects}
    assert all(cell.missing and set(cell.missing).isdisjoint(tiny_objects) for cell in report.skipped)
    assert all(e.object in tiny_objects for e in report.episodes if e.layout == "tiny")


def test_split_and_group_rows_add_up(report: evaluate_module.GridReport) -> None:
    summary = report.summary()
    total = summary["overall"]["episodes"]
    assert total == len(report.episodes) == 6
    assert sum(row["episodes"] for row in summary["per_split"].values()) == total
    assert summary["per_split"]["held-out layout"]["episodes"] == 3  # gen:1000
    assert summary["per_split"]["in-distribution"]["episodes"] == 3  # tiny: no pairs held out
    for group, key in (("per_object", "object"), ("per_receptacle", "receptacle"), ("per_layout", "layout")):
        assert summary[group] == {name: evaluate_module._row(e for e in report.episodes if getattr(e, key) == name)
                                  for name in {getattr(e, key) for e in report.episodes}}
    assert Counter({name: row["episodes"] for name, row in summary["per_object"].items()}) == \
        Counter(e.object for e in report.episodes)
    low, high = summary["overall"]["success_ci"]
    assert 0.0 <= low <= summary["overall"]["success_rate"] <= high <= 1.0
    tables = report.tables()
    assert all(word in tables for word in ("held-out pair", "gen:1000", "receptacle", "95 % CI", "skipped"))


def test_heldout_pairs_of_the_config_form_their_split(checkpoint_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(evaluate_module, "training_split", lambda config: (("tiny", "gen:1000"), (("bowl", "fridge"),)))
    plans = load_instructions("paper")
    grid = evaluate_module.evaluate_grid(checkpoint_path, "tiny,gen:1000,gen:1001", plans, 3, seed=0, stage=1)
    splits = Counter((e.layout, e.split) for e in grid.episodes)
    assert splits == {("tiny", "held-out pair"): 1, ("tiny", "in-distribution"): 2,
                      ("gen:1000", "held-out pair"): 1, ("gen:1000", "in-distribution"): 2,
                      ("gen:1001", "held-out layout"): 3}
    assert grid.heldout_pairs == ("bowl:fridge",)


def test_training_split_reads_the_configs_layouts_and_heldout_pairs() -> None:
    config = CONFIG.replace(**{"task.layouts": "gen:0-2,kitchen", "task.heldout_pairs": "apple:sink,pot:stove"})
    layouts, pairs = evaluate_module.training_split(config)
    assert layouts == ("gen:0", "gen:1", "gen:2", "kitchen")
    assert pairs == (("apple", "sink"), ("pot", "stove"))
    assert evaluate_module.training_split(CONFIG) == (("tiny",), ())


def captured_backends(monkeypatch: pytest.MonkeyPatch) -> list[InProcessBackend]:
    """The evaluation backends built from now on, in order (the last one is playing)."""
    backends: list[InProcessBackend] = []
    original = InProcessBackend.from_config.__func__

    def capture(cls: type, *args: object, **kwargs: object) -> InProcessBackend:
        backends.append(original(cls, *args, **kwargs))
        return backends[-1]

    monkeypatch.setattr(InProcessBackend, "from_config", classmethod(capture))
    return backends


def test_an_oracle_policy_succeeds_in_every_cell(checkpoint_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    backends = captured_backends(monkeypatch)

    def oracle_action(self: Policy, features: object, plan: object, guard: object = None) -> tuple[int, list[float]]:
        return backends[-1].episodes[0].oracle_actions()[0], []

    choose_actions(monkeypatch, lambda: oracle_action(None, None, None)[0])
    grid = evaluate_module.evaluate_grid(checkpoint_path, "gen:1001", TEMPLATES[:2], 2, stage=2, maxtime=200,
                                         objects=("bowl",))
    assert [(e.object, e.receptacle, e.success, e.failed) for e in grid.episodes] == [
        ("bowl", "fridge", True, False), ("bowl", "table", True, False)]
    assert grid.summary()["overall"]["spl"] == pytest.approx(1.0)
    assert grid.summary()["overall"]["failure_rate"] == 0.0


def test_a_wrong_pick_ends_the_episode_and_counts_as_a_wrong_action(checkpoint_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    backends = captured_backends(monkeypatch)

    def take_the_bread(self: Policy, features: object, plan: object, guard: object = None) -> tuple[int, list[float]]:
        episode = backends[-1].episodes[0]  # told to take the bowl: the oracle of taking the bread instead
        return episode.sampler.oracle(episode.plan.retarget("bread")).actions_from(episode.state, 0)[0], []

    choose_actions(monkeypatch, lambda: take_the_bread(None, None, None)[0])
    grid = evaluate_module.evaluate_grid(checkpoint_path, "gen:1001", TEMPLATES[:1], 2, stage=2, maxtime=200,
                                         objects=("bowl",))
    assert [(e.success, e.failed) for e in grid.episodes] == [(False, True), (False, True)]
    assert all(e.length < 200 for e in grid.episodes)  # ended by the pick, not by the step limit
    assert grid.summary()["per_object"]["bowl"]["failure_rate"] == 1.0
    assert "wrong" in grid.tables().splitlines()[2]


def test_cli_writes_the_json_report(checkpoint_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "reports" / "grid.json"
    assert evaluate_module.main([str(checkpoint_path), "--layouts", "gen:1000", "--instructions", "paper",
                                 "--episodes", "2", "--stage", "1", "--json", str(out)]) == 0
    written = json.loads(out.read_text(encoding="utf-8"))
    assert [e["object"] for e in written["episodes"]] == ["bowl", "bread"]
    assert written["summary"]["per_split"]["held-out layout"]["episodes"] == 2
    assert [path.name for path in out.parent.iterdir()] == ["grid.json"]  # no temporary file left
    printed = capsys.readouterr().out
    assert "gen:1000" in printed and "held-out layout" in printed


def test_the_json_report_round_trips(report: evaluate_module.GridReport) -> None:
    assert json.loads(json.dumps(report.to_dict())) == report.to_dict()
    assert report.to_dict()["summary"] == report.summary()


def test_the_checkpoints_instruction_is_the_default(checkpoint_path: Path) -> None:
    grid = evaluate_module.evaluate_grid(checkpoint_path, "tiny", None, 2, stage=1)
    assert [e.object for e in grid.episodes] == ["bread", "vase"]  # the training objects
    assert {e.receptacle for e in grid.episodes} == {"fridge"}


@pytest.mark.parametrize(("arguments", "message"), [
    (["--layouts", "gen:5-2"], "gen:5-2"),
    (["--layouts", ""], "empty layout name"),
    (["--layouts", "gen:x"], "gen:x"),
    (["--layouts", "nowhere"], "nowhere"),
    (["--instructions", "tempaltes"], "'tempaltes' does not exist"),
    (["--instructions", "paper", "--objects", "apple"], "no instructions about apple"),
    (["--layouts", "gen:1000", "--episodes", "0"], "episodes must be >= 1"),
    (["--layouts", "gen:1000", "--layout", "tiny"], "--layout and --layouts exclude each other"),
    (["--layouts", "tiny", "--instructions", "paper", "--objects", "vase", "--stage", "7"], "stage 7 out of range"),
])
def test_cli_bad_input_is_one_line_and_exit_2(checkpoint_path: Path, capsys: pytest.CaptureFixture[str],
                                              arguments: list[str], message: str) -> None:
    assert evaluate_module.main([str(checkpoint_path), *arguments]) == 2
    error = capsys.readouterr().err
    assert error.startswith("icl evaluate: ") and error.count("\n") == 1 and message in error


def test_an_empty_instruction_file_or_an_unplayable_one_is_an_error(checkpoint_path: Path, tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty.txt"
    empty.write_text("# nothing yet\n", encoding="utf-8")
    assert evaluate_module.main([str(checkpoint_path), "--instructions", str(empty)]) == 2
    assert "is empty" in capsys.readouterr().err
    no_place = tmp_path / "find.txt"
    no_place.write_text("find the apple, take it\n", encoding="utf-8")
    assert evaluate_module.main([str(checkpoint_path), "--instructions", str(no_place), "--stage", "1"]) == 2
    assert "places nothing" in capsys.readouterr().err
    open_fridge = tmp_path / "open.txt"
    open_fridge.write_text("open the fridge, find the apple, take it, and place it in the fridge\n", encoding="utf-8")
    assert evaluate_module.main([str(checkpoint_path), "--instructions", str(open_fridge), "--stage", "1"]) == 2
    assert "needs 6 actions at stage 1; this model has 5" in capsys.readouterr().err


def test_a_grid_whose_every_cell_is_skipped_is_an_error(checkpoint_path: Path) -> None:
    potato = [plan for plan in TEMPLATES if plan.subtasks[0].object == "potato"]
    with pytest.raises(ValueError, match="every .layout, instruction. cell was skipped: tiny lacks potato"):
        evaluate_module.evaluate_grid(checkpoint_path, "tiny", potato, 2)
