"""A trained MDQN as a greedy policy (no rclpy): what the ROS policy node and ``icl evaluate`` use.

``Policy.from_checkpoint(path).act(image, plan) -> (action, q_values)`` runs the frozen encoder
on the raw camera image, then the Q network on the plan's model text, and picks the best of the
actions the plan allows (3 to 5, :attr:`~icl_instruction_node.core.plan.Plan.n_actions`). It takes
a :class:`Plan` (a stage of one: :meth:`Plan.stage`), never a text: parse instructions first.
The encoder and the network run on ``device`` (``auto``: a GPU when there is one). A model that
reads several frames (``history_frames`` > 1) acts on an episode's
:class:`~icl_policy_node.core.feature_history.FeatureHistory`: ``act(image, plan, history=h)``
with one history per episode. A checkpoint whose config describes another MDQN than its weights
(or one over :data:`~icl_policy_node.core.model.MAX_WEIGHTS`) is refused before the network is built.

A frame's path is kept short (docs/ros.md, "Latency"): the LSTM's text features depend only on the
plan's model text and the weights, so they are computed once per text (the newest
:data:`TEXT_CACHE_SIZE` texts are kept), and the encoder runs channels-last (the camera's layout)
on the one image, without the batching of :meth:`FrozenEncoder.encode`. The Q-values are those
of the full network (``tests/test_policy_node.py``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from icl_instruction_node.core.plan import Plan
from icl_instruction_node.core.tokenizer import Vocabulary

from icl_policy_node.core.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from icl_policy_node.core.devices import resolve_device
from icl_policy_node.core.encoders import EncoderError, build_encoder, images_to_tensor
from icl_policy_node.core.greedy import masked_argmax
from icl_policy_node.core.feature_history import FeatureHistory, newest_frame, stacked_dim
from icl_policy_node.core.loop_guard import LoopGuard
from icl_policy_node.core.model import ModelSizeError, TextEncodings, build_q_network

#: How many plan texts' LSTM features a policy keeps (plans arrive from anyone on the domain).
TEXT_CACHE_SIZE = 64


class Policy:
    """Greedy MDQN policy of one checkpoint."""

    def __init__(self, checkpoint: Checkpoint, device: str = "auto") -> None:
        self.device = resolve_device(device)
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.plan = Plan.from_dict(checkpoint.plan)
        self.vocabulary = Vocabulary.from_dict(checkpoint.vocabulary)
        try:
            self.encoder = build_encoder(checkpoint.encoder_name, checkpoint.encoder_state).to(self.device)
        except EncoderError as error:
            raise CheckpointError(f"checkpoint encoder does not load: {error}") from None
        self.encoder.network.to(memory_format=torch.channels_last)  # the camera's H x W x 3 layout
        self.history_frames = self.config.model.history_frames
        self.input_dim = stacked_dim(self.encoder.feature_dim, self.history_frames)  # the network's image input
        embedding = np.zeros((len(self.vocabulary), 50), np.float32)
        build = lambda: build_q_network(self.input_dim, embedding, checkpoint.n_actions,  # noqa: E731
                                        self.config.model.lstm_hidden, self.config.model.hidden_sizes)
        try:
            with torch.device("meta"):  # the shapes the config asks for, without allocating them
                _check_network_fits(build(), checkpoint.model_state)
        except ModelSizeError as error:
            raise CheckpointError(f"checkpoint config asks for {error}") from None
        self.network = build()
        try:
            self.network.load_state_dict(checkpoint.model_state)
        except RuntimeError as error:
            raise CheckpointError(f"checkpoint weights do not fit the MDQN: {error}") from None
        self.network.to(self.device).eval()
        self.text_encodings = TextEncodings(self.network, bound=TEXT_CACHE_SIZE)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "auto") -> "Policy":
        """Load a policy onto ``device``; a missing, corrupt or foreign file is a :class:`CheckpointError`,
        a device that is not present a :class:`~icl_policy_node.core.devices.DeviceError`."""
        return cls(load_checkpoint(path), device)

    @property
    def n_actions(self) -> int:
        """Actions of the network's head (the last trained stage's count)."""
        return self.network.n_actions

    def tokens(self, plan: Plan) -> np.ndarray:
        """The plan's model text as the network reads it: 1 x ``max_tokens`` vocabulary ids."""
        return np.asarray(self.vocabulary.encode(plan.model_text, self.config.model.max_tokens), dtype=np.int64)[None]

    def text_features(self, plan: Plan) -> torch.Tensor:
        """The LSTM's features (1 x hidden, on the policy's device) of the plan's model text, kept
        per text (the newest :data:`TEXT_CACHE_SIZE`)."""
        return self.text_encodings.rows(self.tokens(plan))

    def allowed_actions(self, plan: Plan) -> np.ndarray:
        """Bool over the first ``plan.n_actions`` actions of the head: the plan's :attr:`~Plan.action_ids`;
        a plan that needs more actions than the head has is a ``ValueError`` saying so."""
        _check_plan(plan)
        if plan.n_actions > self.n_actions:
            raise ValueError(f"the plan needs {plan.n_actions} actions but this model was trained with "
                             f"{self.n_actions}; it can follow stages of up to {self.n_actions} actions")
        allowed = np.zeros(plan.n_actions, dtype=bool)
        allowed[list(plan.action_ids)] = True
        return allowed

    @torch.inference_mode()
    def act_features(self, features: np.ndarray, plan: Plan, guard: LoopGuard | None = None) -> tuple[int, list[float]]:
        """Greedy action (among the plan's :attr:`~Plan.action_ids`; with a ``guard``, its choice on
        these features) and the Q-values of the plan's head from the model's image input for
        ``plan``: frozen features (feature_dim,), or their stack over :attr:`history_frames` frames."""
        allowed = self.allowed_actions(plan)
        features = np.asarray(features, dtype=np.float32)
        if features.shape != (self.input_dim,):
            raise ValueError(f"the model's image input is ({self.input_dim},) ({self.history_frames} frame(s) of "
                             f"{self.encoder.feature_dim} features), got shape {features.shape}")
        image = torch.from_numpy(features[None]).to(self.device)
        q = self.network.q_from_text(image, self.text_features(plan))[0, :len(allowed)].cpu()
        ids, values = list(plan.action_ids), [float(v) for v in q]
        if guard is not None:  # it keys on the view: the newest frame of a history stack
            return guard.choose(newest_frame(features, self.encoder.feature_dim), values, ids), values
        return int(masked_argmax(q.numpy(), allowed)), values

    @torch.inference_mode()
    def encode(self, image: np.ndarray) -> np.ndarray:
        """The frozen encoder's features (feature_dim,) of an RGB camera image (H x W x 3 uint8, the
        training size): what :meth:`act_features` takes."""
        size = self.config.task.image_size
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != (size, size, 3):
            shape, dtype = getattr(image, "shape", None), getattr(image, "dtype", type(image).__name__)
            raise ValueError(f"image must be a ({size}, {size}, 3) uint8 array (the training camera size), "
                             f"got shape {shape} dtype {dtype}")
        return self.encoder.network(images_to_tensor(image[None]).to(self.device))[0].cpu().numpy()

    def act(self, image: np.ndarray, plan: Plan, guard: LoopGuard | None = None,
            history: FeatureHistory | None = None) -> tuple[int, list[float]]:
        """Greedy action (or the ``guard``'s choice) and Q-values for an RGB camera image (H x W x 3
        uint8, the training size). A model of several frames needs the episode's ``history`` (of
        :attr:`history_frames`): the image's features are stacked on it, and kept in it once the
        action is chosen."""
        _check_plan(plan)
        if history is not None and history.frames != self.history_frames:
            raise ValueError(f"the history holds {history.frames} frames but this model reads {self.history_frames}")
        if history is None and self.history_frames > 1:
            raise ValueError(f"this model reads the last {self.history_frames} frames: pass the episode's "
                             f"FeatureHistory({self.history_frames})")
        features = self.encode(image)
        chosen = self.act_features(history.peek(features) if history is not None else features, plan, guard)
        if history is not None:
            history.push(features)
        return chosen


