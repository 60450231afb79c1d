"""The colcon workspace builds every package, and the executables land where ``ros2 run`` looks.

Also checks the launch file as far as this venv allows: ``launch``/``launch_ros`` are not
installable here, so the file is only compiled and its ``Node(...)`` actions inspected; it is
not run.
"""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORKSPACE = ROOT / "ros_ws"
COLCON = Path(sys.executable).parent / "colcon"
LAUNCH_FILE = ROOT / "src" / "icl_bringup" / "launch" / "icl.launch.py"
#: DESIGN.md: the executables for ``ros2 run``.
EXECUTABLES = {
    ("icl_sim_node", "sim_node"),
    ("icl_instruction_node", "instruction_node"),
    ("icl_policy_node", "policy_node"),
    ("icl_policy_node", "trainer"),
    ("icl_bringup", "record"),
}
#: Every package of ros_ws/src: those with executables and icl_common (a library only).
PACKAGES = sorted({package for package, _ in EXECUTABLES} | {"icl_common"})


@pytest.fixture(scope="module")
def install_base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``colcon build`` of ros_ws/ with build, install and log folders in a temp dir."""
    if not COLCON.exists():
        pytest.skip(f"colcon is not installed in this venv ({COLCON})")
    out = tmp_path_factory.mktemp("colcon")
    command = [str(COLCON), "--log-base", str(out / "log"), "build", "--base-paths", "src",
               "--build-base", str(out / "build"), "--install-base", str(out / "install")]
    result = subprocess.run(command, cwd=WORKSPACE, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return out / "install"


@pytest.mark.slow
def test_every_package_is_built(install_base: Path) -> None:
    for package in PACKAGES:
        assert (install_base / package / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
        assert (install_base / package / "share" / package / "package.xml").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(("package", "executable"), sorted(EXECUTABLES))
def test_executable_lands_where_ros2_run_finds_it(install_base: Path, package: str, executable: str) -> None:
    path = install_base / package / "lib" / package / executable
    assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"


@pytest.mark.slow
def test_bringup_installs_its_params_and_launch_file(install_base: Path) -> None:
    share = install_base / "icl_bringup" / "share" / "icl_bringup"
    assert (share / "config" / "sim.yaml").is_file()
    assert (share / "launch" / "icl.launch.py").is_file()


@pytest.mark.slow
def test_installed_recorder_runs_from_the_install_base(install_base: Path) -> None:
    site_packages = sorted(install_base.glob("*/lib/python3*/site-packages"))
    assert len(site_packages) == len(PACKAGES), site_packages
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(str(path) for path in site_packages))
    probe = "import icl_bringup.ros.recorder as r; print(r.__file__)"
    imported = subprocess.run([sys.executable, "-c", probe], env=environment, capture_output=True, text=True, timeout=60)
    assert imported.returncode == 0, imported.stderr
    assert Path(imported.stdout.strip()).is_relative_to(install_base)
    recorder = install_base / "icl_bringup" / "lib" / "icl_bringup" / "record"
    usage = subprocess.run([str(recorder), "--help"], env=environment, capture_output=True, text=True, timeout=60)
    assert usage.returncode == 0 and "MCAP" in usage.stdout


def _launched_nodes() -> set[tuple[str, str]]:
    tree = ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))
    nodes = set()
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            keywords = {k.arg: k.value.value for k in call.keywords if isinstance(k.value, ast.Constant)}
            nodes.add((keywords["package"], keywords["executable"]))
    return nodes


def test_launch_file_compiles_and_starts_the_design_executables() -> None:
    compile(LAUNCH_FILE.read_text(), str(LAUNCH_FILE), "exec")
    assert _launched_nodes() == EXECUTABLES
