"""Checkpoints (DESIGN.md): one file per save, written to a temp name and renamed into place.

A file holds the Q-network weights, the frozen encoder's weights, the config, the vocabulary,
the plan, the stage, the action count and a format version; optionally the training state
(target network, optimizer, trainer progress, RNG states) for ``icl train --resume``.
Loading uses ``torch.load(..., weights_only=True)``, so a file can never run code; a file of
another format version, or a corrupt, truncated, foreign or unsafe one (one that refers to Python
objects such as ``posix.system``), is a :class:`CheckpointError` that names the file and the
reason in a few words (never torch's own advice text). Weights that are not finite (NaN, inf)
are refused at load, naming the tensor. Files are
device-independent: every tensor is saved on the CPU and loaded with ``map_location`` (the CPU
unless asked otherwise), so a run trained on a GPU resumes on a CPU and the other way round.
"""
from __future__ import annotations

import json
import re
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from icl_common.core.atomic_files import write_atomically
from icl_policy_node.core.train_config import ConfigError, TrainConfig

FORMAT_NAME = "icl-mdqn"
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be written or read; the message names the file and the reason."""


@dataclass
class Checkpoint:
    """What one checkpoint file holds (see the module docstring)."""

    config: TrainConfig
    vocabulary: dict[str, Any]
    plan: dict[str, Any]
    stage: int
    n_actions: int
    encoder_name: str
    encoder_state: dict[str, torch.Tensor]
    model_state: dict[str, torch.Tensor]
    training_state: dict[str, Any] = field(default_factory=dict)


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Path:
    """Write ``checkpoint`` to ``path`` atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    payload = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "config": checkpoint.config.to_json(),
        "vocabulary": json.dumps(checkpoint.vocabulary),
        "plan": json.dumps(checkpoint.plan),
        "stage": int(checkpoint.stage),
        "n_actions": int(checkpoint.n_actions),
        "encoder_name": checkpoint.encoder_name,
        "encoder_state": checkpoint.encoder_state,
        "model_state": checkpoint.model_state,
        "training_state": checkpoint.training_state,
    }
    payload = on_cpu(payload)
    try:
        write_atomically(path, lambda stream: torch.save(payload, stream))
    except OSError as error:
        raise CheckpointError(f"cannot write checkpoint {str(path)!r}: {error}") from None
    return path


def on_cpu(value: Any) -> Any:
    """``value`` with every tensor in it (nested dicts, lists, tuples) moved to the CPU."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {key: on_cpu(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(on_cpu(item) for item in value)
    return value


def load_checkpoint(path: str | Path, map_location: torch.device | str = "cpu") -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`, its tensors on ``map_location``;
    anything else is a :class:`CheckpointError`."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {str(path)!r} is empty (0 bytes): truncated, or still being written")
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols of foreign files
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # torch raises many types for truncated, corrupt or hostile files
        raise CheckpointError(f"checkpoint {str(path)!r} is not a valid {FORMAT_NAME} checkpoint: "
                              f"{_unreadable_reason(error)}") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_NAME:
        raise CheckpointError(f"checkpoint {str(path)!r} is not a valid {FORMAT_NAME} checkpoint: it is a torch file "
                              f"of something else (no {FORMAT_NAME} format field)")
    version = payload.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format version {version!r}; "
                              f"this icl-ros reads version {FORMAT_VERSION}")
    for part in ("model_state", "encoder_state"):
        problem = _state_problem(payload.get(part))
        if problem:
            raise CheckpointError(f"checkpoint {str(path)!r} is refused: its {part} {problem}")
    try:
        return Checkpoint(
            config=TrainConfig.from_dict(json.loads(payload["config"])),
            vocabulary=json.loads(payload["vocabulary"]),
            plan=json.loads(payload["plan"]),
            stage=int(payload["stage"]),
            n_actions=int(payload["n_actions"]),
            encoder_name=str(payload["encoder_name"]),
            encoder_state=payload["encoder_state"],
            model_state=payload["model_state"],
            training_state=payload.get("training_state") or {},
        )
    except (KeyError, TypeError, ValueError, ConfigError) as error:
        raise CheckpointError(f"checkpoint {str(path)!r} is malformed: {error!r}") from None


def _state_problem(state: Any) -> str | None:
    """What is wrong with a state dict of a checkpoint (None if nothing): not a dict of tensors, or
    a tensor with values that are not finite (the first one, by name)."""
    if not isinstance(state, dict) or not all(isinstance(value, torch.Tensor) for value in state.values()):
        return "is not a dict of tensors"
    for name, tensor in state.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            bad = int((~torch.isfinite(tensor)).sum())
            return (f"holds {bad} non-finite value(s) (NaN or inf) in {str(name)[:80]!r}: a diverged or "
                    "tampered run, never a policy")
    return None


#: torch's phrasings of a refused global: ``Trying to load unsupported GLOBAL posix.system whose
#: module posix is blocked`` and ``Unsupported global: GLOBAL x.y was not an allowed global``.
_REFUSED_GLOBAL = re.compile(r"(?:unsupported GLOBAL|Unsupported global: GLOBAL) ([\w.]+)", re.IGNORECASE)
#: The line of torch's weights-only refusal that says what it met (the rest is advice).
_WEIGHTS_ONLY_DETAIL = re.compile(r"^((?:Trying to|Unsupported|Can only) .{0,120})", re.MULTILINE)


def _unreadable_reason(error: Exception) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in a few words of our own (torch's text
    is pages of advice about its internals): an unsafe file (a Python object it refers to, which the
    safe loader, ``weights_only=True``, refuses), other content that is not tensors and plain data,
    or a corrupt or truncated one."""
    text = str(error)
    refused = _REFUSED_GLOBAL.search(text)
    if refused:
        return f"it refers to {refused.group(1)}, an unsafe global the safe loader refuses (it could run code)"
    detail = _WEIGHTS_ONLY_DETAIL.search(text) if "Weights only load failed" in text else None
    if detail and not detail.group(1).startswith("Unsupported operand"):  # an operand: bytes, not content
        return (f"the safe loader refused its contents, which are not just tensors and plain data "
                f"({detail.group(1).rstrip('.')[:80]})")
    return f"it is corrupt or truncated ({type(error).__name__})"


def export_policy(source: str | Path, destination: str | Path) -> Path:
    """Copy a checkpoint without its training state (what a policy needs: a few MB instead of ~12)."""
    return save_checkpoint(destination, replace(load_checkpoint(source), training_state={}))
