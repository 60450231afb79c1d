"""``icl train --resume``: a killed run continues from its last checkpoint and loses nothing saved."""
from __future__ import annotations

from pathlib import Path

import pytest

from icl_policy_node.training import train_cli
from icl_policy_node.core.checkpoint import load_checkpoint
from icl_policy_node.training.metrics import read_metrics
from icl_policy_node.training.training_run import ResumeError, resume_run, start_run
from policy_fixtures import tiny_config




class Killed(Exception):
    """Stands in for the process being killed in the middle of a stage."""


def kill_after(episodes: int):
    def callback(report: dict) -> None:
        if report["stage"] == 2 and report["episode"] == episodes:
            raise Killed

    return callback


@pytest.mark.slow  # it trains
@pytest.mark.parametrize("guide_fraction", [0.0, 0.5])  # 0.5: the resumed stage 2 reloads its guide
def test_resume_continues_from_the_last_checkpoint(tmp_path: Path, encoder_file: Path, guide_fraction: float) -> None:
    config = tiny_config(tmp_path, encoder_file, **{"run.checkpoint_every": 10, "exploration.guide_fraction": guide_fraction})
    with pytest.raises(Killed):
        start_run(config, progress_callback=kill_after(12), show_progress=False)
    (run_dir,) = tmp_path.iterdir()
    saved = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    saved_episodes = [row["episode"] for row in read_metrics(run_dir / "metrics.csv")]
    assert saved.stage == 1 and saved.n_actions == 4  # killed in stage 2, after a save in stage 2
    stage1_rows = [row for row in read_metrics(run_dir / "metrics.csv") if row["stage"] == 1]

    result = resume_run(run_dir, show_progress=False)
    rows = read_metrics(run_dir / "metrics.csv")
    assert [row["episode"] for row in rows] == list(range(1, len(rows) + 1))  # no gap, no duplicate
    assert [row for row in rows if row["stage"] == 1] == stage1_rows  # what was saved is kept as it was
    assert len(rows) > max(saved_episodes) - 10
    assert [s["stage"] for s in result.stages] == [1, 2]
    final = load_checkpoint(result.model_path)
    assert final.n_actions == 4 and final.stage == 1
    guided = [row["guided"] for row in rows if row["stage"] == 2]
    assert (sum(guided) > 0) == (guide_fraction > 0)


@pytest.mark.slow  # it trains
def test_resume_with_a_different_config_is_refused(tmp_path: Path, encoder_file: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    config = tiny_config(tmp_path, encoder_file, **{"task.instruction": "find the bread", "curriculum.stage_episodes": 20})
    result = start_run(config, show_progress=False)
    with pytest.raises(ResumeError, match="seed: run has 3, asked 4"):
        resume_run(result.run_dir, {"seed": 4}, show_progress=False)
    assert train_cli.main(["--resume", str(result.run_dir), "--maxtime", "99", "--no-progress"]) == 2
    assert "maxtime: run has 25, asked 99" in capsys.readouterr().err
    with pytest.raises(ResumeError, match="is not a run folder"):
        resume_run(tmp_path / "nothing-here", show_progress=False)


@pytest.mark.slow  # it trains
def test_resume_may_change_the_device_and_loads_with_map_location(tmp_path: Path, encoder_file: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    from icl_policy_node.training import training_run

    config = tiny_config(tmp_path, encoder_file, **{"run.checkpoint_every": 10, "run.device": "auto"})
    with pytest.raises(Killed):
        start_run(config, progress_callback=kill_after(12), show_progress=False)
    (run_dir,) = tmp_path.iterdir()
    locations: list[object] = []
    real_load = training_run.load_checkpoint

    def spy(path: Path, map_location: object = "cpu") -> object:
        locations.append(map_location)
        return real_load(path, map_location=map_location)

    monkeypatch.setattr(training_run, "load_checkpoint", spy)
    result = resume_run(run_dir, {"run.device": "cpu"}, show_progress=False)  # another device setting: allowed
    assert locations == [torch.device("cpu")]
    assert [s["stage"] for s in result.stages] == [1, 2]
    assert all(value.device.type == "cpu" for value in load_checkpoint(result.model_path).model_state.values())


@pytest.mark.slow  # it trains
def test_ctrl_c_saves_a_checkpoint_says_how_to_resume_and_exits_130(tmp_path: Path, encoder_file: Path) -> None:
    """``icl train`` as a user runs it: SIGINT in the middle of a stage leaves ``latest.pt`` at the
    interrupt (not the last periodic save), one line naming the resume command, exit 130, and a run
    that resumes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    argv = [sys.executable, "-c", "import sys; from icl_policy_node.training.train_cli import main; sys.exit(main())",
            "--instruction", "find the bread", "--layout", "tiny", "--image-size", "64", "--objects", "bread",
            "--encoder-weights", str(encoder_file), "--stage-episodes", "100000", "--runs-dir", str(tmp_path),
            "--no-progress", "--set", "run.n_envs=2", "--set", "run.checkpoint_every=100000", "--set",
            "optimisation.learning_starts=8", "--set", "optimisation.batch_size=8", "--set", "task.maxtime=10"]
    process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            rows = list(tmp_path.glob("*/metrics.csv"))
            if rows and rows[0].stat().st_size > 2000:  # some episodes are on disk: training is under way
                break
            time.sleep(0.5)
        else:
            pytest.fail("training did not start within 240 s")
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    (run_dir,) = tmp_path.iterdir()
    assert process.returncode == 130, err[-2000:]
    assert "Traceback" not in err
    assert f"resume with: icl train --resume {run_dir}" in err
    saved = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
    import json

    episodes = json.loads(saved.training_state["progress"])["episodes"]
    assert episodes > 0 and episodes >= len(read_metrics(run_dir / "metrics.csv")) - 2  # saved at the interrupt


@pytest.mark.parametrize("text, message", [
    ("{not json", "is not a config this trainer can resume"),
    ('{"seed": "one"}', "seed must be an int"),
    ('{"task": {"maxtime": "long"}}', "maxtime has the wrong type"),
    ('{"task": 7}', "must be an object"),
    ("[" * 100_000 + "]" * 100_000, "is not a config this trainer can resume"),
])
def test_a_run_folder_whose_config_is_broken_is_refused_in_one_line(tmp_path: Path, text: str, message: str,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "config.json").write_text(text)
    assert train_cli.main(["--resume", str(run_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
