"""``icl instruct`` as a subprocess against an instruction node on the test's ROS domain."""
from __future__ import annotations

import subprocess

import pytest

from icl_common.core.processes import ros_environment
from icl_instruction_node.core.parser import parse_instruction
from icl_instruction_node.core.plan import Plan
from ros_harness import VENV_BIN, NodeProcess

pytestmark = pytest.mark.ros

ICL = str(VENV_BIN / "icl")
PAPER_EXAMPLE = "Find the bread, take it, go to the fridge, and place the bread inside."


def instruct(domain_id: int, *args: str) -> subprocess.CompletedProcess[str]:
    """Run ``icl instruct args...`` on ``domain_id``."""
    return subprocess.run(
        [ICL, "instruct", *args], env=ros_environment(domain_id), capture_output=True, text=True, timeout=60
    )


def test_prints_the_plan_of_the_paper_example_and_errors(ros_domain: int) -> None:
    with NodeProcess("instruction_node", ros_domain) as node:
        result = instruct(ros_domain, PAPER_EXAMPLE)
        assert result.returncode == 0, result.stderr + node.log()
        assert Plan.from_json(result.stdout) == parse_instruction(PAPER_EXAMPLE)

        stages = instruct(ros_domain, "find the apple, take it", "--stages")
        assert stages.returncode == 0, stages.stderr
        assert stages.stdout.splitlines() == ["find the apple", "find the apple, take it"]

        rejected = instruct(ros_domain, "find the pot, turn it on")
        assert rejected.returncode == 1
        assert rejected.stdout == ""
        assert rejected.stderr.startswith("error: cannot switch on 'pot' in clause 'turn it on'")


def test_no_instruction_node_is_a_clear_error(ros_domain: int) -> None:
    result = instruct(ros_domain, "find the bread", "--timeout", "1")
    assert result.returncode == 3
    assert "no instruction node on /instruction" in result.stderr and "after 1 s" in result.stderr


def test_namespace_reaches_the_instruction_node_of_a_namespaced_robot(ros_domain: int) -> None:
    with NodeProcess("instruction_node", ros_domain, ["--ros-args", "-r", "__ns:=/r1"]) as node:
        result = instruct(ros_domain, "find the bread", "--namespace", "/r1")
        assert result.returncode == 0, result.stderr + node.log()
        assert Plan.from_json(result.stdout) == parse_instruction("find the bread")
        assert instruct(ros_domain, "find the bowl", "--namespace", "r1", "--stages").stdout == "find the bowl\n"
        root = instruct(ros_domain, "find the bread", "--timeout", "1")
        assert root.returncode == 3, "nothing answers in the root namespace"
        assert "no instruction node on /instruction / /instruction/stages / /instruction/error" in root.stderr


@pytest.mark.parametrize(("namespace", "reason"), [
    ("/r1/", "must not end with a '/', unless only a '/'"),
    ("/r 1", "must not contain characters other than alphanumerics, '_', or '/'"),
    ("/1r", "must not have a token that starts with a number"),
])
def test_bad_namespace_is_a_usage_error(namespace: str, reason: str, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros.instruct import main

    with pytest.raises(SystemExit) as exited:
        main(["find the bread", "--namespace", namespace])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --namespace: bad namespace {namespace!r}: namespace {reason}" in err and "Traceback" not in err


@pytest.mark.parametrize("timeout", ["0", "-1", "soon"])
def test_bad_timeout_is_a_usage_error(ros_domain: int, timeout: str) -> None:
    result = instruct(ros_domain, "find the bread", "--timeout", timeout)
    assert result.returncode == 2
    assert f"timeout must be a positive number of seconds, got {timeout!r}" in result.stderr


@pytest.mark.parametrize(("option", "name", "reason"), [
    ("--stages-topic", "/not a topic", "must not contain characters other than alphanumerics"),
    ("--instruction-topic", "", "must not be empty string"),
    ("--error-topic", "/instruction/", "must not end with a forward slash"),
])
def test_bad_topic_name_is_a_usage_error(option: str, name: str, reason: str, capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros.instruct import main

    with pytest.raises(SystemExit) as exited:
        main(["find the bread", option, name])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}: bad topic name {name!r}: topic name {reason}" in err and "Traceback" not in err


def test_an_instruction_over_the_limit_is_refused_before_anything_is_sent(capsys: pytest.CaptureFixture[str]) -> None:
    from icl_bringup.ros.instruct import main
    from icl_instruction_node.core.parser import MAX_LENGTH

    with pytest.raises(SystemExit) as exited:
        main(["find the bread, " * 100])
    assert exited.value.code == 2
    assert f"instruction too long: 1600 characters; the limit is {MAX_LENGTH}" in capsys.readouterr().err


@pytest.mark.parametrize("reply", ["[" * 100_000, "1" * 5_000, "{", '{"text": "find the bread", "error": "no"}'])
def test_any_reply_on_the_error_topic_is_read_without_a_crash(ros_domain: int, monkeypatch: pytest.MonkeyPatch,
                                                              reply: str) -> None:
    from std_msgs.msg import String

    from icl_bringup.ros.instruct import InstructClient, _parse_args

    for name, value in ros_environment(ros_domain).items():
        monkeypatch.setenv(name, value)
    client = InstructClient(_parse_args(["find the bread"]))
    try:
        client._on_error(String(data=reply))
        client._on_plan(String(data=reply))
        assert client.reply.error == ("no" if reply.startswith('{"text"') else None) and client.reply.plan is None
    finally:
        client.close()
