"""Checkpoints: round trip, atomic writes, and clear errors for foreign, old, corrupt or hostile files."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from icl_instruction_node.core.parser import PAPER_PLAN
from icl_instruction_node.core.tokenizer import build_vocabulary
from icl_policy_node.core.checkpoint import (FORMAT_VERSION, Checkpoint, CheckpointError, export_policy, load_checkpoint,
                                        save_checkpoint)
from icl_policy_node.core.train_config import TrainConfig
from icl_policy_node.core.encoders import SimCNN
from icl_policy_node.core.model import build_q_network


def make_checkpoint(n_actions: int = 5, stage: int = 3, config: TrainConfig | None = None) -> Checkpoint:
    """A checkpoint of an untrained MDQN for the paper's plan (seeded)."""
    torch.manual_seed(0)
    config = config or TrainConfig().replace(**{"task.layout": "tiny", "task.image_size": 64})
    vocabulary = build_vocabulary(PAPER_PLAN.stages)
    encoder = SimCNN()
    network = build_q_network(SimCNN.feature_dim, vocabulary.embedding_matrix(), n_actions)
    return Checkpoint(config, vocabulary.to_dict(), PAPER_PLAN.to_dict(), stage, n_actions, "sim",
                      encoder.state_dict(), network.state_dict(), {"progress": '{"episodes": 3}'})


def test_round_trip(tmp_path: Path) -> None:
    original = make_checkpoint()
    path = save_checkpoint(tmp_path / "sub" / "model.pt", original)
    loaded = load_checkpoint(path)
    assert loaded.config == original.config
    assert loaded.vocabulary == original.vocabulary and loaded.plan == original.plan
    assert (loaded.stage, loaded.n_actions, loaded.encoder_name) == (3, 5, "sim")
    assert loaded.training_state == original.training_state
    for key, value in original.model_state.items():
        assert torch.equal(loaded.model_state[key], value)
    for key, value in original.encoder_state.items():
        assert torch.equal(loaded.encoder_state[key], value)
    assert [p.name for p in path.parent.iterdir()] == ["model.pt"]  # no temp file left behind


def test_saving_again_replaces_the_file_whole(tmp_path: Path) -> None:
    path = tmp_path / "latest.pt"
    save_checkpoint(path, make_checkpoint(stage=1))
    save_checkpoint(path, make_checkpoint(stage=2))
    assert load_checkpoint(path).stage == 2
    assert len(list(tmp_path.iterdir())) == 1


def test_other_format_version_is_a_clear_error(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "model.pt", make_checkpoint())
    payload = torch.load(path, weights_only=True)
    payload["format_version"] = FORMAT_VERSION + 1
    torch.save(payload, path)
    expected = f"format version {FORMAT_VERSION + 1}; this icl-ros reads version {FORMAT_VERSION}"
    with pytest.raises(CheckpointError, match=expected):
        load_checkpoint(path)


def test_truncated_and_corrupt_files_are_clear_errors(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "model.pt", make_checkpoint())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_checkpoint(path)
    path.write_bytes(b"\x00garbage" * 100)
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")


def test_an_empty_or_barely_started_file_names_its_reason(tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"is empty \(0 bytes\): truncated, or still being written$"):
        load_checkpoint(path)
    path.write_bytes(b"\x80\x02")  # a pickle cut after its header: torch's EOFError has no message
    with pytest.raises(CheckpointError, match=r"not a valid icl-mdqn checkpoint: it is corrupt or truncated \(EOFError\)$"):
        load_checkpoint(path)


def test_a_plain_state_dict_is_not_a_checkpoint(tmp_path: Path) -> None:
    path = tmp_path / "weights.pt"
    torch.save(SimCNN().state_dict(), path)
    with pytest.raises(CheckpointError, match="not a valid icl-mdqn checkpoint: it is a torch file of something else"):
        load_checkpoint(path)


class _Hostile:
    """Pickles into a call that would create a file when unpickled without weights_only."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (Path.touch, (self.marker,))


def test_loading_never_runs_code_from_the_file(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "hostile.pt"
    torch.save({"format": "icl-mdqn", "format_version": FORMAT_VERSION, "payload": _Hostile(marker)}, path)
    with pytest.raises(CheckpointError, match="refers to .*, an unsafe global the safe loader refuses"):
        load_checkpoint(path)
    assert not marker.exists()


def _foreign_files(folder: Path) -> dict[str, Path]:
    """Files torch refuses to load weights-only, each for another reason."""
    import pickle

    files = {"random bytes": folder / "random.pt", "a plain pickle": folder / "plain.pt",
             "a torch module": folder / "module.pt", "hostile": folder / "hostile.pt"}
    files["random bytes"].write_bytes(bytes(range(256)) * 4)
    files["a plain pickle"].write_bytes(pickle.dumps({"weights": [1, 2]}, protocol=4))
    torch.save({"model": torch.nn.Linear(2, 2)}, files["a torch module"])
    torch.save({"payload": _Hostile(folder / "pwned")}, files["hostile"])
    return files


def test_a_file_torch_refuses_is_named_without_torch_s_own_advice(tmp_path: Path,
                                                                 recwarn: pytest.WarningsRecorder) -> None:
    for what, path in _foreign_files(tmp_path).items():
        with pytest.raises(CheckpointError) as refused:
            load_checkpoint(path)
        message = str(refused.value)
        assert message.startswith(f"checkpoint {str(path)!r} is not a valid icl-mdqn checkpoint: "), what
        assert "\n" not in message and len(message) < 250, (what, message)
        for torch_text in ("file an issue", "weights_only", "torch.load", "PyTorch"):
            assert torch_text not in message, (what, message)
    assert not [w for w in recwarn if "pickle" in str(w.message)], "torch's pickle-protocol warning is not shown"
    assert "it refers to torch.nn.modules.linear.Linear, an unsafe global" in str(
        pytest.raises(CheckpointError, load_checkpoint, tmp_path / "module.pt").value)


def test_malformed_fields_are_clear_errors(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "model.pt", make_checkpoint())
    payload = torch.load(path, weights_only=True)
    payload["config"] = '{"no_such_field": 1}'
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="malformed.*no_such_field"):
        load_checkpoint(path)


def test_exported_policy_drops_only_the_training_state(tmp_path: Path) -> None:
    original = make_checkpoint()
    original.training_state["learner"] = {"online": {"w": torch.zeros(1000, 100)}}
    source = save_checkpoint(tmp_path / "model.pt", original)
    exported = export_policy(source, tmp_path / "shipped" / "policy.pt")
    loaded = load_checkpoint(exported)
    assert loaded.training_state == {}
    assert exported.stat().st_size < source.stat().st_size
    for key, value in original.model_state.items():
        assert torch.equal(loaded.model_state[key], value)
    assert (loaded.stage, loaded.n_actions, loaded.config) == (original.stage, original.n_actions, original.config)
