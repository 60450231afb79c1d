"""Where the checkpoints shipped with icl_policy_node are: the package source, else its ROS share folder.

Under ``ros/`` because a colcon install is looked up in the ament index.
"""
from __future__ import annotations

from pathlib import Path

#: The paper's reproduction: trained in Table I's kitchen on the paper's example (the default).
SHIPPED_CHECKPOINT = "icl_paper_kitchen.pt"
#: The generalist: trained across generated kitchens, for kitchens it never saw (run with the loop guard).
GENERALIST_CHECKPOINT = "icl_generalist.pt"


def shipped_checkpoint_path(name: str = SHIPPED_CHECKPOINT) -> Path:
    """Where shipped checkpoint ``name`` is: ``<package source>/models/`` (editable install) or ``share/``."""
    source = Path(__file__).resolve().parents[2] / "models" / name
    if source.exists():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("icl_policy_node")) / "models" / name
    except (ImportError, LookupError, OSError, ValueError):  # not installed by colcon
        return source
