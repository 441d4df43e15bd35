"""``tamp bench motion``: ground symbolic operations from real packing episodes into verified,
timed trajectories.

Operations: a heuristic policy (``dbl``) packs generated item sequences; when 10%, 20%, ...,
90% of an episode's items are in the bin the bench takes four ops from that state: the
policy's placement of the next item from the conveyor (the episode's own next step), the same for an item waiting in a
staging slot, an unpack of a directly unpackable item to a free slot, and a repack of one to
another stable placement. Up to two other staging slots hold boxes (obstacles). Every op
starts from the home configuration, is grounded (``tamp.motion.ground``, which verifies
every timed segment at 5 mm of real point motion, or further where the clearance certifies the
motion, and reports the carried carton's tilt), and every trajectory found is verified again,
independently: zero padding, a check wherever the lever-arm bound (2-4 times the real motion)
has grown by 5 mm, limits within 1.02x. ``check_spacing_mm`` is the largest motion between two
consecutive checks that no clearance certifies; ``certified_skip`` the largest that one does.
Each episode is one resumable job (``--out`` keeps a journal beside it).
"""
from __future__ import annotations

import math

import numpy as np

from tamp.experiments.runner import add_pool_arguments, journal_path, run_jobs
from tamp.packing.ems import candidates, stable_mask
from tamp.packing.policies import heuristic
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import BinSpec, Item, preset
from tamp.packing.state import BinState, Placement
from tamp.planning.operations import Pack, Repack, Unpack

FILL_LEVELS = tuple(k / 10 for k in range(1, 10))
OPS_PER_LEVEL = 4
SEQUENCE_LENGTH = 120
REASONS = ("unreachable", "in_collision", "timing_failed", "budget_exceeded")


def configure(p):
    p.add_argument("--ops", type=int, default=300, help="number of operations to ground")
    p.add_argument("--budget", type=float, default=2.0, help="planning-time budget per op (s)")
    p.add_argument("--planner", default="rrtconnect", choices=["rrtconnect", "rrt", "rrtstar"],
                   help="OMPL planner for transits that need one")
    add_pool_arguments(p)


def _placement(state: BinState, item: Item, policy, exclude=None) -> Placement | None:
    cands = candidates(state, item)
    mask = stable_mask(state, item, cands)
    if exclude is not None:
        mask &= ~((cands.x == exclude.x) & (cands.y == exclude.y) & (cands.rotated == exclude.rotated))
    if not mask.any():
        return None
    a = policy.select(state, item, cands, mask)
    x, y, rot = int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a])
    _, z = state.validate(item, [x], [y], [rot])
    return Placement(item.id, x, y, int(z[0]), rot)


def episode_ops(spec: BinSpec, seed: int) -> list[tuple]:
    """``[(kind, op, state, staging {slot: Item}, fill)]`` from one packing episode (deterministic).

    The episode runs to its end first; ``fill`` is the fraction of the episode's items
    already packed when the ops are taken (0.1 = nearly empty, 0.9 = nearly full bin).
    """
    rng = np.random.default_rng(seed)
    policy = heuristic("dbl", seed)
    items = generate_sequence(spec, SEQUENCE_LENGTH, seed)
    extra = iter(generate_sequence(spec, 64, seed + 7919, first_id=10_000))
    state = BinState(spec)
    placements = []
    for item in items:
        p = _placement(state, item, policy)
        if p is None:
            break
        state.place(item, p.x, p.y, p.rotated, check=False)
        placements.append(p)
    n_packed = len(placements)
    ops, state, done = [], BinState(spec), 0
    for fill in FILL_LEVELS:
        k = min(max(1, round(fill * n_packed)), n_packed - 1)
        for item, p in zip(items[done:k], placements[done:k]):
            state.place(item, p.x, p.y, p.rotated, check=False)
        done = max(done, k)
        ops += _ops_at(spec, state, items[done], placements[done], next(extra), policy, rng, fill)
    return ops


