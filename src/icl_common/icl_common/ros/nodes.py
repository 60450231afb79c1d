"""Helpers shared by every icl-ros node: config from declared parameters, QoS profiles, the
process's ``main`` (:func:`run_node`) and :class:`ContextNode` for processes outside the graph.

Each process has one frozen config dataclass. Its field defaults are the ROS parameters'
defaults: :func:`declare_config` declares one parameter per field, reads the values back (from
``-p name:=value`` or ``--params-file``) into a new instance and logs the whole config once.
Each parameter's descriptor (description, range, read-only) comes from its field's metadata
(:mod:`icl_common.core.parameters`); a set of a live parameter is validated by the config itself.

Queues (docs/ros.md, "Overload"): commands keep the newest (:data:`COMMAND_QOS`), instructions are
never dropped at the reader (:data:`EVENT_QOS`), service servers queue :data:`SERVICE_QUEUE_DEPTH`
requests (:data:`SERVICE_QOS`). :func:`warn_if_domain_open` is the one warning about a domain
that other hosts reach (docs/security.md).
"""
from __future__ import annotations

import dataclasses
import json
import math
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
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.utilities import remove_ros_args

from icl_common.core import topics
from icl_common.core.log_text import clip
from icl_common.core.parameters import ConfigParameter, config_parameters, replaced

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
#: What camera drivers, simulator bridges and ``ros2 bag play`` of a sensor topic offer: best-effort,
#: volatile, keep last 5 (rclpy's ``qos_profile_sensor_data``). Every subscriber matches it.
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
#: The values of a ``camera_qos`` parameter: ``auto`` follows the publishers
#: (:class:`MatchingSubscription`); the others are fixed (docs/ros.md, "QoS").
SUBSCRIPTION_QOS_CHOICES: dict[str, tuple[ReliabilityPolicy, DurabilityPolicy] | None] = {
    "auto": None,
    "sensor_data": (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
    "reliable": (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    "latched": (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
}


def matching_qos(offered: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """The strongest subscription QoS (keep last ``depth``) that matches every offered profile:
    reliable unless a publisher is best-effort, transient-local if all publishers are (so the
    latched last sample of a publisher that started earlier is received too). Without publishers:
    reliable, transient-local (what the sim offers)."""
    reliable = all(profile.reliability == ReliabilityPolicy.RELIABLE for profile in offered)
    transient = all(profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for profile in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def deserialized(cdr: bytes, msg_type: type) -> object | None:
    """The ``msg_type`` message that the CDR bytes ``cdr`` hold, or None where they do not
    deserialize as one (rmw refuses them: too short, a length beyond the data, ...)."""
    try:
        return deserialize_message(cdr, msg_type)
    except _rclpy.RMWError:
        return None


def create_checked_subscription(node: Node, msg_type: type, topic: str, callback: Callable[[object], None],
                                qos: QoSProfile, on_malformed: Callable[[int], None],
                                event_callbacks: SubscriptionEventCallbacks | None = None):
    """A subscription of ``msg_type`` on ``topic`` that sees every sample, also one that is not a
    ``msg_type``: it takes the raw CDR and deserializes it itself (:func:`deserialized`), so a
    malformed sample goes to ``on_malformed(its size in bytes)`` instead of vanishing inside rmw's
    take, and ``callback`` gets every good message as a plain subscription would."""

    def take(cdr: bytes) -> None:
        message = deserialized(cdr, msg_type)
        if message is None:
            on_malformed(len(cdr))
        else:
            callback(message)

    return node.create_subscription(msg_type, topic, take, qos, raw=True, event_callbacks=event_callbacks)


def qos_name(profile: QoSProfile) -> str:
    """``reliable/transient_local``, ``best_effort/volatile``, ... (for logs)."""
    return f"{profile.reliability.name.lower()}/{profile.durability.name.lower()}"


class MatchingSubscription:
    """A subscription whose QoS is chosen from what the topic's publishers offer, like ``ros2 bag
    record``'s adaptive QoS (``choice="auto"``), or fixed (another key of
    :data:`SUBSCRIPTION_QOS_CHOICES`).

    ``auto`` subscribes with :func:`matching_qos` of the publishers seen at creation (none yet:
    reliable, transient-local). When a publisher appears that this QoS does not match (DDS reports
    it as an incompatible QoS), and every ``recheck_period`` seconds, it compares the current
    publishers' :func:`matching_qos` with its own and, if they differ, subscribes again with
    that one: a best-effort camera is taken at best-effort; once only latched publishers remain,
    the subscription is latched again and receives their last sample. Without publishers it
    keeps its QoS. The callback sees every message of every subscription it made, so a latched
    sample may arrive twice (the callers ignore a repeated stamp).
    """

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[object], None], depth: int,
                 choice: str = "auto", recheck_period: float = 1.0) -> None:
        if choice not in SUBSCRIPTION_QOS_CHOICES:
            raise ValueError(f"QoS {choice!r} for {topic} is not supported; choose one of "
                             f"{', '.join(SUBSCRIPTION_QOS_CHOICES)}")
        self.node, self.msg_type, self.callback, self.depth = node, msg_type, callback, depth
        fixed = SUBSCRIPTION_QOS_CHOICES[choice]
        self.adaptive = fixed is None
        if fixed is None:
            qos = matching_qos([info.qos_profile for info in node.get_publishers_info_by_topic(
                node.resolve_topic_name(topic))], depth)
        else:
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=fixed[0], durability=fixed[1])
        self.subscription = self._subscribe(topic, qos)
        self.changes = 0
        if self.adaptive:
            node.create_timer(recheck_period, self.match_publishers)
        node.get_logger().info(f"{self.subscription.topic_name}: subscribed {qos_name(qos)} ({choice})")

    @property
    def qos(self) -> QoSProfile:
        """The QoS of the current subscription."""
        return self.subscription.qos_profile

    def _subscribe(self, topic: str, qos: QoSProfile):
        events = SubscriptionEventCallbacks(incompatible_qos=self._on_incompatible) if self.adaptive else None
        return self.node.create_subscription(self.msg_type, topic, self.callback, qos, event_callbacks=events)

    def _on_incompatible(self, info: QoSRequestedIncompatibleQoSInfo) -> None:
        self.match_publishers()

    def match_publishers(self) -> None:
        """Subscribe again if the current publishers' :func:`matching_qos` differs from ours."""
        topic = self.subscription.topic_name
        offered = [info.qos_profile for info in self.node.get_publishers_info_by_topic(topic)]
        wanted = matching_qos(offered, self.depth)
        current = self.qos
        if not offered or (wanted.reliability, wanted.durability) == (current.reliability, current.durability):
            return
        self.node.destroy_subscription(self.subscription)
        self.subscription = self._subscribe(topic, wanted)
        self.changes += 1
        self.node.get_logger().info(f"{topic}: publishers offer {', '.join(sorted({qos_name(q) for q in offered}))}; "
                                    f"subscribed {qos_name(wanted)} instead of {qos_name(current)}")


#: The int64 range of a ROS integer parameter: the descriptor's bound where a config names only one.
_INT64_RANGE = (-(2**63), 2**63 - 1)


def _parameter_value(value: object) -> object:
    """ROS parameters have no tuple or None type: tuples become lists, None becomes ''."""
    if isinstance(value, tuple):
        return list(value)
    if value is None:
        return ""
    return value


def _config_value(value: object, default: object) -> object:
    """A parameter's value in the config's types again (the inverse of :func:`_parameter_value`)."""
    if isinstance(default, tuple):
        return tuple(value)  # type: ignore[arg-type]  # a ROS array of the default's type
    if default is None and value == "":
        return None
    return value


def _descriptor(parameter: ConfigParameter) -> ParameterDescriptor:
    """The descriptor of one config parameter: its description, its bounds as the range of its type,
    read-only unless it is live, and in words what the range cannot say."""
    info, value = parameter.info, parameter.value
    descriptor = ParameterDescriptor(description=info.description, read_only=info.read_only,
                                     additional_constraints=info.constraints())
    low = info.above if info.above is not None else info.low
    if (low is None and info.high is None) or isinstance(value, bool):
        return descriptor
    if isinstance(value, int):
        lower = _INT64_RANGE[0] if low is None else math.floor(low) + 1 if info.above is not None else math.ceil(low)
        upper = _INT64_RANGE[1] if info.high is None else math.floor(info.high)
        descriptor.integer_range = [IntegerRange(from_value=lower, to_value=upper, step=0)]
    elif isinstance(value, float):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if low is None else float(low),
            to_value=math.inf if info.high is None else float(info.high), step=0.0)]
    return descriptor


