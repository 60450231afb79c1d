"""``icl parse``: the plan as JSON or stage lines, exit code 1 and stderr on an error."""
from __future__ import annotations

import subprocess
import sys

import pytest

from icl_common.core.processes import VENV_BIN

from icl_instruction_node.core.parse_cli import main
from icl_instruction_node.core.plan import Find, Plan

PAPER_EXAMPLE = "Find the bread, take it, go to the fridge, and place the bread inside."


def test_prints_the_plan_as_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([PAPER_EXAMPLE]) == 0
    plan = Plan.from_json(capsys.readouterr().out)
    assert [s.verb for s in plan.subtasks] == ["find", "pick", "goto", "place"]


def test_stages_one_per_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([PAPER_EXAMPLE, "--stages"]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "find the bread",
        "find the bread, take it",
        "find the bread, take it, go to the fridge",
        "find the bread, take it, go to the fridge, and place the bread inside",
    ]  # the canonical stage texts (Table II), whatever the input's case


def test_unparsable_exits_1_with_the_message_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["slice it"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("error: unsupported verb 'slice'")


def test_icl_parse_runs_from_the_dispatcher() -> None:
    icl = VENV_BIN / "icl"
    result = subprocess.run([str(icl), "parse", "find", "the", "mug"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert Plan.from_json(result.stdout).subtasks == (Find("mug"),)
    failed = subprocess.run([str(icl), "parse", "go to the water"], capture_output=True, text=True, timeout=60)
    assert failed.returncode == 1 and "unsupported object 'water'" in failed.stderr


@pytest.mark.parametrize(("argv", "message"), [
    ([""], "error: empty instruction; give a task such as 'find the bread, take it'"),
    (["   ", "\t"], "error: empty instruction"),
    ([","], "error: instruction ',' has no steps; start with a verb"),
    (["find the \u00dfread"], "error: unsupported character '\\xdf' (U+00DF) at position 9"),
    (["find the bread, " * 100], "error: instruction too long: 1600 characters; the limit is 1000"),
    (["--stages", "take it"], "error: 'it' in clause 'take it' refers to nothing"),
    (["--", "--stages"], "error: unsupported verb '--stages'"),
])
def test_edge_cases_exit_1_with_the_reason_and_print_nothing(argv: list[str], message: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(message)


@pytest.mark.parametrize("argv", [[], ["--stages"], ["--json", "find the mug"]])
def test_missing_instruction_or_unknown_option_is_a_usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 2
    assert "usage: icl parse" in capsys.readouterr().err


def test_words_are_joined_and_trailing_commas_are_dropped(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["find", "the", "bread,,", "--stages"]) == 0
    assert capsys.readouterr().out == "find the bread\n"