def _ops_at(spec, state, item, placement, staged_item, policy, rng, fill):
    slots = list(range(spec.staging_capacity))
    rng.shuffle(slots)
    others = {s: next_item for s, next_item in zip(slots[2:2 + int(rng.integers(0, 3))],
                                                    generate_sequence(spec, 2, int(rng.integers(1 << 30)), 20_000))}
    out = [("pack", Pack(item, placement, "conveyor"), state.copy(), dict(others), fill)]
    p = _placement(state, staged_item, policy)
    if p is not None:
        out.append(("pack_staging", Pack(staged_item, p, "staging"), state.copy(),
                    {**others, slots[0]: staged_item}, fill))
    movable = state.unpackable()
    if movable:
        victim = state.items[int(rng.choice(movable))]
        out.append(("unpack", Unpack(victim.item, slots[1]), state.copy(), dict(others), fill))
        after = state.copy()
        after.remove(victim.item.id)
        p = _placement(after, victim.item, policy, exclude=victim.placement)
        if p is not None:
            out.append(("repack", Repack(victim.item, p), state.copy(), dict(others), fill))
    return out


_CACHE: dict = {}


def _ground_episode(job: dict) -> dict:
    from tamp.motion.cell import load_cell
    from tamp.motion.collision import CellCollisionChecker
    from tamp.motion.ground import GroundingConfig, World, ground
    from tamp.motion.verify import verify_segment

    key = job["preset"]
    if key not in _CACHE:
        cell = load_cell(job["preset"])
        _CACHE[key] = (cell, CellCollisionChecker(cell))
    cell, collision = _CACHE[key]
    cfg = GroundingConfig(budget_s=job["budget"], planner=job["planner"], seed=job["seed"])
    rows = []
    for kind, op, state, staging, fill in episode_ops(cell.spec, job["seed"])[:job["n_ops"]]:
        res = ground(op, World(cell, state, staging=staging, collision=collision), cfg)
        row = {"kind": kind, "item": op.item.id, "fill": fill, "utilization": round(state.utilization, 4), "ok": res.ok, "reason": res.reason,
               "detail": res.detail, "plan_time_s": res.plan_time_s, "plan_cpu_s": res.plan_cpu_s, "times": res.times,
               "duration_s": res.duration_s, "lead_in_s": res.lead_in_s, "methods": res.path_methods,
               "max_tilt_deg": res.max_tilt_deg, "check_spacing_mm": res.check_spacing_mm,
               "dense_checks": res.configs_checked}
        if res.ok:
            row["certified_skip_mm"] = res.certified_skip_mm  # what ground()'s checks certified by clearance
            row["clearance_queries"] = res.clearance_queries
            verdicts = [verify_segment(s.timed, s.scene, collision, cell.limits, step_m=0.005, tolerance=1.02)
                        for s in res.segments]
            row["verified"] = all(v.ok for v in verdicts)
            row["verify_reason"] = "; ".join(v.reason for v in verdicts if not v.ok)
            row["max_speed_ratio"] = max(v.max_speed_ratio for v in verdicts)
            row["max_accel_ratio"] = max(v.max_accel_ratio for v in verdicts)
            row["configs_checked"] = sum(v.checked for v in verdicts)
        rows.append(row)
    return {"rows": rows}


def _median(xs) -> float | None:
    return round(float(np.median(xs)), 4) if len(xs) else None


def _spread(xs) -> dict | None:
    return {"median": _median(xs), "p95": round(float(np.percentile(xs, 95)), 4),
            "max": round(float(np.max(xs)), 4)} if len(xs) else None


