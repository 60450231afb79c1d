"""Load a policy checkpoint when its file appears or changes (no rclpy; the policy node polls it).

:class:`CheckpointWatcher` remembers the (mtime, size) of the file it last tried. ``poll()`` does
nothing while they are unchanged, so a bad file is reported once, not every poll. A failed load
keeps the previously loaded policy.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from icl_policy_node.core.checkpoint import CheckpointError
from icl_policy_node.core.policy import Policy


@dataclass(frozen=True)
class PollOutcome:
    """What one poll did: ``loaded`` a new policy, or failed with ``message`` ("" = nothing new)."""

    loaded: bool
    message: str = ""


class CheckpointWatcher:
    """Holds the newest good policy loaded from ``path`` (``policy`` is None until one loads)."""

    def __init__(self, path: Path, device: str = "auto") -> None:
        self.path = Path(path)
        self.device = device
        self.policy: Policy | None = None
        self.loads = 0
        self._signature: tuple[int, int] | None | str = "never polled"

    def _file_signature(self) -> tuple[int, int] | None:
        try:
            stat = os.stat(self.path)
        except OSError:
            return None
        return stat.st_mtime_ns, stat.st_size

    def poll(self) -> PollOutcome:
        """Try to load the file if it changed since the last poll."""
        signature = self._file_signature()
        if signature == self._signature:
            return PollOutcome(False)
        self._signature = signature
        if signature is None:
            return PollOutcome(False, f"checkpoint {str(self.path)!r} does not exist")
        try:
            policy = Policy.from_checkpoint(self.path, self.device)
        except CheckpointError as error:
            return PollOutcome(False, str(error))
        except Exception as error:  # a file from anywhere: weights of the wrong shape, missing keys, ...
            return PollOutcome(False, f"checkpoint {str(self.path)!r} cannot be used: {error!r}")
        self.policy = policy
        self.loads += 1
        return PollOutcome(True, f"load #{self.loads}")
