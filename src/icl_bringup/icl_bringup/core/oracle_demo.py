"""``icl oracle-demo``: the oracle carries out the paper's example instruction in every layout.

``--layouts`` takes layout names, ``gen:SEED`` and ``gen:A-B`` (space- or comma-separated; see
:func:`icl_sim_node.core.layouts.parse_layouts`). For each layout it prints each subtask as it
completes, with the step count, and saves a picture (camera frames beside a top-down map with the
path) as ``OUT/oracle_<layout>.png`` (``oracle_gen_5.png`` for ``gen:5``). Exit status
0 when every layout succeeded, 1 when the oracle failed somewhere, 2 for bad arguments (a bad
layout list, an instruction that does not parse or names an object a layout lacks, a bad image
size or folder).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

from icl_instruction_node.core.parser import PAPER_INSTRUCTION
from icl_sim_node.core.env import ICLKitchenEnv
from icl_sim_node.core.layouts import LAYOUTS, parse_layouts
from icl_sim_node.core.pictures import episode_picture, record_oracle_episode

PROG = "icl oracle-demo"


def main(argv: Sequence[str] | None = None) -> int:
    """Run the oracle demo; return 0 on success in every layout."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", nargs="+", default=list(LAYOUTS),
                        help=f"layouts: {', '.join(LAYOUTS)}, gen:SEED or gen:A-B (default: the drawn ones)")
    parser.add_argument("--instruction", default=PAPER_INSTRUCTION)
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="folder for the pictures")
    parser.add_argument("--image-size", type=int, default=160)
    parser.add_argument("--seed", type=int, default=0, help="episode seed (start pose)")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        layouts = parse_layouts(args.layouts)
    except ValueError as error:
        print(f"{PROG}: --layouts: {error}", file=sys.stderr)
        return 2
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"{PROG}: cannot write pictures to {args.out}: {error.strerror or error}", file=sys.stderr)
        return 2
    failures = []
    for layout in layouts:
        started = time.perf_counter()
        env = None
        try:  # an instruction that does not parse, an object this layout lacks, a bad image size
            env = ICLKitchenEnv(layout=layout, instruction=args.instruction, image_size=args.image_size)
            frames, log, success = record_oracle_episode(env, args.seed)
        except ValueError as error:
            print(f"{PROG}: layout {layout!r}: {error}", file=sys.stderr)
            if env is not None:
                env.close()
            return 2
        steps = len(frames) - 1
        print(f"[{layout}] {args.instruction!r} from {frames[0].pose}:")
        print("\n".join(f"  {line}" for line in log))
        picture = episode_picture(env.world, frames, f"oracle, layout '{layout}': {args.instruction}",
                                  args.out / f"oracle_{layout.replace(':', '_')}.png")
        print(f"  {'success' if success else 'FAILED'} in {steps} steps ({time.perf_counter() - started:.1f} s); picture: {picture}")
        env.close()
        if not success:
            failures.append(layout)
    if failures:
        print(f"{PROG}: the oracle failed in {', '.join(failures)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
