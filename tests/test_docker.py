"""The Docker image's files, checked without Docker (this machine has no engine; docker/README.md
says what that leaves unchecked): stages, COPY sources, the venv, pins, and the entrypoint's
run-time discovery defaults."""
from __future__ import annotations

import ast
import fnmatch
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
DOCKERFILE = DOCKER / "Dockerfile"
#: The test and development tools of requirements.txt that the runtime image must not install.
TEST_TOOLS = {"pytest", "pytest-timeout", "hypothesis", "mcap-ros2-support", "opencv-python-headless", "colcon-core",
              "colcon-ros"}

#: What the image has from apt (ros:jazzy-ros-base: ros_core with common_interfaces; Debian's numpy
#: and PyYAML): imports that need no line in requirements-runtime.txt.
FROM_APT = {"rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_srvs",
            "ament_index_python", "rosidl_adapter", "launch", "launch_ros", "numpy", "yaml"}
PACKAGES = ("icl_common", "icl_instruction_node", "icl_sim_node", "icl_policy_node", "icl_bringup")


def _instructions() -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of the Dockerfile, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    lines = [line.strip() for line in text.splitlines()]
    return [tuple(line.split(None, 1)) for line in lines if line and not line.startswith("#")]  # type: ignore[misc]


def _stages() -> dict[str, list[tuple[str, str]]]:
    """Stage name -> its instructions, in order."""
    stages: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] | None = None
    for instruction, arguments in _instructions():
        if instruction == "FROM":
            name = re.fullmatch(r"\S+ AS (\S+)", arguments)
            assert name, f"every stage is named: FROM {arguments}"
            current = stages.setdefault(name.group(1), [])
        elif current is not None:
            current.append((instruction, arguments))
    return stages


def _requirements(path: Path) -> list[str]:
    return [line.strip() for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]


def _ignored(path: str) -> bool:
    patterns = _requirements(DOCKER / "Dockerfile.dockerignore")
    return any(fnmatch.fnmatch(path, pattern) or path.startswith(pattern.rstrip("/") + "/") for pattern in patterns)


def test_stages_build_pybullet_once_then_the_runtime_image() -> None:
    stages = _stages()
    assert list(stages) == ["pybullet-wheel", "runtime"]
    builder = " ".join(arguments for instruction, arguments in stages["pybullet-wheel"] if instruction == "RUN")
    assert "pip wheel" in builder and "pybullet==" in builder and "build-essential" in builder
    runtime = " ".join(arguments for instruction, arguments in stages["runtime"] if instruction == "RUN")
    assert "--find-links /tmp/wheels" in runtime and "build-essential" not in runtime


def test_every_copy_source_exists_and_reaches_the_build_context() -> None:
    stages = _stages()
    for index, (stage, instructions) in enumerate(stages.items()):
        for instruction, arguments in instructions:
            if instruction != "COPY":
                continue
            *sources, _ = arguments.split()
            origin = [source for source in sources if source.startswith("--from=")]
            if origin:
                assert origin[0].removeprefix("--from=") in list(stages)[:index], f"{stage}: COPY {arguments}"
                continue
            for source in sources:
                assert (ROOT / source).exists(), f"{stage}: COPY source {source} is not in the repository"
                assert not _ignored(source), f"{stage}: COPY source {source} is excluded by the .dockerignore"


def test_the_runtime_image_has_a_venv_pinned_setuptools_and_no_test_files() -> None:
    runtime = _stages()["runtime"]
    commands = " ".join(arguments for instruction, arguments in runtime if instruction == "RUN")
    assert "python3 -m venv --system-site-packages" in commands
    assert "--break-system-packages" not in DOCKERFILE.read_text() and "--ignore-installed" not in commands
    assert re.search(r'"setuptools==\$\{SETUPTOOLS_VERSION\}"', commands) and re.search(r'"numpy==\$\{NUMPY_VERSION\}"', commands)
    arguments = dict(arguments.split("=", 1) for instruction, arguments in runtime if instruction == "ARG")
    assert re.fullmatch(r"\d+(\.\d+)+", arguments["SETUPTOOLS_VERSION"]) and re.fullmatch(r"\d+(\.\d+)+", arguments["NUMPY_VERSION"])
    copied = {arguments.split()[0] for instruction, arguments in runtime if instruction == "COPY"}
    assert not copied & {"tests", "bench", "requirements.txt", "."}, copied
    assert "python -m colcon build" in commands, "colcon must build with the venv's python"


