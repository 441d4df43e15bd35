"""Grounded SRP evaluation: the cell's closed loop on the fixed test set with every operation
grounded by ``tamp.motion`` (no arm simulation, cameras or physics: the figures are about
planning), for ``tamp eval srp --ground``.

Per sequence (one runner job, journaled, so an interrupted run resumes): the cell episode
of ``tamp.sim.cell_episode`` with ``simulate=False``: items arrive in order, the policy's
picks are grounded (ungroundable picks are masked and the policy decides again), SRP plans
when nothing stable grounds, and a plan is executed only when all its ops ground. Reported:
grounding success (grounded ops / grounding attempts), recoveries, robot time per packed item
(the grounded trajectories' duration, lead-ins included), planning time, utilisation.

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
from tamp.packing.sequences import TEST_SEED, generate_sequence
from tamp.packing.spec import DEFAULT_PRESET, PRESETS, preset
from tamp.policy.search import parse_search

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
        help="auto = the shipped checkpoint in policies/ if present, else HM")
    add("--max-nodes", type=int, default=100, help="MCTS node budget")
    add("--t-uti", type=float, default=0.8, help="target utilisation T_uti")
    add("--grounding-budget", type=float, default=2.0, help="planning budget of one op (s)")
    add("--search", default=None, metavar="M,R,T", help="place arriving cartons with rollout search over the "
        "learned policy (tamp.policy.search)")
    if "--workers" not in have:
        add_pool_arguments(p)


def evaluate_sequence(job: dict) -> dict:
    """One grounded episode on test sequence ``job["index"]`` (a runner job)."""
    from tamp.motion.cell import load_cell

    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig
    from tamp.sim.run_folder import resolve_policy

    if job["preset"] not in _CELLS:
        _CELLS[job["preset"]] = load_cell(job["preset"])
    cell = _CELLS[job["preset"]]
    items = generate_sequence(cell.spec, job["length"], TEST_SEED + job["index"])
    policy, description = resolve_policy(job["policy"], job["preset"], job["seed"])
    config = EpisodeConfig(seed=job["seed"], srp_max_nodes=job["max_nodes"], t_uti=job["t_uti"],
                           grounding_budget_s=job["grounding_budget"], simulate=False, judge=False,
                           cameras=False, record=False,
                           search=None if job.get("search") is None else tuple(job["search"]))
    t0 = time.perf_counter()
    result = CellEpisode(cell, policy, config).run(items)
    summary = result.summary()
    summary.update({"attempts": result.grounded_ops + result.grounding_failures, "grounded": result.grounded_ops,
                    "srp_calls": result.srp_calls, "srp_failures": result.srp_failures,
                    "failure_reasons": result.failure_reasons, "policy": description,
                    "wall_s": time.perf_counter() - t0})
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
        "planning_time_per_item_s": sum(r["planning_time_s"] for r in rows) / packed if packed else None,
        "utilization_mean": float(np.mean([r["utilization"] for r in rows])),
        "items_packed_mean": float(np.mean([r["items_packed"] for r in rows])),
        "ops_mean": {k: float(np.mean([r["ops"][k] for r in rows])) for k in ("pack", "unpack", "repack")},
        "collisions": int(sum(r["collisions"] for r in rows)),
        "srp_calls": int(sum(r["srp_calls"] for r in rows)),
        "srp_failures": int(sum(r["srp_failures"] for r in rows)),
        "failure_reasons": _merge([r["failure_reasons"] for r in rows]),
    }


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
    spec = preset(args.preset)
    policy = getattr(args, "policy", "auto")
    if policy not in ("auto", "learned") and policy not in HEURISTICS:
        raise ValueError(f"--policy {policy!r}: the grounded evaluation takes auto, learned or a heuristic")
    base = {"preset": spec.name, "policy": policy, "length": args.length, "seed": args.seed,
            "max_nodes": args.max_nodes, "t_uti": args.t_uti,
            "grounding_budget": getattr(args, "grounding_budget", 2.0)}
    search = parse_search(getattr(args, "search", None))
    if search is not None:  # older journals (no search) keep their configuration
        base["search"] = list(search)
    jobs = [dict(base, key=f"seq{i}", index=i) for i in range(args.sequences)]
    rows = run_jobs(evaluate_sequence, jobs, journal=journal_path(args.out, "srp_ground"), workers=args.workers,
                    backend=args.backend, desc="grounded srp eval", config=base)
    result = summarize(rows)
    result["settings"] = base
    print(f"grounded SRP on {len(rows)} sequences: grounding success {result['grounding_success']:.3f}, "
          f"recoveries {result['recoveries']}, robot time per item {result['robot_time_per_item_s']:.2f} s, "
          f"planning per item {result['planning_time_per_item_s']:.2f} s, utilisation {result['utilization_mean']:.3f}")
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
