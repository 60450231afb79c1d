"""Smoke test of the installed icl_policy_node (``colcon test``; the full suite is ``make test``)."""
import numpy as np
import pytest

from icl_instruction_node.core.parser import parse_instruction
from icl_policy_node.core.checkpoint import CheckpointError, load_checkpoint
from icl_policy_node.core.policy import Policy
from icl_policy_node.ros.shipped_checkpoint import shipped_checkpoint_path


def test_the_shipped_checkpoint_is_installed_and_acts() -> None:
    policy = Policy.from_checkpoint(shipped_checkpoint_path(), device="cpu")
    size = policy.config.task.image_size
    action, q_values = policy.act(np.zeros((size, size, 3), np.uint8), parse_instruction("find the bread"))
    assert 0 <= action < len(q_values) and np.isfinite(q_values).all()


def test_a_file_that_is_no_checkpoint_is_refused(tmp_path) -> None:
    path = tmp_path / "model.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_checkpoint(path)
