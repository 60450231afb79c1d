"""The ``icl`` command: one subcommand per job, each implemented by a module's ``main(argv)``.

Subcommand modules are imported only when run, so ``icl --help`` stays fast and a job that
does not need torch or rclpy never imports them.
"""
from __future__ import annotations

import importlib
import sys
from typing import Callable, Sequence

#: subcommand -> (module:function, one-line description)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("icl_sim_node.ros.sim_node:main", "run the PyBullet kitchen simulation node"),
    "instruction": ("icl_instruction_node.ros.instruction_node:main", "run the instruction (plan) node"),
    "policy": ("icl_policy_node.ros.policy_node:main", "run the MDQN policy node"),
    "train": ("icl_policy_node.training.train_cli:main", "train the MDQN with the incremental curriculum"),
    "evaluate": ("icl_policy_node.training.evaluate:main", "evaluate a checkpoint greedily (success, SPL)"),
    "pretrain-encoder": ("icl_policy_node.training.pretrain:main", "pretrain the 'sim' visual encoder"),
    "parse": ("icl_instruction_node.core.parse_cli:main", "print the plan of an instruction (no ROS)"),
    "instruct": ("icl_bringup.ros.instruct:main", "publish an instruction and print the plan that comes back"),
    "record": ("icl_bringup.ros.recorder:main", "record topics to an MCAP file"),
    "replay": ("icl_bringup.ros.mcap_replay:main", "republish an MCAP recording with its timing"),
    "demo": ("icl_bringup.ros.graph_demo:main", "run the whole graph on the paper's example instruction"),
    "oracle-demo": ("icl_bringup.core.oracle_demo:main", "run the oracle through the paper's example in every layout (no ROS)"),
    "experiments": ("icl_policy_node.experiments.cli:main", "run the paper's experiment suites (seeds, budgets, Ray) and write docs/results.md"),
    "bench": ("icl_bringup.core.bench:main", "run a benchmark from bench/ and write its JSON"),
}


class CommandUnavailable(RuntimeError):
    """A subcommand whose module (or its ``main``) is not installed."""


def _resolve(name: str) -> Callable[[Sequence[str] | None], int | None]:
    """The ``main`` of subcommand ``name``; :class:`CommandUnavailable` if it is not installed."""
    target = SUBCOMMANDS[name][0]
    module_name, function_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        if error.name is None or not (module_name + ".").startswith(error.name + "."):
            raise  # the module exists but one of its imports is missing: show that as it is
        raise CommandUnavailable(f"command {name!r} is not available: module {module_name} is not installed") from error
    main_function = getattr(module, function_name, None)
    if not callable(main_function):
        raise CommandUnavailable(f"command {name!r} is not available: {target} is not defined")
    return main_function


def _usage() -> str:
    width = max(len(name) for name in SUBCOMMANDS)
    lines = ["usage: icl <command> [args...]", "", "commands:"]
    lines += [f"  {name:<{width}}  {description}" for name, (_, description) in SUBCOMMANDS.items()]
    lines += ["", "Run 'icl <command> --help' for a command's options."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch ``icl <command> args...`` to the command's module."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(f"icl: unknown command {name!r}; choose one of: {', '.join(SUBCOMMANDS)}", file=sys.stderr)
        return 2
    try:
        command_main = _resolve(name)
    except CommandUnavailable as error:
        print(f"icl: {error}", file=sys.stderr)
        return 2
    result = command_main(rest)
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
