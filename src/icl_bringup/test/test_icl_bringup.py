"""Smoke test of the installed icl_bringup (``colcon test``; the full suite is ``make test``)."""
from pathlib import Path

import pytest
import yaml

PACKAGE = Path(__file__).resolve().parents[1]


def test_the_launch_file_compiles() -> None:
    launch_file = PACKAGE / "launch" / "icl.launch.py"
    compile(launch_file.read_text(), str(launch_file), "exec")


@pytest.mark.parametrize("node", ["sim", "instruction", "policy", "trainer"])
def test_each_parameter_file_applies_under_any_name_and_namespace(node: str) -> None:
    parameters = yaml.safe_load((PACKAGE / "config" / f"{node}.yaml").read_text())
    assert list(parameters) == ["/**"] and parameters["/**"]["ros__parameters"]


def test_the_icl_command_lists_its_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.core.cli import main

    assert main(["--help"]) == 0
    assert "demo" in capsys.readouterr().out
