"""Helpers shared by every icl-ros node: config from declared parameters, QoS profiles, the
process's ``main`` (:func:`run_node`) and :class:`ContextNode` for processes outside the graph.

Each process has one frozen config dataclass. Its field defaults are the ROS parameters'
defaults: :func:`declare_config` declares one parameter per field, reads the values back (from
``-p name:=value`` or ``--params-file``) into a new instance and logs the whole config once.

Queues (docs/ros.md, "Overload"): commands keep the newest (:data:`COMMAND_QOS`), instructions are
never dropped at the reader (:data:`EVENT_QOS`), service servers queue :data:`SERVICE_QUEUE_DEPTH`
requests (:data:`SERVICE_QOS`). :func:`warn_if_domain_open` is the one warning about a domain
that other hosts reach (docs/security.md).
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
import sys
from typing import Callable, Mapping, Sequence, TypeVar

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

ConfigT = TypeVar("ConfigT")

#: The last message stays available to subscribers that join later (plans, status).
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Commands (Twist): reliable, nothing replayed to late joiners, and latest wins: a burst beyond
#: the 10 queued keeps the newest (a controller wants the command in force, not a stale backlog).
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Events that each need an answer (instructions): reliable and keep-all, so the reader's queue
#: never drops one; what the sender's writer drops before delivery DDS reports as lost.
EVENT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Requests a service server queues; rclpy's default services profile keeps 10, which answered
#: 39 of 1,000 concurrent calls (docs/ros.md has the measurement).
SERVICE_QUEUE_DEPTH = 1000
#: Service servers: reliable, :data:`SERVICE_QUEUE_DEPTH` requests queued.
SERVICE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=SERVICE_QUEUE_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Camera frames: reliable (one frame per primitive in discrete mode, none may be lost), shallow.
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def _parameter_value(value: object) -> object:
    """ROS parameters have no tuple or None type: tuples become lists, None becomes ''."""
    if isinstance(value, tuple):
        return list(value)
    if value is None:
        return ""
    return value


def declare_config(node: Node, config_class: type[ConfigT]) -> ConfigT:
    """Declare one parameter per field of ``config_class`` and return the config they give.

    A field that is itself a dataclass (e.g. ``reward: RewardConfig``) is flattened into one
    parameter per nested field, named with the field as prefix (``reward.step_penalty``). The
    config is logged once, at INFO.
    """
    if not dataclasses.is_dataclass(config_class):
        raise TypeError(f"{config_class!r} is not a dataclass")
    config = _declared(node, config_class, config_class(), "")
    node.get_logger().info(f"config: {json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)}")
    return config


def _declared(node: Node, config_class: type[ConfigT], defaults: ConfigT, prefix: str) -> ConfigT:
    values = {}
    for field in dataclasses.fields(config_class):
        default = getattr(defaults, field.name)
        if dataclasses.is_dataclass(default):
            values[field.name] = _declared(node, type(default), default, f"{prefix}{field.name}.")
            continue
        declared = node.declare_parameter(prefix + field.name, _parameter_value(default)).value
        if isinstance(default, tuple):
            declared = tuple(declared)
        elif default is None and declared == "":
            declared = None
        values[field.name] = declared
    return config_class(**values)


def domain_exposure(environ: Mapping[str, str] | None = None) -> str | None:
    """Why hosts other than this one can reach the process's ROS domain unauthenticated, or None.

    Read from ``environ`` (default ``os.environ``) as rcl reads it: Jazzy discovers the whole
    subnet unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is ``LOCALHOST`` or ``OFF`` (or, unset, the
    deprecated ``ROS_LOCALHOST_ONLY=1``); ``ROS_STATIC_PEERS`` adds hosts to any range but ``OFF``.
    SROS2 with ``ROS_SECURITY_ENABLE=true`` and ``ROS_SECURITY_STRATEGY=Enforce`` admits only
    participants with the keystore's certificates, so then nothing is exposed.
    """
    env = os.environ if environ is None else environ
    if env.get("ROS_SECURITY_ENABLE") == "true" and env.get("ROS_SECURITY_STRATEGY") == "Enforce":
        return None
    discovery = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    if not discovery and env.get("ROS_LOCALHOST_ONLY") == "1":
        discovery = "LOCALHOST"
    if discovery == "OFF":
        return None
    if discovery != "LOCALHOST":
        return f"ROS_AUTOMATIC_DISCOVERY_RANGE is {discovery or 'unset'}, so discovery reaches the whole subnet"
    peers = env.get("ROS_STATIC_PEERS", "")
    return f"ROS_STATIC_PEERS={peers} adds other hosts" if peers else None


def warn_if_domain_open(node: Node) -> None:
    """Log one warning when other hosts can reach ``node``'s domain and security is off (see
    :func:`domain_exposure`); the sim and policy nodes call it at start."""
    exposure = domain_exposure()
    if exposure is not None:
        node.get_logger().warning(
            f"ROS domain {node.context.get_domain_id()} is open: {exposure}, and SROS2 security is not "
            "enforced; any host there can publish /cmd_vel, call /gripper and /sim/reset and set this node's "
            "parameters. Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST or enforce security (docs/security.md).")


def without_ros_args(argv: Sequence[str]) -> list[str]:
    """``argv`` (no program name) without its ROS arguments (``--ros-args ... [--]``), for argparse.

    ROS arguments that rcl cannot parse (e.g. a ``--params-file`` that is missing or not YAML)
    raise ValueError saying so.
    """
    try:
        return remove_ros_args(["program", *argv])[1:]
    except _rclpy.RCLError as error:
        raise ValueError(f"bad ROS arguments: {error}") from error


def _start_node(make_node: Callable[[], Node], args: Sequence[str]) -> Node:
    """Init rclpy with ``args`` (program name first) and build the node; on any failure the
    context is shut down again. ROS arguments that rcl cannot parse raise ValueError."""
    try:
        rclpy.init(args=list(args), signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except _rclpy.RCLError as error:  # an unreadable --params-file, a -p without a value, ...
        raise ValueError(f"bad ROS arguments: {error}") from error
    try:
        return make_node()
    except BaseException:
        rclpy.try_shutdown()  # a node that cannot be built leaves no initialised context behind
        raise


def _spin_until_stopped(node: Node) -> None:
    """Spin ``node`` until SIGINT/SIGTERM or its ``finished()``, then shut it and rclpy down."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    finished: Callable[[], bool] = getattr(node, "finished", lambda: False)
    stop = {"requested": False}

    def request_stop(signum: int, frame: object) -> None:
        stop["requested"] = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while rclpy.ok() and not stop["requested"] and not finished():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        on_shutdown = getattr(node, "on_shutdown", None)
        if callable(on_shutdown) and rclpy.ok():
            on_shutdown()
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