def test_discovery_and_domain_are_not_baked_into_the_image() -> None:
    environment = " ".join(arguments for instruction, arguments in _instructions() if instruction == "ENV")
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE" not in environment and "ROS_DOMAIN_ID" not in environment


def test_runtime_requirements_are_pins_of_the_development_requirements() -> None:
    runtime = _requirements(DOCKER / "requirements-runtime.txt")
    development = set(_requirements(ROOT / "requirements.txt"))
    assert runtime and not [line for line in runtime if line not in development], "pins differ from requirements.txt"
    names = {line.split("==")[0].lower() for line in runtime}
    assert not names & {name.lower() for name in TEST_TOOLS}, names & TEST_TOOLS
    assert "numpy" not in names and not [name for name in names if name.startswith("ros-jazzy-")]
    assert "pybullet" in names and "torch" in names


def _module_level_imports(path: Path) -> set[str]:
    """Top-level modules ``path`` imports outside functions (an import in a function is optional)."""
    modules: set[str] = set()
    pending = list(ast.parse(path.read_text(), filename=str(path)).body)
    while pending:
        node = pending.pop()
        if isinstance(node, ast.Import):
            modules |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            modules.add(node.module.split(".")[0])
        elif not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            pending.extend(ast.iter_child_nodes(node))
    return modules


def test_the_image_has_every_module_the_packages_import() -> None:
    pinned = {line.split("==")[0].lower().replace("-", "_") for line in _requirements(DOCKER / "requirements-runtime.txt")}
    for package in PACKAGES:
        for path in (ROOT / "src" / package / package).rglob("*.py"):
            needed = _module_level_imports(path) - set(sys.stdlib_module_names) - set(PACKAGES) - {"__future__"}
            missing = needed - FROM_APT - pinned
            assert not missing, f"{path.relative_to(ROOT)} imports {sorted(missing)}: not in requirements-runtime.txt"


def _run_entrypoint(tmp_path: Path, **environment: str) -> dict[str, str]:
    """The environment ``entrypoint.sh env`` prints, with ``source`` stubbed (no ROS install here)."""
    stub = tmp_path / "stub.sh"
    stub.write_text("source() { :; }\n")
    base = {key: value for key, value in os.environ.items()
            if key not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")}
    result = subprocess.run(["bash", str(DOCKER / "entrypoint.sh"), "env"], env={**base, "BASH_ENV": str(stub), **environment},
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stderr
    return dict(line.split("=", 1) for line in result.stdout.splitlines() if "=" in line)


def test_entrypoint_defaults_to_subnet_discovery_and_domain_0(tmp_path: Path) -> None:
    environment = _run_entrypoint(tmp_path)
    assert (environment["ROS_AUTOMATIC_DISCOVERY_RANGE"], environment["ROS_DOMAIN_ID"]) == ("SUBNET", "0")


@pytest.mark.parametrize(("discovery", "domain"), [("LOCALHOST", "7"), ("OFF", "42")])
def test_entrypoint_keeps_what_docker_run_sets(tmp_path: Path, discovery: str, domain: str) -> None:
    environment = _run_entrypoint(tmp_path, ROS_AUTOMATIC_DISCOVERY_RANGE=discovery, ROS_DOMAIN_ID=domain)
    assert (environment["ROS_AUTOMATIC_DISCOVERY_RANGE"], environment["ROS_DOMAIN_ID"]) == (discovery, domain)


def test_entrypoint_is_executable() -> None:
    assert os.access(DOCKER / "entrypoint.sh", os.X_OK)
