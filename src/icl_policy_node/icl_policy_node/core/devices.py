"""Where the networks run: ``auto`` (the GPU when torch sees one, else the CPU), ``cpu`` or ``cuda``;
and on how many CPU threads (:func:`resolve_threads`).

Nothing else in the package assumes CUDA: the trainer, ``icl evaluate`` and the policy node all
resolve their ``device`` setting here, and checkpoints hold CPU tensors whatever device wrote them.
"""
from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # torch is imported where a device is resolved: a config's checks need none of it
    import torch

DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")
#: The most torch threads a ``torch_threads`` setting may ask for (``torch.set_num_threads`` overflows
#: on huge values).
MAX_TORCH_THREADS = 1024


class DeviceError(ValueError):
    """A device that is unknown or not present; the message names the devices available."""


def available_devices() -> list[str]:
    """The devices this process can use: ``cpu``, and ``cuda:0`` ... when torch sees GPUs."""
    import torch

    return ["cpu"] + [f"cuda:{index}" for index in range(torch.cuda.device_count())]


def resolve_device(name: str) -> "torch.device":
    """The torch device for a ``device`` setting (``auto``, ``cpu``, ``cuda`` or ``cuda:N``).

    ``cuda`` without a GPU (or ``cuda:N`` past the last one) is a :class:`DeviceError` naming the
    devices available.
    """
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or name.startswith("cuda:"):
        index = name.partition(":")[2]
        if not torch.cuda.is_available() or (index and (not index.isdigit() or int(index) >= torch.cuda.device_count())):
            raise DeviceError(f"device {name!r} is not available (torch {torch.__version__} sees no such GPU); "
                              f"available: {', '.join(['auto'] + available_devices())}")
        return torch.device(name)
    raise DeviceError(f"unknown device {name!r}; use one of: {', '.join(DEVICES)} (or cuda:N)")


def native_bfloat16(device: "torch.device") -> bool:
    """Whether ``device`` computes bfloat16 matrix multiplies natively: a CUDA GPU that supports them,
    or a CPU whose oneDNN has bfloat16 kernels (AVX-512 BF16 / AMX). On other CPUs (AVX2 only)
    bfloat16 autocast is emulated and measured 8x slower than float32 (docs/learning.md)."""
    import torch

    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def resolve_threads(requested: int) -> int:
    """Torch's intra-op threads for a ``torch_threads`` setting: ``requested``, or for 0 the
    ``OMP_NUM_THREADS`` environment variable where it is a positive integer, else one per CPU this
    process may run on (a training run then uses the whole machine)."""
    if requested > 0:
        return requested
    from_environment = os.environ.get("OMP_NUM_THREADS", "").strip()
    if from_environment.isdigit() and int(from_environment) > 0:
        return int(from_environment)
    return len(os.sched_getaffinity(0))
