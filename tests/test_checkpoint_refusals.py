"""Crafted checkpoints are refused at load with one clear reason, before anything of the size they
ask for is allocated: a config whose layers the weights do not have, an MDQN beyond the bound,
non-finite weights, and a file that refers to ``posix.system``. The policy's status JSON stays
valid JSON whatever the Q-values."""
from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from icl_policy_node.core.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from icl_policy_node.core.model import MAX_WEIGHTS
from icl_policy_node.core.policy import Policy
from icl_policy_node.core.policy_loader import CheckpointWatcher
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path

VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def shipped():
    return load_checkpoint(shipped_checkpoint_path())


def crafted(tmp_path: Path, checkpoint, name: str = "crafted.pt") -> Path:
    return save_checkpoint(tmp_path / name, checkpoint)


def with_layers(checkpoint, sizes: tuple[int, ...]):
    return replace(checkpoint, config=checkpoint.config.replace(**{"model.hidden_sizes": sizes}))


def test_a_config_with_layers_the_weights_lack_is_refused_naming_the_first_mismatch(tmp_path, shipped) -> None:
    path = crafted(tmp_path, with_layers(shipped, (1024, 1024)))
    with pytest.raises(CheckpointError, match=r"weights do not fit the MDQN its config describes: trunk.0.weight "
                                              r"should have shape \(1024, \d+\), the file's is of shape \(640, \d+\)"):
        Policy.from_checkpoint(path)


def test_a_config_beyond_the_parameter_bound_is_refused_before_it_is_built(tmp_path, shipped) -> None:
    path = crafted(tmp_path, with_layers(shipped, (8192,) * 8))  # within the config's bounds: ~470 M parameters
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(CheckpointError, match=rf"asks for an MDQN of [\d,]+ weights \(.*\); at most {MAX_WEIGHTS:,}"):
        Policy.from_checkpoint(path)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 200, f"the refusal allocated {grown_mb:.0f} MB"


def test_icl_evaluate_refuses_a_checkpoint_of_huge_layers_in_one_line_within_bounded_memory(tmp_path, shipped):
    path = crafted(tmp_path, with_layers(shipped, (8192,) * 8))
    completed = subprocess.run([str(VENV_BIN / "icl"), "evaluate", str(path), "--episodes", "1"], capture_output=True,
                               text=True, timeout=300)
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    assert completed.returncode == 2, completed.stderr
    assert completed.stderr.strip().count("\n") == 0 and "Traceback" not in completed.stderr, completed.stderr
    assert completed.stderr.startswith("icl evaluate: checkpoint config asks for an MDQN of ")
    assert peak_mb < 1500, f"icl evaluate peaked at {peak_mb:.0f} MB"


def test_non_finite_weights_are_refused_naming_the_tensor(tmp_path, shipped) -> None:
    for bad in (math.nan, math.inf):
        weights = {name: tensor.clone() for name, tensor in shipped.model_state.items()}
        weights["value.bias"][0] = bad
        path = crafted(tmp_path, replace(shipped, model_state=weights), f"bad-{bad}.pt")
        with pytest.raises(CheckpointError, match=r"is refused: its model_state holds 1 non-finite value\(s\) \(NaN "
                                                  r"or inf\) in 'value.bias'"):
            load_checkpoint(path)
    encoder = {name: tensor.clone() for name, tensor in shipped.encoder_state.items()}
    name = next(name for name, tensor in encoder.items() if tensor.is_floating_point())
    encoder[name].fill_(math.nan)
    path = crafted(tmp_path, replace(shipped, encoder_state=encoder), "bad-encoder.pt")
    watcher = CheckpointWatcher(path)
    outcome = watcher.poll()
    assert not outcome.loaded and watcher.policy is None
    assert f"its encoder_state holds {encoder[name].numel()} non-finite value(s)" in outcome.message


def test_weights_that_are_not_tensors_are_refused(tmp_path, shipped) -> None:
    path = crafted(tmp_path, replace(shipped, model_state={"trunk.0.weight": [1.0, 2.0]}))
    with pytest.raises(CheckpointError, match="its model_state is not a dict of tensors"):
        load_checkpoint(path)


class _RunsShell:
    def __reduce__(self):
        return (os.system, ("echo this must never run",))


@pytest.mark.parametrize("zip_format", [True, False], ids=["zip", "legacy"])
def test_a_file_referring_to_posix_system_is_named_unsafe_not_corrupt(tmp_path, zip_format: bool) -> None:
    path = tmp_path / "unsafe.pt"
    torch.save({"format": "icl-mdqn", "payload": _RunsShell()}, path, _use_new_zipfile_serialization=zip_format)
    with pytest.raises(CheckpointError) as refused:
        load_checkpoint(path)
    message = str(refused.value)
    assert message.endswith(f"it refers to {os.system.__module__}.system, an unsafe global the safe loader refuses "
                            "(it could run code)")
    assert "corrupt" not in message


def test_a_module_is_refused_as_not_tensors_and_corrupt_bytes_as_corrupt(tmp_path) -> None:
    module = tmp_path / "module.pt"
    torch.save({"format": "icl-mdqn", "net": torch.nn.Linear(2, 2)}, module)
    with pytest.raises(CheckpointError, match=r"refers to torch.nn.modules.linear.Linear, an unsafe global"):
        load_checkpoint(module)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"PK\x03\x04" + os.urandom(64))
    with pytest.raises(CheckpointError, match=r"corrupt or truncated"):
        load_checkpoint(garbage)


@pytest.mark.ros
def test_the_status_json_never_carries_nan(ros_domain: int) -> None:
    from icl_policy_node.ros.policy_node import PolicyNode, finite_or_none
    from ros_harness import capture_publishers, node_in_process

    assert [finite_or_none(v) for v in (1.23456, math.nan, -math.inf, 2)] == [1.2346, None, None, 2]
    with node_in_process(ros_domain, PolicyNode) as policy:
        sent = capture_publishers(policy)
        policy._publish_status(0, [math.nan, math.inf, 0.5])
        text = sent[policy.status_pub.topic_name][-1].data

    def no_constants(name: str) -> None:
        raise AssertionError(f"{name} in the status JSON")

    assert json.loads(text, parse_constant=no_constants)["q_values"] == [None, None, 0.5]
