"""The ``icl_trainer`` node (``ros2 run icl_policy_node trainer``): curriculum training under ROS.

``backend:=inprocess`` trains on local worlds (as ``icl train``); ``backend:=ros`` trains against a
running sim node (:mod:`icl_policy_node.ros.ros_backend`; start the sim with
``-p stages_topic:=training/task``). With ``instruction_from_topic:=true`` the instruction is the
plan latched on ``/instruction/stages``. Every :class:`~icl_policy_node.core.train_config.TrainConfig` field is
a parameter too, named ``group.field`` (``-p curriculum.stage_episodes:=50``). Both backends publish ``/training/progress`` (JSON:
stage, episode, success_rate, epsilon, sps, ...) after every episode and write the run folder and
checkpoints of :mod:`icl_policy_node.training.training_run` (atomic files: an interrupted run never leaves a
broken checkpoint). Training runs in its own thread, so the executor keeps serving callbacks; the
node exits when training ends (status 0), fails (1) or is interrupted (130).
"""
from __future__ import annotations

import json
import logging
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import String

from icl_common.core import topics
from icl_common.core.log_text import clip
from icl_common.core.parameters import parameter
from icl_instruction_node.core.plan import InstructionError, Plan
from icl_common.ros.nodes import LATCHED_QOS, declare_config, refuse_undeclared_parameters, run_node

from icl_policy_node.core.checkpoint import CheckpointError
from icl_policy_node.core.train_config import ConfigError, TrainConfig
from icl_policy_node.core.encoders import EncoderError, FrozenEncoder
from icl_policy_node.ros.ros_backend import BackendStopped, RosBackend, RosBackendConfig
from icl_policy_node.training.curriculum import training_layouts
from icl_policy_node.training.training_run import ResumeError, start_run
from icl_policy_node.training.backend import EnvBackend
from icl_policy_node.training.trainer import TrainingError

BACKENDS: tuple[str, ...] = ("inprocess", "ros")
EXIT_FAILED, EXIT_INTERRUPTED = 1, 130
#: The parent of the training modules' Python loggers (``icl.train``, ``icl.pretrain``).
TRAINING_LOGGER = "icl"


@dataclass(frozen=True)
class TrainerNodeConfig(RosBackendConfig):
    """Parameters of the trainer node (the ROS backend's topics and timeouts included)."""

    backend: str = parameter("inprocess", "inprocess: train on local worlds (as icl train); ros: against a "
                                          "running sim node", choices=BACKENDS)
    instruction_from_topic: bool = parameter(False, "train the first plan latched on stages_topic instead of the "
                                                    "instruction parameter")
    stages_topic: str = parameter(topics.STAGES_TOPIC, "plans in, with instruction_from_topic")
    progress_topic: str = parameter(topics.TRAINING_PROGRESS_TOPIC, "one JSON progress document per episode out")
    run_dir: str = parameter("", "the run folder to create ('' = <runs_dir>/ICLKitchen-v0__<exp_name>__<seed>__<time>)")

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"unsupported backend {self.backend!r}; supported: {', '.join(BACKENDS)}")
        super().__post_init__()


class TrainingStopped(RuntimeError):
    """Raised in the training thread (from the progress callback) when the node shuts down."""


class RosLogHandler(logging.Handler):
    """Forwards Python logging records (the training loop's ``icl.*`` loggers) to a node's rclpy
    logger, so they reach the console and ``/rosout`` like the node's own messages."""

    def __init__(self, node: Node) -> None:
        super().__init__(logging.INFO)
        self._logger = node.get_logger()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            message = f"[{record.name}] {self.format(record)}"
        except Exception:  # a record whose arguments do not format: logging's own report, no crash
            self.handleError(record)
            return
        if record.levelno >= logging.CRITICAL:
            self._logger.fatal(message)
        elif record.levelno >= logging.ERROR:
            self._logger.error(message)
        elif record.levelno >= logging.WARNING:
            self._logger.warning(message)
        else:
            self._logger.info(message)


