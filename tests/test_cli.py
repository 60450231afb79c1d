"""The ``icl`` dispatcher: help, unknown and unavailable commands, dispatch to a module's main."""
from __future__ import annotations

import importlib
import subprocess
import sys
import types
from pathlib import Path

import pytest

from icl_bringup.core import cli
from icl_common.core.processes import VENV_BIN

ICL = str(VENV_BIN / "icl")


@pytest.mark.parametrize("argv", [[], ["--help"], ["-h"], ["help"]])
def test_help_lists_every_command_with_its_description(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: icl <command>")
    listed = {line.split()[0]: line.split(None, 1)[1] for line in out.splitlines() if line.startswith("  ")}
    assert listed == {name: description for name, (_, description) in cli.SUBCOMMANDS.items()}


def test_the_design_md_commands_are_all_there() -> None:
    design_md = {"sim", "instruction", "policy", "train", "evaluate", "pretrain-encoder", "parse",
                 "instruct", "record", "replay", "demo", "experiments", "bench"}
    assert set(cli.SUBCOMMANDS) == design_md | {"oracle-demo"}


def test_every_subcommand_resolves_to_a_function() -> None:
    for name, (target, _) in cli.SUBCOMMANDS.items():
        module_name, function_name = target.split(":")
        assert callable(getattr(importlib.import_module(module_name), function_name)), name


def test_icl_help_from_the_console_script_imports_no_job_module() -> None:
    result = subprocess.run([ICL, "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "commands:" in result.stdout and result.stderr == ""
    probe = "import sys; from icl_bringup.core import cli; cli.main(['--help']); print(sorted(m for m in ('torch', 'rclpy', 'pybullet') if m in sys.modules))"
    imported = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert imported.stdout.splitlines()[-1] == "[]", imported.stderr


@pytest.mark.parametrize("name", ["bogus", "--verbose", "Parse", ""])
def test_an_unknown_command_exits_2_naming_it_and_the_choices(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([name, "x"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(f"icl: unknown command {name!r}; choose one of: ")
    assert all(command in captured.err for command in cli.SUBCOMMANDS)


def test_a_command_whose_module_is_not_installed_is_a_clear_error(monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(cli.SUBCOMMANDS, "ghost", ("icl_bringup.no_such_module:main", "missing"))
    monkeypatch.setitem(cli.SUBCOMMANDS, "hollow", ("icl_bringup.core.cli:no_such_function", "missing main"))
    assert cli.main(["ghost"]) == 2
    assert capsys.readouterr().err == "icl: command 'ghost' is not available: module icl_bringup.no_such_module is not installed\n"
    assert cli.main(["hollow"]) == 2
    assert "icl_bringup.core.cli:no_such_function is not defined" in capsys.readouterr().err


def test_a_missing_import_inside_an_installed_module_is_not_hidden(monkeypatch: pytest.MonkeyPatch) -> None:
    def failing_import(name: str):
        raise ModuleNotFoundError("No module named 'some_dependency'", name="some_dependency")

    monkeypatch.setitem(cli.SUBCOMMANDS, "broken", ("icl_test_broken:main", "imports a missing dependency"))
    monkeypatch.setattr(cli.importlib, "import_module", failing_import)
    with pytest.raises(ModuleNotFoundError, match="some_dependency"):
        cli.main(["broken"])


def test_arguments_and_exit_status_go_through_to_the_command(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[list[str]] = []
    module = types.ModuleType("icl_test_command")
    module.main = lambda argv: seen.append(list(argv)) or 3
    monkeypatch.setitem(sys.modules, "icl_test_command", module)
    monkeypatch.setitem(cli.SUBCOMMANDS, "probe", ("icl_test_command:main", "a test command"))
    assert cli.main(["probe", "--flag", "value"]) == 3
    assert seen == [["--flag", "value"]]
    module.main = lambda argv: None
    assert cli.main(["probe"]) == 0


@pytest.mark.parametrize("name", list(cli.SUBCOMMANDS))
def test_every_command_s_help_prints_usage_and_starts_nothing(name: str, monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    import rclpy

    def started(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"icl {name} --help initialised rclpy")

    monkeypatch.setattr(rclpy, "init", started)
    try:
        status = cli.main([name, "--help"])
    except SystemExit as exited:  # argparse's --help
        status = exited.code
    assert status == 0
    assert capsys.readouterr().out.startswith("usage: ")


def test_icl_sim_help_from_the_console_script_prints_help_instead_of_starting_the_node() -> None:
    result = subprocess.run([ICL, "sim", "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith("usage: sim_node [--ros-args"), result.stderr
    assert "config:" not in result.stdout + result.stderr, "the node started"


#: The line PyBullet prints to stdout when it is imported.
PYBULLET_BANNER = "pybullet build time"


@pytest.mark.parametrize("args", [["--help"], ["sim", "--help"]])
def test_help_prints_no_pybullet_banner(args: list[str]) -> None:
    result = subprocess.run([ICL, *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert PYBULLET_BANNER not in result.stdout + result.stderr
    assert result.stdout.startswith("usage: "), "the help is the first thing printed"


def test_no_command_module_imports_pybullet_before_it_draws_a_frame() -> None:
    probe = ("import importlib, sys; from icl_bringup.core import cli; "
             "[importlib.import_module(target.split(':')[0]) for target, _ in cli.SUBCOMMANDS.values()]; "
             "print('pybullet' in sys.modules)")
    imported = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert imported.returncode == 0, imported.stderr
    assert imported.stdout.splitlines()[-1] == "False"
    assert PYBULLET_BANNER not in imported.stdout


@pytest.mark.parametrize(("args", "message"), [
    (["--layout", "nowhere"], "unknown layout 'nowhere'; known: kitchen, galley, island, tiny"),
    (["--image-size", "8"], "image_size must be in [16, 1024], got 8"),
    (["--layout", "tiny", "--objects", "potato"], "layout 'tiny' has no 'potato'; it has: bowl, bread"),
    (["--runs-dir", "{file}"], "runs folder '{file}' is not a folder"),
    (["--instruction", "slice the bread"], "unsupported verb 'slice'"),
])
def test_icl_train_refuses_a_bad_config_before_any_work(args: list[str], message: str, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from icl_policy_node.training import training_run

    def work(*args: object, **kwargs: object) -> None:
        raise AssertionError("training (encoder pretraining first) started")

    monkeypatch.setattr(training_run, "prepare_encoder", work)  # start_run checks the config before it
    file = tmp_path / "runs"
    file.write_text("")
    assert cli.main(["train", *(arg.format(file=file) for arg in args)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("icl train: ") and message.format(file=file) in err and "Traceback" not in err
