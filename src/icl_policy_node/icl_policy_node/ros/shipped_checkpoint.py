"""Where the checkpoint shipped with icl_policy_node is: the package source, else its ROS share folder.

Under ``ros/`` because a colcon install is looked up in the ament index.
"""
from __future__ import annotations

from pathlib import Path

#: Name of the checkpoint shipped with the package (trained on the paper's example).
SHIPPED_CHECKPOINT = "icl_paper_kitchen.pt"


def shipped_checkpoint_path() -> Path:
    """Where the shipped checkpoint is: ``<package source>/models/`` (editable install) or ``share/``."""
    source = Path(__file__).resolve().parents[2] / "models" / SHIPPED_CHECKPOINT
    if source.exists():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("icl_policy_node")) / "models" / SHIPPED_CHECKPOINT
    except (ImportError, LookupError, OSError, ValueError):  # not installed by colcon
        return source
