"""``icl train``: train the MDQN on an instruction with the incremental curriculum.

Examples::

    icl train --instruction "find the bread, take it, go to the fridge, and place the bread inside"
    icl train --objects 9 --instruction "find the bread"
    icl train --no-curriculum --instruction "find the bread, take it"
    icl train --layouts gen:0-63 --instructions templates --heldout-pairs apple:sink,mug:shelf
    icl train --resume runs/ICLKitchen-v0__icl__1__1765600000
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any, Sequence

from icl_instruction_node.core.plan import InstructionError

from icl_policy_node.core.devices import DeviceError
from icl_policy_node.core.train_config import FLAT_KEYS, PRESETS, ConfigError, TrainConfig, preset
from icl_policy_node.training.curriculum import resolve_objects

#: Flags that set one config field each: flag -> (field, type, help).
FIELD_FLAGS: dict[str, tuple[str, type, str]] = {
    "--instruction": ("task.instruction", str, "the instruction to learn (parsed into curriculum stages)"),
    "--layout": ("task.layout", str, "world layout (kitchen, galley, island, tiny or gen:SEED)"),
    "--layouts": ("task.layouts", str, "training layouts, one drawn per episode: a list like kitchen,gen:0-63 "
                  "(held-out seeds gen:1000-1999 are refused)"),
    "--instructions": ("task.instructions", str, "instruction set, one drawn per episode: templates, paper or a "
                       "file, one instruction a line (instead of --instruction and --objects)"),
    "--heldout-pairs": ("task.heldout_pairs", str, "object:receptacle pairs kept out of training, comma-separated "
                        "(with --instructions templates the default is six pairs)"),
    "--seed": ("seed", int, "seed of everything (torch, numpy, random, world)"),
    "--exp-name": ("run.exp_name", str, "experiment name used in the run folder's name"),
    "--runs-dir": ("run.runs_dir", str, "folder that holds the run folders"),
    "--encoder": ("encoder.name", str, "frozen visual encoder: sim (default) or resnet18"),
    "--encoder-weights": ("encoder.weights", str, "weights file of the encoder (required for resnet18)"),
    "--stage-episodes": ("curriculum.stage_episodes", int, "episode budget of each stage"),
    "--maxtime": ("task.maxtime", int, "step limit of an episode"),
    "--image-size": ("task.image_size", int, "camera image side in pixels (128; 224 for resnet18)"),
    "--epsilon": ("exploration.epsilon_start", float, "exploration rate at the start of the first stage "
                  "(later stages: --set exploration.epsilon_restart=...)"),
    "--device": ("run.device", str, "where the networks run: auto (a GPU if present), cpu or cuda; "
                 "a resumed run may change it"),
}


def parse_assignment(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` for a :class:`TrainConfig` field, the value converted to the field's type."""
    defaults = TrainConfig.field_defaults()
    key, separator, value = text.partition("=")
    if not separator or key not in defaults:
        renamed = f" ({key} is now {FLAT_KEYS[key]})" if key in FLAT_KEYS else ""
        raise ConfigError(f"--set takes KEY=VALUE with KEY one of: {', '.join(defaults)}; got {text!r:.200}{renamed}")
    default = defaults[key]
    try:
        if isinstance(default, bool):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError("expected true or false")
            return key, value.lower() in ("true", "1")
        if isinstance(default, tuple):
            kind = type(default[0]) if default else str
            return key, tuple(kind(part) for part in value.split(",") if part)
        return key, type(default)(value)
    except (ValueError, OverflowError) as error:
        raise ConfigError(f"bad value for {key}: {value!r} ({error})") from None


def build_parser() -> argparse.ArgumentParser:
    """The ``icl train`` argument parser."""
    parser = argparse.ArgumentParser(prog="icl train", description=__doc__.splitlines()[0].replace("``", ""),
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n".join(__doc__.splitlines()[2:]).replace("``", ""))
    parser.add_argument("--preset", default="default", help=f"starting config: {', '.join(PRESETS)}")
    for flag, (_, kind, text) in FIELD_FLAGS.items():
        parser.add_argument(flag, type=kind, help=text)
    parser.add_argument("--objects", help="training objects, sampled per episode: 'bowl,bread,vase' or a count (9)")
    parser.add_argument("--no-curriculum", action="store_true", help="train only the final stage, from scratch, "
                        "with the whole budget (the paper's baseline)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any other config field")
    parser.add_argument("--resume", metavar="RUN", help="continue a killed run folder from its last checkpoint")
    parser.add_argument("--copy-model", metavar="PATH", help="when done, write the final model here "
                        "(without the training state, as shipped)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def asked_changes(args: argparse.Namespace) -> dict[str, Any]:
    """The config fields the command line sets explicitly (on top of the preset)."""
    changes: dict[str, Any] = {}
    for flag, (field, _, _) in FIELD_FLAGS.items():
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        if value is not None:
            changes[field] = value
    if args.objects is not None:
        changes["task.objects"] = resolve_objects(args.objects)
    if args.no_curriculum:
        changes["curriculum.enabled"] = False
    changes.update(parse_assignment(text) for text in args.set)
    return changes


def check_copy_target(path: str) -> Path:
    """Where ``--copy-model`` writes, checked before training: a file path in a folder that exists
    (a folder, or a path in a missing folder, is a :class:`ConfigError`)."""
    target = Path(path)
    if target.is_dir():
        raise ConfigError(f"--copy-model {path!r:.200} is a folder; give the file to write, e.g. {target / 'model.pt'}")
    if not target.parent.is_dir():
        raise ConfigError(f"--copy-model {path!r:.200}: folder {str(target.parent)!r:.200} does not exist")
    return target


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``icl train``; returns 0 when done, 2 for bad input, 1 when training had to stop, 130 on
    Ctrl-C (after saving a checkpoint to resume from)."""
    args = build_parser().parse_args(argv)  # --help and usage errors end here, before torch is imported
    from icl_policy_node.core.checkpoint import CheckpointError, export_policy
    from icl_policy_node.core.encoders import EncoderError
    from icl_policy_node.training.trainer import TrainingError, TrainingInterrupted
    from icl_policy_node.training.training_run import ResumeError, resume_run, start_run

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    try:
        if args.copy_model:
            check_copy_target(args.copy_model)
        changes = asked_changes(args)
        if args.resume:
            result = resume_run(Path(args.resume), changes, show_progress=not args.no_progress)
        else:
            config: TrainConfig = preset(args.preset).replace(**changes)
            result = start_run(config, show_progress=not args.no_progress)
    except (InstructionError, ConfigError, EncoderError, ResumeError, CheckpointError, DeviceError) as error:
        print(f"icl train: {error}", file=sys.stderr)
        return 2
    except TrainingError as error:
        print(f"icl train: {error}", file=sys.stderr)
        return 1
    except TrainingInterrupted as interrupt:
        print(f"icl train: interrupted; checkpoint saved; resume with: icl train --resume {interrupt.run_dir}",
              file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("icl train: interrupted before training started; nothing to resume", file=sys.stderr)
        return 130
    if args.copy_model:
        export_policy(result.model_path, args.copy_model)
    print(json.dumps(result.summary(), indent=2))
    return 0
