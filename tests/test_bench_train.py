"""``bench/bench_train.py``: bad flags are refused by name; a short run writes every case and its
headline figures, each against the baseline of the same run."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_train  # noqa: E402


@pytest.mark.parametrize(("argv", "named"), [
    (["--updates", "0"], "--updates must be >= 1, got 0"),
    (["--rounds", "-1"], "--rounds must be >= 1, got -1"),
    (["--steps", "0"], "--steps must be >= 1, got 0"),
    (["--threads", "0"], "--threads must be >= 1, got 0"),
    (["--learning", "-5"], "--learning must be >= 0 episodes, got -5"),
    (["--updates", "many"], "invalid int value: 'many'"),
])
def test_bad_flags_exit_2_naming_the_problem(argv: list[str], named: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        bench_train.main(argv)
    assert exit_info.value.code == 2 and named in capsys.readouterr().err


@pytest.mark.slow
def test_a_short_run_writes_every_case_against_its_baseline(tmp_path: Path) -> None:
    output = tmp_path / "train.json"
    threads = torch.get_num_threads()
    assert bench_train.main(["--steps", "5", "--updates", "1", "--rounds", "1", "--output", str(output)]) == 0
    assert torch.get_num_threads() == 1  # the run's --threads, restored after the thread case
    torch.set_num_threads(threads)
    result = json.loads(output.read_text())
    assert result["env_steps_per_s"]["cached"] > 0 and result["env_steps_per_s"]["render_encode"] > 0
    assert set(result["update_precision"]["samples_per_s"]) == {"float32", "bfloat16"}
    assert result["update_precision"]["trainer_uses"] == (
        "bfloat16" if result["update_precision"]["native_bfloat16"] else "float32")
    assert len(result["update_threads"]["updates_per_s"]) in (1, 2)  # "1" and the CPU count (one key on 1 CPU)
    assert 0 < result["distinct_states"]["distinct_share"] < 1  # a random walk in the kitchen revisits states
    assert set(result["distinct_states"]["updates_per_s"]) == {"row_by_row", "distinct"}
    assert [figure["baseline_value"] > 0 and figure["value"] > 0 for figure in result["headline"]] == [True] * 5
    assert result["machine"]["cpus"] >= 1 and result["machine"]["cpu_model"]
