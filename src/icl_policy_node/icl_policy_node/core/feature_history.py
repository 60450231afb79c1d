"""A short history of frozen image features as the MDQN's image input (``history_frames``).

A memoryless policy sees one frame: a failed pick that leaves the view as it was, or a turn back
and forth on one cell, looks like the step before, so the greedy choice repeats for good. With
``history_frames = k`` the network reads the newest k frames' features, newest first
(k x feature_dim values, the DQN "frame stack" on frozen features): the step before is part of
the state. An episode's first input repeats its first frame k times (as Atari frame stacks do at a
reset). ``k = 1`` is the paper's single-frame MDQN, exactly.

The trainer's backends, ``icl evaluate`` and the policy node all stack through
:class:`FeatureHistory`; the feature cache and the encoder stay per frame, and a
:class:`~icl_policy_node.core.loop_guard.LoopGuard` keys on the newest frame (the view), as the
policy node's guard does on the camera frame.
"""
from __future__ import annotations

from collections import deque

import numpy as np

#: The longest history a config may ask for (the input grows by one feature vector per frame).
MAX_HISTORY_FRAMES = 16


def stacked_dim(feature_dim: int, frames: int) -> int:
    """Width of the MDQN's image input for ``frames`` frames of ``feature_dim`` features."""
    return feature_dim * frames


def newest_frame(stacked: np.ndarray, feature_dim: int) -> np.ndarray:
    """The view: the newest frame's ``feature_dim`` features of a stack (its last axis; a single
    frame is its own view)."""
    return stacked[..., :feature_dim]


class FeatureHistory:
    """The newest ``frames`` feature vectors of one episode (see the module docstring)."""

    def __init__(self, frames: int) -> None:
        if isinstance(frames, bool) or not isinstance(frames, int) or not 1 <= frames <= MAX_HISTORY_FRAMES:
            raise ValueError(f"history frames must be an integer in 1..{MAX_HISTORY_FRAMES}, got {frames!r}")
        self.frames = frames
        self._newest: deque[np.ndarray] = deque(maxlen=frames)

    def reset(self) -> None:
        """Forget the episode: the next frame starts a new one."""
        self._newest.clear()

    def peek(self, features: np.ndarray) -> np.ndarray:
        """The input if ``features`` came next, without keeping it (newest first, float32)."""
        features = np.asarray(features, dtype=np.float32)
        if self.frames == 1:
            return features
        older = list(self._newest)[::-1] or [features]
        frames = [features] + older[: self.frames - 1]
        frames += [frames[-1]] * (self.frames - len(frames))
        return np.concatenate(frames)

    def copy(self) -> "FeatureHistory":
        """An independent history with the same frames (to try a decision without keeping it)."""
        twin = FeatureHistory(self.frames)
        twin._newest.extend(self._newest)
        return twin

    def push(self, features: np.ndarray) -> np.ndarray:
        """Keep ``features`` as the newest frame and return the input (:meth:`peek` of it)."""
        stacked = self.peek(features)
        self._newest.append(np.asarray(features, dtype=np.float32))
        return stacked
