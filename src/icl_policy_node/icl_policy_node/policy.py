"""A trained MDQN as a greedy policy (no rclpy): what the ROS policy node and ``icl evaluate`` use.

``Policy.from_checkpoint(path).act(image, plan_or_stage_text) -> (action, q_values)`` runs the
frozen encoder on the raw camera image, then the Q network, and picks the best of the actions
the plan's stage allows (3 to 5, :func:`icl_sim_node.tasks.action_count`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from icl_instruction_node.parser import parse_instruction
from icl_instruction_node.plan import Plan
from icl_instruction_node.tokenizer import Vocabulary

from icl_policy_node.checkpoint import Checkpoint, CheckpointError, load_checkpoint
from icl_sim_node.tasks import action_count
from icl_policy_node.encoders import EncoderError, build_encoder
from icl_policy_node.model import build_q_network


class Policy:
    """Greedy MDQN policy of one checkpoint."""

    def __init__(self, checkpoint: Checkpoint) -> None:
        self.checkpoint = checkpoint
        self.config = checkpoint.config
        self.plan = Plan.from_dict(checkpoint.plan)
        self.vocabulary = Vocabulary.from_dict(checkpoint.vocabulary)
        try:
            self.encoder = build_encoder(checkpoint.encoder_name, checkpoint.encoder_state)
        except EncoderError as error:
            raise CheckpointError(f"checkpoint encoder does not load: {error}") from None
        self.network = build_q_network(self.encoder.feature_dim, np.zeros((len(self.vocabulary), 50), np.float32),
                                       checkpoint.n_actions, self.config.lstm_hidden, self.config.hidden_sizes)
        try:
            self.network.load_state_dict(checkpoint.model_state)
        except RuntimeError as error:
            raise CheckpointError(f"checkpoint weights do not fit the MDQN: {error}") from None
        self.network.eval()
        self._tokens: dict[str, np.ndarray] = {}

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> "Policy":
        """Load a policy; a missing, corrupt or foreign file is a :class:`CheckpointError`."""
        return cls(load_checkpoint(path))

    @property
    def n_actions(self) -> int:
        """Actions of the network's head (the last trained stage's count)."""
        return self.network.n_actions

    def stage_plan(self, plan_or_stage_text: Plan | str) -> Plan:
        """A :class:`Plan` as is, or the plan of an instruction / stage text (parse errors propagate)."""
        return plan_or_stage_text if isinstance(plan_or_stage_text, Plan) else parse_instruction(plan_or_stage_text)

    def tokens(self, text: str) -> np.ndarray:
        """Token ids of a stage text as the model reads it (cached per text)."""
        if text not in self._tokens:
            self._tokens[text] = self.vocabulary.encode(text, self.config.max_tokens)
        return self._tokens[text]

    @torch.no_grad()
    def act_features(self, features: np.ndarray, plan: Plan) -> tuple[int, list[float]]:
        """Greedy action and Q-values from frozen image features (feature_dim,) for ``plan``'s stage."""
        allowed = action_count(plan)
        if allowed > self.n_actions:
            raise ValueError(f"the plan needs {allowed} actions but this model was trained with {self.n_actions}; "
                             f"it can follow stages of up to {self.n_actions} actions")
        q = self.network(torch.from_numpy(np.asarray(features, dtype=np.float32)[None]),
                         torch.from_numpy(self.tokens(plan.text)[None]))[0, :allowed]
        return int(q.argmax()), [float(v) for v in q]

    def act(self, image: np.ndarray, plan_or_stage_text: Plan | str) -> tuple[int, list[float]]:
        """Greedy action and Q-values for an RGB camera image (H x W x 3 uint8, the training size)."""
        size = self.config.image_size
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != (size, size, 3):
            shape, dtype = getattr(image, "shape", None), getattr(image, "dtype", type(image).__name__)
            raise ValueError(f"image must be a ({size}, {size}, 3) uint8 array (the training camera size), "
                             f"got shape {shape} dtype {dtype}")
        features = self.encoder.encode(image[None])[0]
        return self.act_features(features, self.stage_plan(plan_or_stage_text))