def _check_network_fits(network: torch.nn.Module, weights: dict[str, torch.Tensor]) -> None:
    """A :class:`CheckpointError` unless the MDQN the checkpoint's config describes (``network``, on
    the meta device) has exactly the checkpoint's weights, by name and shape: a config that asks for
    layers its weights do not have is refused before anything that size is allocated."""
    expected = {name: tuple(tensor.shape) for name, tensor in network.state_dict().items()}
    found = {name: tuple(tensor.shape) for name, tensor in weights.items()}
    for name, shape in expected.items():
        if found.get(name) != shape:
            have = "missing" if name not in found else f"of shape {found[name]}"
            raise CheckpointError(f"checkpoint weights do not fit the MDQN its config describes: {name} should have "
                                  f"shape {shape}, the file's is {have}")
    unexpected = sorted(set(found) - set(expected))
    if unexpected:
        raise CheckpointError(f"checkpoint weights do not fit the MDQN its config describes: unexpected "
                              f"{', '.join(unexpected[:3])[:200]}")


def _check_plan(plan: object) -> None:
    """A ``TypeError`` unless ``plan`` is a :class:`Plan` (the policy parses no text)."""
    if not isinstance(plan, Plan):
        raise TypeError(f"the policy acts on a Plan (parse_instruction(text), or plan.stage(k) for a stage), "
                        f"got {type(plan).__name__}")