#: What building a node from bad parameters raises: a value our config rejects (ValueError), a
#: parameter of the wrong type (ParameterException) or a bad topic/service name.
BAD_CONFIG_ERRORS: tuple[type[Exception], ...] = (ValueError, ParameterException, NameValidationException)


def run_node(make_node: Callable[[], Node], program: str, argv: Sequence[str] | None = None) -> int:
    """A node process's ``main``: init rclpy, build the node, spin it, shut down cleanly.

    ``argv`` are the arguments after the program name (``None``: ``sys.argv[1:]``), e.g.
    ``["--ros-args", "-p", "layout:=galley"]``. Bad ROS arguments or a node that its parameters
    cannot build (:data:`BAD_CONFIG_ERRORS`) give one line on stderr, starting with ``program``,
    and status 2. The node spins until SIGINT/SIGTERM or, for a node that ends on its own (a
    replay, a training run), until its ``finished()`` returns True. Its ``on_shutdown()``, if it
    has one (e.g. to publish a zero Twist), is called before it is destroyed, while the context
    is still valid. Returns the node's ``exit_code`` attribute if it has one, else 0.
    """
    args = [program, *(sys.argv[1:] if argv is None else argv)]
    try:
        node = _start_node(make_node, args)
    except BAD_CONFIG_ERRORS as error:
        print(f"{program}: {error}", file=sys.stderr)
        return 2
    _spin_until_stopped(node)
    return int(getattr(node, "exit_code", 0))


class ContextNode:
    """An rclpy node on a context (and so a ROS domain) of its own, with an executor to spin it.

    For processes that talk to the graph without being one of its nodes: the tests' client, the
    demo's observer, ``icl instruct``, benchmarks. ``domain_id=None`` is the environment's
    ``ROS_DOMAIN_ID``. Subclasses may set ``timeout_error`` to their own exception type.
    """

    timeout_error: type[Exception] = TimeoutError

    def __init__(self, name: str, domain_id: int | None = None, spin_period: float = 0.05,
                 signal_handler_options: rclpy.signals.SignalHandlerOptions | None = None) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=signal_handler_options)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_period = spin_period

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str = "condition",
                   check: Callable[[], None] = lambda: None) -> None:
        """Spin until ``condition()`` holds, calling ``check()`` (which may raise) before each look;
        raise ``timeout_error`` naming ``what`` after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not condition():
            check()
            if time.monotonic() > deadline:
                raise self.timeout_error(f"timed out after {timeout:.0f} s waiting for {what}")
            self.executor.spin_once(timeout_sec=self.spin_period)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
