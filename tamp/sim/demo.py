"""``tamp demo``: the main job, one full pick-and-place cell episode.

Cartons arrive on the conveyor (the preset's generator, or ``--items FILE``); the conveyor
camera estimates each one's size and pose, the policy places it (SRP rearranges when
nothing is stable), every op is grounded into a timed arm trajectory and executed in a
Drake simulation; the carton settles in the physical world, and the ceiling camera's view of
that world corrects the belief. The run folder (``summary.json``, ``details.json``,
``states/``, ``replay.html``, ``utilization.png``, ``timeline.png``) goes beside ``--out``
(default ``runs/demo/``). ``--meshcat`` serves the episode live while it runs. The line
printed at the end includes the stack density measured in the world: real packed volume over
footprint x stack height (``details.json``, ``stack``).
"""
from __future__ import annotations

import json
from pathlib import Path

from tamp.packing.policies import HEURISTICS
from tamp.packing.sequences import generate_sequence, read_sequence
from tamp.packing.spec import spec_from_args

DEFAULT_LENGTH = 40
PALLET_LENGTH = 100  # cases of a generated order: more than a 1.2 m pallet holds, so the demo builds a full one
DEFAULT_SEED = 0
# what the founding paper's real-robot experiment reached on a preset (cartons packed, ops, utilisation)
PAPER_RESULT = {"lab": (16, 24, 0.712)}


def default_length(spec) -> int:
    """The generated sequence's default length: ``PALLET_LENGTH`` cases for a preset of case-pick
    orders (a pallet is built until it is full), else ``DEFAULT_LENGTH`` cartons."""
    return PALLET_LENGTH if spec.item_orders else DEFAULT_LENGTH


def configure(p):
    p.add_argument("--items", type=Path, default=None, help="carton sequence file (JSON or CSV, sizes in mm, m or cells)")
    p.add_argument("--length", type=int, default=None,
                   help=f"generated sequence length (default {DEFAULT_LENGTH}; {PALLET_LENGTH} cases of an order on the pallet)")
    p.add_argument("--policy", default="auto", choices=["auto", "learned"] + sorted(HEURISTICS),
                   help="auto = the shipped checkpoint in policies/ if present, else the preset's best heuristic (dbl on the pallet, else hm)")
    p.add_argument("--meshcat", action="store_true", help="serve the episode live in meshcat (prints the URL)")
    p.add_argument("--hold", type=float, default=None,
                   help="with --meshcat: keep serving this many seconds after the episode (default: until Ctrl-C)")
    p.add_argument("--belt-yaw", type=float, default=10.0, help="an arriving carton's yaw on the belt: up to +- this (deg)")
    p.add_argument("--belt-offset", type=float, default=0.02, help="... and its offset: up to +- this (m)")
    p.add_argument("--max-nodes", type=int, default=100, help="SRP's MCTS node budget")
    p.add_argument("--search", default=None, metavar="M,R,T",
                   help="place arriving cartons with rollout search over the learned policy (tamp.policy.search)")
    p.add_argument("--grounding-budget", type=float, default=3.0, help="planning budget of one op (s, wall clock)")


def run(args) -> dict:
    import time

    from .cell_episode import EpisodeConfig
    from .run_folder import run_cell_episode

    spec = spec_from_args(args)
    length = default_length(spec) if args.length is None else args.length
    if length < 1:
        raise ValueError(f"--length must be >= 1, got {length}")
    items = read_sequence(args.items, spec) if args.items else generate_sequence(spec, length, args.seed)
    out_dir = args.out.parent if args.out is not None else Path("runs/demo")
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"meshcat: {meshcat.web_url()}")
    if args.grounding_budget <= 0:
        raise ValueError(f"--grounding-budget must be positive, got {args.grounding_budget}")
    from tamp.policy.search import parse_search

    if args.belt_yaw < 0 or args.belt_offset < 0:
        raise ValueError(f"--belt-yaw and --belt-offset must be >= 0, got {args.belt_yaw} and {args.belt_offset}")
    config = EpisodeConfig(seed=args.seed, belt_yaw_deg=args.belt_yaw, belt_offset_m=args.belt_offset,
                           srp_max_nodes=args.max_nodes,
                           grounding_budget_s=args.grounding_budget, search=parse_search(args.search))
    t0 = time.perf_counter()
    summary = run_cell_episode(spec.name, items, out_dir, policy=args.policy, config=config, meshcat=meshcat)
    wall = time.perf_counter() - t0
    stack = json.loads((out_dir / "details.json").read_text())["stack"]
    print(f"{spec.name}: {summary['items_packed']}/{summary['items_arrived']} cartons packed, utilisation "
          f"{summary['utilization']:.3f}, ops {summary['ops']}, robot {summary['robot_time_s']:.1f} s "
          f"({summary['cartons_per_robot_minute']:.1f} cartons per robot-minute), planning "
          f"{summary['planning_time_s']:.1f} s, grounding failures {summary['grounding_failures']} "
          f"(recovered {summary['recoveries']}); in the world: collisions {summary['world_collisions']}, collapses "
          f"{summary['world_collapses']}, placement error p95 {summary['placement_error_mm']['p95']:.1f} mm / "
          f"{summary['placement_error_deg']['p95']:.2f} deg, pick pose error p95 "
          f"{summary['pick_pose_error_mm']['p95']:.1f} mm, state corrections {summary['state_corrections']}; stack "
          f"density {stack['density']:.3f} ({stack['cartons']} cartons, {stack['volume_m3']:.3f} m3, "
          f"{stack['height_m']:.3f} m high); "
          f"{wall:.0f} s wall; run folder {out_dir}")
    if spec.name in PAPER_RESULT:
        n, ops, u = PAPER_RESULT[spec.name]
        print(f"the founding paper's real-robot run on this pallet: {n} cartons, {ops} ops, utilisation {u:.3f}; "
              f"here: {summary['items_packed']} cartons, {sum(summary['ops'].values())} ops, "
              f"utilisation {summary['utilization']:.3f}")
    if meshcat is not None:
        _hold(meshcat, args.hold)
    return summary


def _hold(meshcat, seconds) -> None:
    import time

    print(f"serving the recording at {meshcat.web_url()} ({'Ctrl-C to stop' if seconds is None else f'{seconds} s'})")
    try:
        if seconds is None:
            while True:
                time.sleep(1.0)
        time.sleep(seconds)
    except KeyboardInterrupt:
        pass
