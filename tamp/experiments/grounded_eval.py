"""Grounded SRP evaluation: the cell's closed loop in the physical world on the fixed test set,
for ``tamp eval srp --ground``.

Per sequence (one runner job, journaled, so an interrupted run resumes): one episode of
``tamp.sim.cell_episode`` (the world, both cameras, the arm simulation unless
``--no-arm-sim``; no recording): cartons arrive at random belt poses, the policy's picks are
grounded (ungroundable picks are masked and the policy decides again), SRP plans when
nothing stable grounds, a plan is executed only when all its ops ground, and the belief is
corrected from the ceiling camera. Reported: grounding success (grounded ops / grounding
attempts), recoveries, robot and planning time per packed item (and cartons per robot-minute,
robot time per op kind), utilisation, cartons packed and the stack density in the world per
episode (``per_episode``), and what the world measured: collisions, collapses, placement and
pick-pose errors (pooled over every op), each episode's largest release drop
(``release_drop_mm``), state corrections, wall time per episode, every grounding refusal.

Hook: ``configure_ground(parser)`` adds the options, ``run_grounded(args)`` runs the whole
evaluation; ``python -m tamp.experiments.grounded_eval --sequences 20`` runs it stand-alone.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from tamp.experiments.runner import add_pool_arguments, journal_path, run_jobs
from tamp.packing.policies import HEURISTICS
from tamp.packing.sequences import job_fields, job_sequence
from tamp.packing.spec import DEFAULT_PRESET, PRESETS, preset
from tamp.planning.mcts import DEFAULT_FALLBACK
from tamp.policy.search import parse_search
from tamp.sim.measure import distribution

GROUND_LENGTH = 40
_CELLS: dict[str, object] = {}


def configure_ground(p) -> None:
    """Options of the grounded evaluation (``--sequences``/``--length``/``--policy`` may already exist)."""
    have = {a for action in p._actions for a in action.option_strings}

    def add(flag, **kw):
        if flag not in have:
            p.add_argument(flag, **kw)

    add("--sequences", type=int, default=20, help="test sequences (the fixed test set, from the first)")
    add("--length", type=int, default=GROUND_LENGTH, help="items per sequence")
    add("--policy", default="auto", choices=["auto", "learned"] + sorted(HEURISTICS),
        help="auto = the preset's checkpoint if present, else its best policy by measurement (as tamp demo)")
    add("--max-nodes", type=int, default=100, help="MCTS node budget")
    add("--t-uti", type=float, default=0.8, help="target utilisation T_uti")
    add("--fallback", default=DEFAULT_FALLBACK, help="MCTS's fallback rollouts (tamp.planning.mcts.MCTSConfig.fallback; "
        "empty = off)")
    add("--grounding-budget", type=float, default=3.0, help="planning budget of one op (s)")
    add("--no-arm-sim", action="store_true", help="the arm follows each trajectory exactly (no tracking simulation)")
    add("--search", default=None, metavar="M,R,T", help="place arriving cartons with rollout search over the "
        "learned policy (tamp.policy.search)")
    add("--buffer-cells", type=int, default=None, help="the belief's buffer space in cells (default: the preset's)")
    add("--shrink-cells", type=int, default=None, help="the belief's shrunk-window offset in cells (default: the "
        "preset's)")
    if "--workers" not in have:
        add_pool_arguments(p)


def evaluate_sequence(job: dict) -> dict:
    """One grounded episode on test sequence ``job["index"]`` (a runner job)."""
    from tamp.motion.cell import load_cell

    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig
    from tamp.sim.run_folder import resolve_policy, stack_density

    if job["preset"] not in _CELLS:
        _CELLS[job["preset"]] = load_cell(job["preset"])
    cell = _CELLS[job["preset"]]
    items = job_sequence(job, cell.spec)
    policy, description = resolve_policy(job["policy"], job["preset"], job["seed"])
    config = EpisodeConfig(seed=job["seed"], srp_max_nodes=job["max_nodes"], t_uti=job["t_uti"],
                           grounding_budget_s=job["grounding_budget"], simulate=job.get("arm_sim", True),
                           record=False, srp_fallback=job.get("fallback", ""),
                           search=None if job.get("search") is None else tuple(job["search"]),
                           buffer_cells=job.get("buffer_cells"), shrink_cells=job.get("shrink_cells"))
    t0 = time.perf_counter()
    episode = CellEpisode(cell, policy, config)
    result = episode.run(items)
    summary = result.summary()
    L, W, _ = cell.spec.size_m
    summary["stack"] = stack_density(episode.world.boxes(), cell.X_WBin, (L, W))
    summary.update({"attempts": result.grounded_ops + result.grounding_failures, "grounded": result.grounded_ops,
                    "srp_calls": result.srp_calls, "srp_failures": result.srp_failures,
                    "failure_reasons": result.failure_reasons, "refusals": result.refusals, "policy": description,
                    "placement_errors_mm": [r.placement_error_mm for r in result.ops if r.kind != "unpack"],
                    "placement_errors_deg": [r.placement_error_deg for r in result.ops if r.kind != "unpack"],
                    "pick_errors_mm": [p["pose_error_mm"] for p in result.perception],
                    "pick_errors_deg": [p["pose_error_deg"] for p in result.perception],
                    "stop_reason": result.stop_reason, "wall_s": time.perf_counter() - t0})
    return summary


def summarize(rows: list[dict]) -> dict:
    attempts = sum(r["attempts"] for r in rows)
    packed = sum(r["items_packed"] for r in rows)
    robot = sum(r["robot_time_s"] for r in rows)
    return {
        "sequences": len(rows),
        "grounding_success": (sum(r["grounded"] for r in rows) / attempts) if attempts else None,
        "grounding_failures": int(sum(r["grounding_failures"] for r in rows)),
        "recoveries": int(sum(r["recoveries"] for r in rows)),
        "robot_time_per_item_s": robot / packed if packed else None,
        "cartons_per_robot_minute": 60.0 * packed / robot if robot else None,
        "robot_time_per_op_s": _per_op([r for r in rows if "robot_time_by_kind_s" in r]),
        "planning_time_per_item_s": sum(r["planning_time_s"] for r in rows) / packed if packed else None,
        "utilization_mean": float(np.mean([r["utilization"] for r in rows])),
        "items_packed_mean": float(np.mean([r["items_packed"] for r in rows])),
        "ops_mean": {k: float(np.mean([r["ops"][k] for r in rows])) for k in ("pack", "unpack", "repack")},
        "world_collisions": int(sum(r["world_collisions"] for r in rows)),
        "world_collapses": int(sum(r["world_collapses"] for r in rows)),
        "placement_error_mm": distribution(v for r in rows for v in r["placement_errors_mm"]),
        "placement_error_deg": distribution(v for r in rows for v in r["placement_errors_deg"]),
        "pick_pose_error_mm": distribution(v for r in rows for v in r["pick_errors_mm"]),
        "pick_pose_error_deg": distribution(v for r in rows for v in r["pick_errors_deg"]),
        "state_corrections": int(sum(r["state_corrections"] for r in rows)),
        "episode_wall_s": distribution(r["wall_s"] for r in rows),
        "release_drop_mm": distribution(r["release_drop_mm"]["max"] for r in rows if "release_drop_mm" in r),
        "robot_time_s": float(robot),
        "planning_time_s": float(sum(r["planning_time_s"] for r in rows)),
        "per_episode": [{"sequence": i, "items_packed": r["items_packed"],
                         "stack_density": r["stack"]["density"] if "stack" in r else None} for i, r in enumerate(rows)],
        "srp_calls": int(sum(r["srp_calls"] for r in rows)),
        "srp_failures": int(sum(r["srp_failures"] for r in rows)),
        "failure_reasons": _merge([r["failure_reasons"] for r in rows]),
    }


def _per_op(rows: list[dict]) -> dict:
    """Mean robot seconds of an op of each kind over the episodes' ops."""
    out = {}
    for kind in ("pack", "unpack", "repack"):
        n = sum(r["ops"][kind] for r in rows)
        out[kind] = sum(r["robot_time_by_kind_s"][kind] for r in rows) / n if n else None
    return out


