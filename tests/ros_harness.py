"""Helpers for multi-process tests on real rclpy and Fast DDS.

Each test gets its own ROS domain (``ros_domain`` fixture in conftest.py), discovery stays on
localhost, every node runs in its own process (:class:`NodeProcess`) and is stopped on exit even
when the test fails, and waiting is always "until a condition holds, or a timeout" — never a
fixed sleep. :func:`node_in_process` builds a node in the test process instead, on a context of
its own, for calling its callbacks directly (:func:`capture_publishers` keeps what it publishes).
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence
from unittest import mock

from icl_common.core.processes import VENV_BIN
from icl_common.core import topics
from icl_common.core.processes import ros_environment, stop_process
from icl_common.ros.nodes import ContextNode
from icl_sim_node.core.sim_state import SimState

#: ROS domain ids the tests use: 1..100 (ROS 2's docs keep ids above 101 for fear of Linux's
#: ephemeral ports; 0 is left to users).
_DOMAINS = 100
#: Under pytest-xdist each worker (``gw0``, ``gw1``, ...) walks its own block of ids, so two tests
#: running at once never share a domain; a serial run has the whole range.
_WORKERS = max(1, int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0) % _WORKERS
_BLOCK = _DOMAINS // _WORKERS
_domain_ids = itertools.count(os.getpid() % _BLOCK)


def resolved(name: str, namespace: str = "/") -> str:
    """The absolute name a node in ``namespace`` gives the (relative) topic or service ``name``
    (rclpy's own expansion; ``resolved(topics.SIM_STATE_TOPIC, "/r1") == "/r1/sim/state"``)."""
    from rclpy.expand_topic_name import expand_topic_name

    return expand_topic_name(name, "node", namespace)


def next_domain_id() -> int:
    """A ROS domain id (1..100) that no other test of this run uses at the same time: the next one of
    this worker's block."""
    return 1 + _WORKER * _BLOCK + next(_domain_ids) % _BLOCK


class NodeProcess:
    """A node started as its own process; a context manager that always stops it.

    ``command`` is a console script in the venv (e.g. ``"sim_node"``) or a full argv list.
    Output goes to a log file, shown by :meth:`log` (and printed when the test fails).
    """

    def __init__(self, command: str | Sequence[str], domain_id: int, args: Sequence[str] = (), cwd: Path | None = None):
        argv = [str(VENV_BIN / command)] if isinstance(command, str) else list(command)
        self.argv = argv + list(args)
        self.domain_id = domain_id
        self.cwd = cwd
        self._log_file = tempfile.NamedTemporaryFile("w+", prefix="node-", suffix=".log", delete=False)
        self.process: subprocess.Popen | None = None

    def start(self) -> "NodeProcess":
        """Start the process (in its own process group)."""
        self.process = subprocess.Popen(
            self.argv,
            env=ros_environment(self.domain_id),
            stdout=self._log_file,
            stderr=subprocess.STDOUT,
            cwd=self.cwd,
            start_new_session=True,
        )
        return self

    def alive(self) -> bool:
        """True while the process runs."""
        return self.process is not None and self.process.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Send ``sig``, wait, escalate to SIGTERM then SIGKILL; return the exit code."""
        if self.process is None:
            return None
        return stop_process(self.process, sig, timeout)

    def log(self) -> str:
        """Everything the process printed so far."""
        self._log_file.flush()
        return Path(self._log_file.name).read_text(errors="replace")

    def __enter__(self) -> "NodeProcess":
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
        if exc_info[0] is not None:
            print(f"--- log of {' '.join(self.argv)} ---\n{self.log()}", file=sys.stderr)


@contextmanager
def node_in_process(domain_id: int, make_node: Callable[[Any], Any], *ros_args: str) -> Iterator[Any]:
    """The node ``make_node(context)`` builds in this process on an rclpy context of its own
    (domain ``domain_id``, discovery on localhost, ``ros_args`` such as ``-p name:=value``, logs at
    FATAL only), destroyed and shut down afterwards: for calling a node's callbacks directly."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    with mock.patch.dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"):  # rcl reads it in init
        rclpy.init(context=context, domain_id=domain_id, args=["test", "--ros-args", "--log-level", "fatal", *ros_args])
    try:
        node = make_node(context)
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def capture_publishers(node: Any) -> dict[str, list]:
    """Replace the ``publish`` of every publisher of ``node`` by an append to a list: topic -> messages
    (nothing goes out on DDS)."""
    published: dict[str, list] = defaultdict(list)
    for publisher in node.publishers:
        publisher.publish = published[publisher.topic_name].append
    return published


class TestClient(ContextNode):
    """An rclpy node in the test process, on its own context and domain."""

    __test__ = False  # not a pytest test class

    def __init__(self, domain_id: int, name: str = "test_client"):
        super().__init__(name, domain_id)

    def spin_for(self, seconds: float) -> None:
        """Spin for a while (only to let messages that may arrive arrive; never to wait for one)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def call(self, client, request, timeout: float = 10.0):
        """Call a service once it is available and return its response."""
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {client.srv_name} not available after {timeout:.0f} s")
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"response of {client.srv_name}")
        return future.result()


def collect(client: TestClient, msg_type: type, topic: str, qos=None) -> list:
    """Subscribe ``client`` to ``topic`` and return the list the messages are appended to.

    The default QoS is reliable and transient-local (depth 10), so it also receives what a
    latched publisher (e.g. the sim's first frame) sent before the subscription matched.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    if qos is None:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    received: list = []
    client.node.create_subscription(msg_type, topic, received.append, qos)
    return received


def wait_for_subscribers(client: TestClient, publisher, count: int = 1, timeout: float = 20.0) -> None:
    """Spin until ``publisher`` has matched at least ``count`` subscriptions."""
    client.spin_until(lambda: publisher.get_subscription_count() >= count, timeout,
                      f"{count} subscriber(s) of {publisher.topic_name}")


def icl_command(*args: str) -> list[str]:
    """The argv of ``icl <args>`` in the venv, for :class:`NodeProcess`."""
    return [str(VENV_BIN / "icl"), *args]


def sync_with_sim(client: TestClient, states: list, timeout: float = 30.0) -> None:
    """Return once the sim node has matched every endpoint that ``client`` created before.

    Fast DDS drops a sample that a volatile reader gets before it has itself matched the writer,
    even when the writer already counts the reader (``get_subscription_count()``): 2 of 15 first
    Twists sent right after that count turned 1 never reached a fresh sim node. This barrier
    publishes an invalid plan on the latched ``/instruction/stages`` (the sim reads it
    transient-local, so it gets it whenever it matches) and waits for the sim's ``plan_error``
    document on ``states`` (the collected ``/sim/state`` messages). Discovery announces a
    participant's endpoints in creation order over a reliable channel, so by then the sim has
    matched the earlier ones too (0 of 25 first Twists lost with it). It clears the sim's plan:
    publish the real plan afterwards.
    """
    from std_msgs.msg import String

    from icl_common.ros.nodes import LATCHED_QOS

    already = len(states)

    def answered() -> bool:
        return any(SimState.from_json(m.data).event == "plan_error" for m in states[already:])

    probe = client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS)
    probe.publish(String(data='{"sync probe": true}'))
    client.spin_until(answered, timeout, "the sim's answer to the sync probe")


@dataclass
class SimEndpoints:
    """The test's end of the sim node's default topics and services (see :func:`connect_sim`)."""

    images: list  # sensor_msgs/Image from /camera/image_raw
    odoms: list  # nav_msgs/Odometry from /odom
    states: list  # std_msgs/String from /sim/state
    cmd_vel: Any  # publisher of geometry_msgs/Twist
    plans: Any  # latched publisher of std_msgs/String on /instruction/stages
    gripper: Any  # std_srvs/SetBool client
    reset: Any  # std_srvs/Trigger client

    def latest(self) -> SimState:
        """The last ``/sim/state`` document."""
        return SimState.from_json(self.states[-1].data)


def connect_sim(client: TestClient, timeout: float = 30.0) -> SimEndpoints:
    """Collect the sim's outputs, make publishers and clients for its inputs, and return once the
    first frame, odometry and state arrived, both services answer and :func:`sync_with_sim`
    passed (which leaves one ``plan_error`` document in ``states`` and the sim without a plan)."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Image
    from std_msgs.msg import String
    from std_srvs.srv import SetBool, Trigger

    from icl_common.ros.nodes import COMMAND_QOS, LATCHED_QOS

    sim = SimEndpoints(
        images=collect(client, Image, topics.CAMERA_TOPIC),
        odoms=collect(client, Odometry, topics.ODOM_TOPIC),
        states=collect(client, String, topics.SIM_STATE_TOPIC),
        cmd_vel=client.node.create_publisher(Twist, topics.CMD_VEL_TOPIC, COMMAND_QOS),
        plans=client.node.create_publisher(String, topics.STAGES_TOPIC, LATCHED_QOS),
        gripper=client.node.create_client(SetBool, topics.GRIPPER_SERVICE),
        reset=client.node.create_client(Trigger, topics.SIM_RESET_SERVICE),
    )
    client.spin_until(lambda: sim.images and sim.odoms and sim.states, timeout, "the first frame, odometry and state")
    wait_for_subscribers(client, sim.cmd_vel, timeout=timeout)
    wait_for_subscribers(client, sim.plans, timeout=timeout)
    for service in (sim.gripper, sim.reset):
        if not service.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {service.srv_name} not available after {timeout:.0f} s")
    sync_with_sim(client, sim.states, timeout)
    return sim