class TrainerNode(Node):
    """Runs one training session in a thread and publishes its progress (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("icl_trainer")
        self.config = declare_config(self, TrainerNodeConfig)
        self.train_config = declare_config(self, TrainConfig)
        refuse_undeclared_parameters(self)  # a flat (old) or misspelt name would train the defaults
        self._log_handler = RosLogHandler(self)  # the training loop logs with Python logging
        logging.getLogger(TRAINING_LOGGER).addHandler(self._log_handler)
        logging.getLogger(TRAINING_LOGGER).setLevel(logging.INFO)
        self.exit_code = EXIT_FAILED
        self.stop = threading.Event()
        self._plan_text: str | None = None
        self._plan_arrived = threading.Event()
        self._progress_pub = self.create_publisher(String, self.config.progress_topic, LATCHED_QOS)
        if self.config.instruction_from_topic:
            self.create_subscription(String, self.config.stages_topic, self._on_plan, LATCHED_QOS)
        # the ROS backend's publishers, clients and subscriptions are made here, in the main thread
        self._ros = RosBackend(self, self.config, self.stop) if self.config.backend == "ros" else None
        self._thread = threading.Thread(target=self._train, name="training", daemon=True)
        self._done = threading.Event()  # set when the training thread has ended
        self._start_timer = self.create_timer(0.1, self._start_training)  # once run_node handles signals

    def _start_training(self) -> None:
        self._start_timer.cancel()
        if not self._thread.is_alive() and not self.stop.is_set():
            self._thread.start()

    def _on_plan(self, msg: String) -> None:
        try:
            self._plan_text = Plan.from_json(msg.data).text
        except InstructionError as error:
            self.get_logger().error(f"ignoring plan on {self.resolve_topic_name(self.config.stages_topic)}: "
                                   f"{clip(str(error))}")
            return
        self._plan_arrived.set()

    def _instruction(self) -> str:
        """The instruction to train: the config's, or the first plan latched on the stages topic."""
        if not self.config.instruction_from_topic:
            return self.train_config.task.instruction
        self.get_logger().info(f"waiting for a plan on {self.resolve_topic_name(self.config.stages_topic)}")
        while not self._plan_arrived.wait(0.2):
            if self.stop.is_set():
                raise TrainingStopped("stopped while waiting for a plan")
        assert self._plan_text is not None
        return self._plan_text

    def _ros_backend(self, config: TrainConfig, encoder: FrozenEncoder) -> EnvBackend:
        assert self._ros is not None
        return self._ros.use(encoder, config.reward, config.task.image_size)

    def _publish_progress(self, progress: dict[str, Any]) -> None:
        if self.stop.is_set():
            raise TrainingStopped("stop requested")
        self._progress_pub.publish(String(data=json.dumps({"backend": self.config.backend, **progress})))

    def _train(self) -> None:
        """The training thread: one session, then ask the main loop to end."""
        try:
            config = self.train_config.replace(**{"task.instruction": self._instruction()})
            if self.config.backend == "ros" and len(training_layouts(config)) > 1:
                raise ConfigError(f"the ros backend trains in the one layout of its sim node; layouts "
                                  f"{config.task.layouts!r} names {len(training_layouts(config))} (use backend inprocess)")
            factory = {"backend_factory": self._ros_backend} if self.config.backend == "ros" else {}
            result = start_run(config, self._publish_progress, show_progress=False,
                               run_dir=Path(self.config.run_dir) if self.config.run_dir else None, **factory)
            self._progress_pub.publish(String(data=json.dumps(
                {"backend": self.config.backend, "done": True, "model": str(result.model_path),
                 "seconds": round(result.seconds, 1), "stages": result.stages})))
            self._progress_pub.wait_for_all_acked(Duration(seconds=2.0))  # delivered before the node exits
            self.get_logger().info(f"training done in {result.seconds:.0f} s; model {result.model_path}")
            self.exit_code = 0
        except (TrainingStopped, BackendStopped):
            self.get_logger().info("training interrupted; the checkpoints written so far are complete")
            self.exit_code = EXIT_INTERRUPTED
        except (ConfigError, InstructionError, TrainingError, CheckpointError, EncoderError, ResumeError,
                ValueError, OSError) as error:
            self.get_logger().error(f"training failed: {clip(str(error))}")
            self.exit_code = EXIT_FAILED
        finally:
            self._done.set()

    def finished(self) -> bool:
        """True once the training thread has ended (run_node then shuts the node down)."""
        return self._done.is_set()

    def on_shutdown(self) -> None:
        """Stop the training thread at its next step or episode and wait for it."""
        self.stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=60.0)
        logging.getLogger(TRAINING_LOGGER).removeHandler(self._log_handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``trainer``; a bad parameter exits with status 2 and says which."""
    return run_node(TrainerNode, "trainer", argv)


if __name__ == "__main__":
    sys.exit(main())
