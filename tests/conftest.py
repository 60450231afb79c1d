"""Pytest fixtures shared by several test modules (rclpy, torch and the trainer are imported
only by the fixtures that need them). Helpers that are no fixtures: :mod:`ros_harness` (ROS
processes and clients) and :mod:`policy_fixtures` (training settings, graph helpers).
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

import pytest

if TYPE_CHECKING:
    from ros_harness import TestClient

# One torch thread in every test process and in the processes they start (``torch_threads = 0``,
# the trainer's default, reads it): two pytest-xdist workers share the machine's cores, and two
# processes spinning OpenMP threads on the same cores slow each other down many times over.
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session", autouse=True)
def temporary_files_under_pytests_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """This process's temporary files (the node and launch logs of :mod:`ros_harness`, the folders
    SB3's logger makes) go under pytest's base folder, which pytest prunes, instead of piling up in
    the system's. Only in this process: child processes and Ray keep theirs."""
    import tempfile

    previous, tempfile.tempdir = tempfile.tempdir, str(tmp_path_factory.mktemp("tempfile"))
    yield
    tempfile.tempdir = previous


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A checkpoint of a seconds-long training run on the paper's instruction (seeded; one per
    session): a real, loadable checkpoint with all five actions, not a good policy."""
    from icl_policy_node.core.train_config import TrainConfig
    from icl_policy_node.training.training_run import start_run
    from policy_fixtures import TINY_TRAINING

    folder = tmp_path_factory.mktemp("tiny_run")
    result = start_run(TrainConfig().replace(seed=3, **TINY_TRAINING, **{"run.runs_dir": str(folder)}), show_progress=False,
                       run_dir=folder / "run")
    yield result.model_path
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def encoder_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Untrained (seeded) sim-encoder weights: enough for tests of the trainer's mechanics."""
    import torch

    from icl_policy_node.core.encoders import SimCNN

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("encoder") / "encoder_sim.pt"
    torch.save(SimCNN().state_dict(), path)
    return path


@pytest.fixture
def ros_domain() -> int:
    """A ROS domain id of this test's own."""
    from ros_harness import next_domain_id

    return next_domain_id()


@pytest.fixture
def ros_client(ros_domain: int) -> Iterator["TestClient"]:
    """An rclpy client node on the test's domain, closed after the test."""
    from ros_harness import TestClient

    client = TestClient(ros_domain)
    try:
        yield client
    finally:
        client.close()
