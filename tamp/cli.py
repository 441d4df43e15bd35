"""The ``tamp`` command.

Each subcommand lives in its own module, imported only when it runs (so ``tamp bench
stability`` never loads torch or drake). A module provides ``configure(parser)`` to add its
options and ``run(args) -> dict`` returning the machine-readable result, which ``--out``
writes as JSON. Every subcommand takes ``--preset`` (or ``--bin FILE``), ``--seed`` and ``--out``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from tamp.packing.spec import DEFAULT_PRESET, PRESETS

# (group, name) -> (module, help); group None = top-level command
COMMANDS: dict[tuple[str | None, str], tuple[str, str]] = {
    (None, "demo"): ("tamp.sim.demo", "the main job: a full pick-and-place cell episode"),
    (None, "pack"): ("tamp.experiments.pack", "pack one item sequence symbolically (policy + LBCP)"),
    (None, "train"): ("tamp.policy.train", "train the packing policy (masked PPO)"),
    ("bench", "stability"): ("tamp.experiments.stability_bench", "random stable loading: LBCP vs baselines"),
    ("bench", "motion"): ("tamp.experiments.motion_bench", "ground operations into trajectories"),
    ("bench", "perception"): ("tamp.experiments.perception_bench", "rendered heightmaps vs truth"),
    ("bench", "physics"): ("tamp.experiments.physics_bench", "stability rules judged in physics"),
    ("bench", "world"): ("tamp.experiments.world_bench", "the physical world: contact models, settles, creep"),
    ("eval", "policy"): ("tamp.experiments.policy_eval", "packing policies on the fixed test set"),
    ("eval", "srp"): ("tamp.experiments.srp_eval", "rearrangement planning on the fixed test set"),
    ("viz", "op"): ("tamp.experiments.viz_op", "record one grounded operation to a meshcat HTML replay"),
}


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS), help="bin and item set")
    p.add_argument("--bin", type=Path, default=None, metavar="FILE",
                   help="a user-defined bin spec (YAML or JSON, e.g. size_mm, cell_mm); replaces --preset")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--out", type=Path, default=None, help="write the result as JSON to this file")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="tamp", description=__doc__.splitlines()[0])
    top = parser.add_subparsers(dest="command", required=True)
    groups: dict[str, argparse._SubParsersAction] = {}
    for (group, name), (module, help_) in COMMANDS.items():
        if group is None:
            sub = top.add_parser(name, help=help_)
        else:
            if group not in groups:
                gp = top.add_parser(group, help=f"{group} subcommands")
                groups[group] = gp.add_subparsers(dest="sub", required=True)
            sub = groups[group].add_parser(name, help=help_)
        sub.set_defaults(_module=module)
        _add_common(sub)
        try:
            importlib.import_module(module).configure(sub)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
            sub.set_defaults(_missing=f"'{module}' is not part of this build yet")
    return parser


def write_json(result: dict, path: Path | None) -> None:
    if path is None:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=2, sort_keys=False))
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "_missing", None):
        print(f"tamp: {args._missing}", file=sys.stderr)
        return 2
    try:
        result = importlib.import_module(args._module).run(args)
    except ValueError as e:
        print(f"tamp: error: {e}", file=sys.stderr)
        return 2
    write_json(result, args.out)
    if args.out is not None:
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