def _merge(dicts: list[dict]) -> dict:
    out: dict[str, int] = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = out.get(k, 0) + int(v)
    return out


def run_grounded(args) -> dict:
    """The grounded evaluation over ``args.sequences`` test sequences (see the module docstring)."""
    if args.sequences < 1:
        raise ValueError(f"--sequences must be >= 1, got {args.sequences}")
    if getattr(args, "bin", None) is not None:
        raise ValueError("--ground needs a preset with a cell in robot_models/scenarios, not --bin")
    spec = preset(args.preset)
    n_file, extra, per_job = job_fields(spec, getattr(args, "items", None), False)
    policy = getattr(args, "policy", None) or "auto"
    if policy not in ("auto", "learned") and policy not in HEURISTICS:
        raise ValueError(f"--policy {policy!r}: the grounded evaluation takes auto, learned or a heuristic")
    base = {"preset": spec.name, "policy": policy, "length": args.length, "seed": args.seed,
            "max_nodes": args.max_nodes, "t_uti": args.t_uti, "fallback": args.fallback,
            "grounding_budget": getattr(args, "grounding_budget", 3.0),
            "arm_sim": not getattr(args, "no_arm_sim", False), "world": 1, **extra}
    search = parse_search(getattr(args, "search", None))
    if search is not None:  # older journals (no search) keep their configuration
        base["search"] = list(search)
    for name in ("buffer_cells", "shrink_cells"):
        v = getattr(args, name, None)
        if v is not None:
            if v < 0:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {v}")
            base[name] = v
    jobs = [dict(base, key=f"seq{i}", index=i, **(per_job[i] if per_job else {}))
            for i in range(n_file or args.sequences)]
    rows = run_jobs(evaluate_sequence, jobs, journal=journal_path(args.out, "srp_ground"), workers=args.workers,
                    backend=args.backend, desc="grounded srp eval", config=dict(base, spec=spec.to_dict()))
    result = summarize(rows)
    result["settings"] = base
    print(f"grounded SRP on {len(rows)} sequences: grounding success {result['grounding_success']:.3f}, "
          f"recoveries {result['recoveries']}, robot time per item {result['robot_time_per_item_s']:.2f} s, "
          f"planning per item {result['planning_time_per_item_s']:.2f} s ("
          f"{result['cartons_per_robot_minute'] or 0.0:.1f} cartons per robot-minute), utilisation {result['utilization_mean']:.3f}; "
          f"cartons packed {result['items_packed_mean']:.1f}; "
          f"world: collisions {result['world_collisions']}, collapses {result['world_collapses']}, placement error "
          f"p95 {result['placement_error_mm']['p95']:.1f} mm, state corrections {result['state_corrections']}")
    return result


def main(argv: list[str] | None = None) -> int:
    from tamp.cli import write_json

    p = argparse.ArgumentParser(prog="python -m tamp.experiments.grounded_eval", description=__doc__.splitlines()[0])
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=sorted(PRESETS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    configure_ground(p)
    args = p.parse_args(argv)
    write_json(run_grounded(args), args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
