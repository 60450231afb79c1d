"""Episode pictures and the oracle demo (``icl oracle-demo``)."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image
import pytest

from icl_bringup.core import oracle_demo as demo
from icl_sim_node.core.env import ICLKitchenEnv
from icl_sim_node.core.pictures import episode_picture, record_oracle_episode


def test_oracle_episode_record_ends_in_success_with_key_frames() -> None:
    env = ICLKitchenEnv(layout="tiny", image_size=32)
    frames, log, success = record_oracle_episode(env, seed=4)
    assert success and log[-1].endswith("success")
    completions = " + ".join(f.caption.split(": ", 1)[1] for f in frames if f.key)
    assert completions == "find bread + pick bread + goto fridge + place bread"
    start = env.world.reset(start_pose=frames[0].pose)
    assert frames[0].caption == "start" and len(frames) == env.oracle().distance(start) + 1
    assert all(f.image.shape == (32, 32, 3) for f in frames)


def test_episode_picture_is_a_png_with_frames_and_map(tmp_path: Path) -> None:
    env = ICLKitchenEnv(layout="tiny", image_size=32)
    frames, _, _ = record_oracle_episode(env, seed=1)
    path = episode_picture(env.world, frames, "test", tmp_path / "sub" / "picture.png")
    image = matplotlib.image.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 600
    with pytest.raises(ValueError, match="at least one frame"):
        episode_picture(env.world, [], "empty", tmp_path / "none.png")


def test_demo_runs_the_paper_instruction_and_saves_pictures(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert demo.main(["--layouts", "tiny", "--out", str(tmp_path), "--image-size", "48"]) == 0
    printed = capsys.readouterr().out
    for index, subtask in enumerate(("find bread", "pick bread", "goto fridge", "place bread")):
        assert f"completed {index}: {subtask}" in printed
    assert "success in" in printed
    assert (tmp_path / "oracle_tiny.png").stat().st_size > 10_000


@pytest.mark.parametrize(("options", "named"), [
    (["--instruction", "slice the bread"], "icl oracle-demo: layout 'tiny': unsupported verb 'slice'"),
    (["--instruction", "find the mug"], "icl oracle-demo: layout 'tiny': unknown object 'mug' in layout 'tiny'; present: "),
    (["--image-size", "8"], "icl oracle-demo: layout 'tiny': image_size 8 is not allowed; allowed: an int in 16..1024"),
])
def test_demo_with_bad_arguments_exits_2_naming_them(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                      options: list[str], named: str) -> None:
    assert demo.main(["--layouts", "tiny", "--out", str(tmp_path), *options]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith(named) and captured.out == ""
    assert list(tmp_path.iterdir()) == []


def test_demo_into_a_folder_it_cannot_make_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert demo.main(["--layouts", "tiny", "--out", str(blocker / "demo")]) == 2
    assert capsys.readouterr().err.startswith(f"icl oracle-demo: cannot write pictures to {blocker / 'demo'}: ")
    assert demo.main(["--layouts", "moon_base"]) == 2
    assert capsys.readouterr().err.startswith("icl oracle-demo: --layouts: unknown layout 'moon_base'; known: kitchen, ")
