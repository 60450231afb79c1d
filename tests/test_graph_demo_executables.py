"""The demo finds its node executables in the venv, or in a colcon install's lib/<package>/."""
from __future__ import annotations

import stat
from pathlib import Path

import pytest

from icl_bringup.ros import graph_demo


def _executable(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_the_venv_console_script_comes_first() -> None:
    assert graph_demo.executable_path("sim_node") == graph_demo.VENV_BIN / "sim_node"


def test_a_colcon_install_on_ament_prefix_path_is_found(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(graph_demo, "VENV_BIN", tmp_path / "no-venv")
    installed = _executable(tmp_path / "install" / "icl_policy_node" / "lib" / "icl_policy_node" / "policy_node")
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'elsewhere'}:{tmp_path / 'install' / 'icl_policy_node'}")
    assert graph_demo.executable_path("policy_node") == installed


def test_a_missing_executable_names_the_places_looked_at(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(graph_demo, "VENV_BIN", tmp_path / "no-venv")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    _executable(tmp_path / "install" / "lib" / "icl_sim_node" / "not_the_record")
    with pytest.raises(RuntimeError, match=r"'record' of package 'icl_bringup' not found.*install/lib/icl_bringup"):
        graph_demo.executable_path("record")


def test_the_tests_start_node_executables_from_the_demo_s_one_venv_bin() -> None:
    import ros_harness

    assert ros_harness.VENV_BIN is graph_demo.VENV_BIN
    for module in (ros_harness, graph_demo):
        assert "VENV_BIN =" not in Path(module.__file__).read_text(), "one definition, in icl_common.core.processes"