def summarize(rows: list[dict], spec_name: str, config: dict) -> dict:
    ok = [r for r in rows if r["ok"]]
    failures = {reason: sum(1 for r in rows if r["reason"] == reason) for reason in REASONS}
    reachable = len(rows) - failures["unreachable"]
    plan = np.array([r["plan_time_s"] for r in rows]) if rows else np.zeros(0)
    methods: dict = {}
    for r in ok:
        for leg, how in r["methods"].items():
            methods[f"{leg}:{how}"] = methods.get(f"{leg}:{how}", 0) + 1
    by_kind = {}
    for kind in ("pack", "pack_staging", "unpack", "repack"):
        ks = [r for r in rows if r["kind"] == kind]
        by_kind[kind] = {"ops": len(ks), "succeeded": sum(r["ok"] for r in ks),
                         "duration_median_s": _median([r["duration_s"] for r in ks if r["ok"]]),
                         "plan_time_median_s": _median([r["plan_time_s"] for r in ks])}
    return {
        "preset": spec_name, "ops": len(rows), "reachable": reachable, "succeeded": len(ok),
        "success_rate": round(len(ok) / reachable, 4) if reachable else None,
        "unreachable": failures["unreachable"], "failures": failures,
        "plan_time_s": {"median": _median(plan), "p95": round(float(np.percentile(plan, 95)), 4) if len(plan) else None,
                        "mean": round(float(plan.mean()), 4) if len(plan) else None,
                        "cpu_median": _median([r["plan_cpu_s"] for r in rows]),
                        "cpu_p95": round(float(np.percentile([r["plan_cpu_s"] for r in rows], 95)), 4) if rows else None,
                        **{part: _median([r["times"].get(part, 0.0) for r in rows])
                           for part in ("ik", "path", "timing", "scene", "check")}},
        "duration_s": {"pack_median": by_kind["pack"]["duration_median_s"],
                       "pack_staging_median": by_kind["pack_staging"]["duration_median_s"],
                       "unpack_median": by_kind["unpack"]["duration_median_s"],
                       "repack_median": by_kind["repack"]["duration_median_s"],
                       "lead_in_median": _median([r["lead_in_s"] for r in ok])},
        "tilt_deg": _spread([r["max_tilt_deg"] for r in ok]),
        "check_spacing_mm": {"max": round(max((r["check_spacing_mm"] for r in ok), default=0.0), 3),
                             "median": _median([r["check_spacing_mm"] for r in ok]),
                             "dense_checks_median": _median([r["dense_checks"] for r in ok]),
                             "certified_skip_max": round(max((r.get("certified_skip_mm", 0.0) for r in ok),
                                                             default=0.0), 3),
                             "certified_skip_median": _median([r.get("certified_skip_mm", 0.0) for r in ok]),
                             "clearance_queries_median": _median([r.get("clearance_queries", 0) for r in ok])},
        "verified_failures": sum(1 for r in ok if not r["verified"]),
        "verification": {"step_m": 0.005, "bound": "lever arm", "padding_m": 0.0, "limit_tolerance": 1.02,
                         "max_speed_ratio": round(max((r["max_speed_ratio"] for r in ok), default=0.0), 4),
                         "max_accel_ratio": round(max((r["max_accel_ratio"] for r in ok), default=0.0), 4),
                         "configs_checked": int(sum(r["configs_checked"] for r in ok))},
        "state_utilization": {"min": round(min(r["utilization"] for r in rows), 3),
                              "median": _median([r["utilization"] for r in rows]),
                              "max": round(max(r["utilization"] for r in rows), 3)} if rows else None,
        "path_methods": methods, "by_kind": by_kind,
        "failure_examples": [{k: r[k] for k in ("kind", "item", "fill", "reason", "detail")}
                             for r in rows if not r["ok"]][:10],
        "verify_failure_examples": [r["verify_reason"] for r in ok if not r["verified"]][:10],
        "config": config,
    }


def run(args) -> dict:
    if args.ops <= 0:
        raise ValueError(f"--ops must be positive, got {args.ops}")
    if not (isinstance(args.budget, float) and math.isfinite(args.budget) and args.budget > 0):
        raise ValueError(f"--budget must be a positive number of seconds, got {args.budget}")
    spec = preset(args.preset)
    jobs, total, e = [], 0, 0
    while total < args.ops:
        seed = args.seed * 100_000 + e
        n = min(len(episode_ops(spec, seed)), args.ops - total)
        if n:
            jobs.append({"key": f"episode-{seed}", "preset": spec.name, "seed": seed, "n_ops": n,
                         "budget": args.budget, "planner": args.planner})
            total += n
        e += 1
        if e > 10 * args.ops:
            raise ValueError(f"preset {spec.name!r} yields no operations")
    config = {"preset": spec.name, "ops": args.ops, "seed": args.seed, "budget_s": args.budget,
              "planner": args.planner}
    results = run_jobs(_ground_episode, jobs, journal=journal_path(args.out, "motion"), workers=args.workers,
                       backend=args.backend, desc="episodes", config=dict(config, spec=spec.to_dict()))
    rows = [r for res in results for r in res["rows"]]
    out = summarize(rows, spec.name, config)
    pt, d = out["plan_time_s"], out["duration_s"]
    print(f"{spec.name}: {out['succeeded']}/{out['reachable']} reachable ops grounded "
          f"(success {out['success_rate']}), unreachable {out['unreachable']}, failures {out['failures']}, "
          f"plan time median {pt['median']} s p95 {pt['p95']} s (CPU median {pt['cpu_median']} s), "
          f"pack duration median {d['pack_median']} s, tilt_deg {out['tilt_deg']}, "
          f"check_spacing_mm.max {out['check_spacing_mm']['max']}, verified failures at 5 mm {out['verified_failures']}")
    return out
