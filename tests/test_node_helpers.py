"""icl_common's helpers for outside input: log lines of bounded size, the one open-domain warning."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from icl_common.core.log_text import LOG_TEXT_LIMIT, clip
from icl_common.ros.nodes import domain_exposure, warn_if_domain_open


def test_clip_keeps_a_log_line_short_and_on_one_line() -> None:
    assert clip("find the bread") == "find the bread"
    line = clip("x" * 1_000_000)
    assert line == "x" * LOG_TEXT_LIMIT + f"... ({1_000_000 - LOG_TEXT_LIMIT} more characters)"
    assert clip("a\nFAKE LOG LINE\r\x00\u202e") == "a\\nFAKE LOG LINE\\r\\x00\\u202e"
    assert clip("abcdef", limit=3) == "abc... (3 more characters)"


@pytest.mark.parametrize(("environment", "exposed"), [
    ({}, "ROS_AUTOMATIC_DISCOVERY_RANGE is unset, so discovery reaches the whole subnet"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, "ROS_AUTOMATIC_DISCOVERY_RANGE is SUBNET"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}, "ROS_AUTOMATIC_DISCOVERY_RANGE is SYSTEM_DEFAULT"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, None),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF", "ROS_STATIC_PEERS": "10.0.0.9"}, None),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.9"}, "ROS_STATIC_PEERS=10.0.0.9 adds"),
    ({"ROS_LOCALHOST_ONLY": "1"}, None),
    ({"ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Permissive"}, "is unset"),
    ({"ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce"}, None),
])
def test_domain_exposure_reads_discovery_and_security_as_rcl_does(environment: dict[str, str],
                                                                  exposed: str | None) -> None:
    exposure = domain_exposure(environment)
    assert exposure is None if exposed is None else exposed in exposure


def test_an_open_domain_gives_one_warning_naming_the_way_to_close_it(monkeypatch: pytest.MonkeyPatch) -> None:
    warnings: list[str] = []
    node = SimpleNamespace(get_logger=lambda: SimpleNamespace(warning=warnings.append),
                           context=SimpleNamespace(get_domain_id=lambda: 7),
                           resolve_topic_name=lambda name: f"/r1/{name}", resolve_service_name=lambda name: f"/r1/{name}")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    warn_if_domain_open(node)
    assert warnings == []
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    warn_if_domain_open(node)
    assert len(warnings) == 1 and warnings[0].startswith("ROS domain 7 is open: ROS_AUTOMATIC_DISCOVERY_RANGE is SUBNET")
    assert "/r1/cmd_vel" in warnings[0] and "/r1/sim/reset" in warnings[0] and "docs/security.md" in warnings[0]


@pytest.mark.parametrize(("module", "node_class", "ros_args"), [
    ("icl_sim_node.ros.sim_node", "SimNode", ("-p", "image_size:=32")),
    ("icl_policy_node.ros.policy_node", "PolicyNode", ()),
])
def test_the_sim_and_policy_nodes_check_their_domain_once_at_start(ros_domain: int, monkeypatch: pytest.MonkeyPatch,
                                                                   module: str, node_class: str,
                                                                   ros_args: tuple[str, ...]) -> None:
    import importlib

    from ros_harness import node_in_process

    node_module = importlib.import_module(module)
    checked: list = []
    monkeypatch.setattr(node_module, "warn_if_domain_open", checked.append)
    with node_in_process(ros_domain, getattr(node_module, node_class), *ros_args) as node:
        assert checked == [node]
