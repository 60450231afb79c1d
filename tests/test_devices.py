"""``--device auto|cpu|cuda``: resolution, the clear error without a GPU (trainer, evaluate, policy),
and device-independent checkpoints."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from icl_policy_node.core.checkpoint import load_checkpoint, on_cpu, save_checkpoint
from icl_policy_node.core.devices import DeviceError, available_devices, resolve_device
from icl_policy_node.core.policy import Policy
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.training import evaluate as evaluate_module
from icl_policy_node.training import train_cli
from test_checkpoint import make_checkpoint


@pytest.fixture
def no_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """Behave as on a machine without a GPU, whatever this one has."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 0)


def test_auto_is_the_cpu_without_a_gpu(no_gpu: None) -> None:
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    assert available_devices() == ["cpu"]


def test_cuda_without_a_gpu_names_the_devices_available(no_gpu: None) -> None:
    for name in ("cuda", "cuda:0"):
        with pytest.raises(DeviceError, match=f"device '{name}' is not available .*; available: auto, cpu$"):
            resolve_device(name)
    with pytest.raises(DeviceError, match="unknown device 'tpu'"):
        resolve_device("tpu")
    with pytest.raises(ConfigError, match="unsupported run.device 'gpu'; supported: auto, cpu, cuda"):
        TrainConfig().replace(**{"run.device": "gpu"})


def test_train_cli_with_cuda_and_no_gpu_is_exit_2_and_starts_nothing(
        no_gpu: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert train_cli.main(["--device", "cuda", "--runs-dir", str(tmp_path), "--no-progress"]) == 2
    assert "device 'cuda' is not available" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_evaluate_and_policy_with_cuda_and_no_gpu(no_gpu: None, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = save_checkpoint(tmp_path / "model.pt", make_checkpoint(n_actions=4, stage=1))
    assert evaluate_module.main([str(path), "--device", "cuda", "--episodes", "1"]) == 2
    assert "available: auto, cpu" in capsys.readouterr().err
    with pytest.raises(DeviceError, match="available: auto, cpu"):
        Policy.from_checkpoint(path, "cuda")
    assert Policy.from_checkpoint(path, "cpu").device == torch.device("cpu")


def test_checkpoints_hold_cpu_tensors_and_load_with_map_location(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    nested = {"a": torch.ones(2), "b": [torch.zeros(1), (torch.ones(1), 3)], "c": "text"}
    moved = on_cpu(nested)
    assert moved["b"][1][1] == 3 and moved["c"] == "text" and moved["a"].device.type == "cpu"
    path = save_checkpoint(tmp_path / "model.pt", make_checkpoint(n_actions=4, stage=1))
    seen: list[object] = []
    real_load = torch.load

    def spy(*args: object, **kwargs: object) -> object:
        seen.append(kwargs.get("map_location"))
        return real_load(*args, **kwargs)

    monkeypatch.setattr(torch, "load", spy)
    loaded = load_checkpoint(path, map_location=torch.device("cpu"))
    assert seen == [torch.device("cpu")]
    assert all(value.device.type == "cpu" for value in loaded.model_state.values())


def test_torch_threads_zero_is_omp_num_threads_else_one_per_cpu(monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    from icl_policy_node.core.devices import resolve_threads

    assert resolve_threads(3) == 3  # asked for: taken as it is
    monkeypatch.setenv("OMP_NUM_THREADS", "5")
    assert resolve_threads(0) == 5
    for unusable in ("0", "two", "", "-1"):  # not a positive integer: one per CPU this process may use
        monkeypatch.setenv("OMP_NUM_THREADS", unusable)
        assert resolve_threads(0) == len(os.sched_getaffinity(0))
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert resolve_threads(0) == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("threads", [-1, 10**30])
def test_a_torch_threads_out_of_range_is_refused_by_name(threads: int) -> None:
    """Negative, or so large that ``torch.set_num_threads`` would overflow: the trainer's and the
    policy node's configs both refuse it."""
    from icl_policy_node.core.policy_config import PolicyNodeConfig
    from icl_policy_node.core.train_config import ConfigError, TrainConfig

    with pytest.raises(ConfigError, match="torch_threads"):
        TrainConfig().replace(**{"run.torch_threads": threads})
    with pytest.raises(ValueError, match="torch_threads"):
        PolicyNodeConfig(torch_threads=threads)


def test_train_cli_with_a_huge_torch_threads_is_exit_2_naming_it(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from icl_policy_node.training.train_cli import main

    assert main(["--set", f"run.torch_threads={10**30}", "--runs-dir", str(tmp_path), "--no-progress"]) == 2
    assert "torch_threads must be in [0, 1024]" in capsys.readouterr().err
    assert not any(tmp_path.iterdir()), "nothing started"
