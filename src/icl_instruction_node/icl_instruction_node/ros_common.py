"""Helpers shared by every icl-ros node: config from declared parameters, QoS profiles, spinning.

Each process has one frozen config dataclass. Its field defaults are the ROS parameters'
defaults: :func:`declare_config` declares one parameter per field, reads the values back (from
``-p name:=value`` or ``--params-file``) into a new instance and logs the whole config once.
"""
from __future__ import annotations

import dataclasses
import json
import signal
import time
import sys
from typing import Callable, Sequence, TypeVar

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
#: Commands (Twist) and events: reliable, a short queue, nothing replayed to late joiners.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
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
    """Declare one parameter per field of ``config_class`` and return the config they give."""
    if not dataclasses.is_dataclass(config_class):
        raise TypeError(f"{config_class!r} is not a dataclass")
    defaults = config_class()
    values = {}
    for field in dataclasses.fields(config_class):
        default = getattr(defaults, field.name)
        declared = node.declare_parameter(field.name, _parameter_value(default)).value
        if isinstance(default, tuple):
            declared = tuple(declared)
        elif default is None and declared == "":
            declared = None
        values[field.name] = declared
    config = config_class(**values)
    node.get_logger().info(f"config: {json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)}")
    return config


def without_ros_args(argv: Sequence[str]) -> list[str]:
    """``argv`` (no program name) without its ROS arguments (``--ros-args ... [--]``), for argparse.

    ROS arguments that rcl cannot parse (e.g. a ``--params-file`` that is missing or not YAML)
    raise ValueError saying so.
    """
    try:
        return remove_ros_args(["program", *argv])[1:]
    except _rclpy.RCLError as error:
        raise ValueError(f"bad ROS arguments: {error}") from error


def spin_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM, then shut down cleanly.

    If the node has an ``on_shutdown()`` method (e.g. to publish a zero Twist) it is called
    before the node is destroyed, while the context is still valid. ROS arguments that rcl
    cannot parse (e.g. a ``--params-file`` that is missing or not YAML) raise ValueError.
    """
    try:
        rclpy.init(args=list(args) if args is not None else None, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except _rclpy.RCLError as error:  # an unreadable --params-file, a -p without a value, ...
        raise ValueError(f"bad ROS arguments: {error}") from error
    try:
        node = make_node()
    except BaseException:
        rclpy.try_shutdown()  # a node that cannot be built leaves no initialised context behind
        raise
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = {"requested": False}

    def request_stop(signum: int, frame: object) -> None:
        stop["requested"] = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while rclpy.ok() and not stop["requested"]:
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
    return 0


#: What building a node from bad parameters raises: a value our config rejects (ValueError), a
#: parameter of the wrong type (ParameterException) or a bad topic/service name.
BAD_CONFIG_ERRORS: tuple[type[Exception], ...] = (ValueError, ParameterException, NameValidationException)


def run_node(make_node: Callable[[], Node], program: str, argv: Sequence[str] | None = None) -> int:
    """:func:`spin_node` for a node's ``main``: a bad parameter is one line on stderr and exit 2.

    ``argv`` are the arguments after the program name (``None``: ``sys.argv[1:]``), e.g.
    ``["--ros-args", "-p", "layout:=galley"]``; the message starts with ``program``.
    """
    args = [program, *(sys.argv[1:] if argv is None else argv)]
    try:
        return spin_node(make_node, args)
    except BAD_CONFIG_ERRORS as error:
        print(f"{program}: {error}", file=sys.stderr)
        return 2


class ContextNode:
    """An rclpy node on a context (and so a ROS domain) of its own, with an executor to spin it.

    For processes that talk to the graph without being one of its nodes: the tests' client, the
    demo's observer, benchmarks. Subclasses may set ``timeout_error`` to their own exception type.
    """

    timeout_error: type[Exception] = TimeoutError

    def __init__(self, name: str, domain_id: int, spin_period: float = 0.05,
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
