"""Child processes of the ROS graph, without rclpy: their environment and how they are stopped.

The demo, the tests and the benchmarks start each node as a process of its own, in a process
group of its own (``start_new_session=True``), on a ROS domain of their choosing with discovery
limited to localhost; :func:`stop_process` stops such a process and everything it started.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Mapping

#: The folder of this interpreter's console scripts (``sim_node``, ``icl``, ``ros2``, ...): the venv's bin.
VENV_BIN = Path(sys.executable).parent
#: The RMW a child uses when the environment names none (the project runs on Fast DDS).
DEFAULT_RMW = "rmw_fastrtps_cpp"


def ros_environment(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a node process: ``base`` (default ``os.environ``) on ROS domain
    ``domain_id``, discovery on localhost only, its ``RMW_IMPLEMENTATION`` (else Fast DDS) and
    unbuffered Python output (logs appear as they are written)."""
    environment = dict(os.environ if base is None else base)
    environment.update(
        ROS_DOMAIN_ID=str(domain_id),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        RMW_IMPLEMENTATION=environment.get("RMW_IMPLEMENTATION") or DEFAULT_RMW,
        PYTHONUNBUFFERED="1",
    )
    return environment


def stop_process(process: subprocess.Popen, first_signal: int = signal.SIGINT, timeout: float = 10.0,
                 escalation_timeout: float = 5.0) -> int | None:
    """Stop the process group led by ``process``: ``first_signal``, wait up to ``timeout`` seconds,
    then SIGTERM and SIGKILL, waiting ``escalation_timeout`` seconds after each.

    Returns the exit status (``None`` only if even SIGKILL did not end it in time). A process
    that has already exited is only reaped.
    """
    for signum, wait in ((first_signal, timeout), (signal.SIGTERM, escalation_timeout),
                         (signal.SIGKILL, escalation_timeout)):
        if process.poll() is not None:
            break
        try:
            os.killpg(process.pid, signum)
        except ProcessLookupError:
            break
        try:
            process.wait(wait)
        except subprocess.TimeoutExpired:
            continue
    return process.poll()