def refuse_undeclared_parameters(node: Node) -> None:
    """A ValueError naming the ``-p NAME:=VALUE`` overrides this node declared no parameter for (a
    misspelt or renamed parameter would otherwise be ignored without a word); call it once every
    config of the node is declared."""
    unknown = sorted(name for name in node._parameter_overrides  # rclpy keeps the command line's -p here
                     if not node.has_parameter(name) and not name.startswith("qos_overrides."))
    if unknown:
        raise ValueError(f"unknown parameter(s) {', '.join(map(repr, unknown[:5]))[:300]}; "
                         f"`ros2 param list` or --help names this node's parameters")


def declare_config(node: Node, config_class: type[ConfigT],
                   on_change: Callable[[ConfigT], None] | None = None) -> ConfigT:
    """Declare one parameter per field of ``config_class`` and return the config they give.

    Each parameter gets the descriptor its field's :func:`~icl_common.core.parameters.parameter`
    metadata describes (description, range, read-only unless it is live). A field that is itself a
    dataclass (e.g. ``reward: RewardConfig``) is flattened into one parameter per nested field, named
    with the field as prefix (``reward.step_penalty``). The config is logged once, at INFO.

    A config with live parameters needs ``on_change``: a set of them is validated by building the
    would-be config (its ``__post_init__`` checks; a bad value is refused with that reason), and once
    set, ``on_change`` gets the new config. A successful set's reason says when the change takes
    effect. Read-only parameters are refused by rclpy ("Trying to set a read-only parameter").
    """
    if not dataclasses.is_dataclass(config_class):
        raise TypeError(f"{config_class!r} is not a dataclass")
    parameters = {parameter.name: parameter for parameter in config_parameters(config_class())}
    for parameter in parameters.values():
        node.declare_parameter(parameter.name, _parameter_value(parameter.value), _descriptor(parameter))
    config = replaced(config_class(), _changes(parameters, node.get_parameters(list(parameters))))
    node.get_logger().info(f"config: {json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)}")
    live = [name for name, parameter in parameters.items() if not parameter.info.read_only]
    if live:
        if on_change is None:
            raise TypeError(f"{config_class.__name__} has live parameters ({', '.join(live)}); pass on_change")
        _LiveConfig(node, parameters, config, on_change)
    return config


def _changes(parameters: Mapping[str, ConfigParameter], changed: Sequence[Parameter]) -> dict[str, object]:
    """The values of those ``changed`` parameters that are the config's (others are left to others)."""
    return {p.name: _config_value(p.value, parameters[p.name].value) for p in changed if p.name in parameters}


class _LiveConfig:
    """The set-parameters callbacks of one config with live parameters (see :func:`declare_config`)."""

    def __init__(self, node: Node, parameters: Mapping[str, ConfigParameter], config: object,
                 on_change: Callable[[object], None]) -> None:
        self.node, self.parameters, self.config, self.on_change = node, parameters, config, on_change
        node.add_on_set_parameters_callback(self.check)
        node.add_post_set_parameters_callback(self.apply)
        # rclpy 7 drops the reason of a successful on-set callback; the parameter services call
        # set_parameters_atomically, so the reason is added to its result
        self._set_atomically = node.set_parameters_atomically
        node.set_parameters_atomically = self.set_atomically  # type: ignore[method-assign]

    def when(self, changed: Sequence[Parameter]) -> str:
        """When the config's ``changed`` parameters take effect, in words ('' for none of them)."""
        return "; ".join(f"{p.name} takes effect {self.parameters[p.name].info.live}"
                         for p in changed if p.name in self.parameters)

    def check(self, changed: list[Parameter]) -> SetParametersResult:
        """Accept ``changed`` only if the config they would give passes its own checks."""
        try:
            replaced(self.config, _changes(self.parameters, changed))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True, reason=self.when(changed))

    def apply(self, changed: list[Parameter]) -> None:
        """Hand the new config to the node once ``changed`` are set, and log what changed."""
        changes = _changes(self.parameters, changed)
        if changes:
            self.config = replaced(self.config, changes)
            self.node.get_logger().info(f"parameters set: {clip(str(changes))}; {self.when(changed)}")
            self.on_change(self.config)

    def set_atomically(self, changed: list[Parameter]) -> SetParametersResult:
        """``Node.set_parameters_atomically``, with the reason of a success saying when it takes effect."""
        result = self._set_atomically(changed)
        if result.successful and not result.reason:
            result.reason = self.when(changed)
        return result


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
        cmd_vel = node.resolve_topic_name(topics.CMD_VEL_TOPIC)
        gripper, reset = (node.resolve_service_name(name) for name in (topics.GRIPPER_SERVICE, topics.SIM_RESET_SERVICE))
        node.get_logger().warning(
            f"ROS domain {node.context.get_domain_id()} is open: {exposure}, and SROS2 security is not "
            f"enforced; any host there can publish {cmd_vel}, call {gripper} and {reset} and set this node's "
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


#: What building a node from bad parameters raises: a value our config rejects (ValueError), an
#: rclpy ParameterException (a parameter of the wrong type: InvalidParameterTypeException; a value
#: outside its declared range: InvalidParameterValueException) or a bad topic/service name.
BAD_CONFIG_ERRORS: tuple[type[Exception], ...] = (ValueError, ParameterException, NameValidationException)
#: Arguments (outside ``--ros-args``) that ask a node executable for its help instead of starting it.
HELP_FLAGS = ("-h", "--help")


def _node_help(make_node: Callable[[], Node], program: str) -> str:
    """The ``--help`` text of a node executable: usage, its module's summary, how to configure it."""
    module = sys.modules.get(getattr(make_node, "__module__", ""))
    summary = ((module.__doc__ if module is not None else None) or "").strip().split("\n\n")[0].replace("``", "")
    return (f"usage: {program} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r __ns:=/NAMESPACE] "
            f"[-r FROM:=TO ...]]\n\n{summary}\n\nEvery field of the node's config is a ROS parameter (the whole "
            "config is logged at start; 'ros2 param list' shows them). Its topic and service names are relative: "
            "-r __ns:=/r1 moves them all under /r1. See docs/ros.md.")


def run_node(make_node: Callable[[], Node], program: str, argv: Sequence[str] | None = None) -> int:
    """A node process's ``main``: init rclpy, build the node, spin it, shut down cleanly.

    ``argv`` are the arguments after the program name (``None``: ``sys.argv[1:]``), e.g.
    ``["--ros-args", "-p", "layout:=galley"]``. ``-h``/``--help`` (outside ``--ros-args``) prints
    the node's help and returns 0 without starting anything. Bad ROS arguments or a node that its
    parameters cannot build (:data:`BAD_CONFIG_ERRORS`) give one line on stderr, starting with
    ``program``, and status 2. The node spins until SIGINT/SIGTERM or, for a node that ends on its
    own (a replay, a training run), until its ``finished()`` returns True. Its ``on_shutdown()``, if
    it has one (e.g. to publish a zero Twist), is called before it is destroyed, while the context
    is still valid. Returns the node's ``exit_code`` attribute if it has one, else 0.
    """
    args = [program, *(sys.argv[1:] if argv is None else argv)]
    try:
        if set(HELP_FLAGS).intersection(without_ros_args(args[1:])):
            print(_node_help(make_node, program))
            return 0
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
