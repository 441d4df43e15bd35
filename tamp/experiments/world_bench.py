"""``tamp bench world``: the physical world (``tamp.sim.world``) measured.

Three parts, each on the rs64 cell:
* ``models``: each contact model settles a full stack (every carton free, ``--model-seconds``
  simulated) from its planned poses: drift, rotation and sink of the cartons, and whether a
  carton released with its CoG beyond (or inside) its support's edge falls (stands);
* ``episode``: each stack built op by op as the cell does (the carton arrives on the belt, is
  picked and released ``release_height_m`` above its planned pose); wall and simulated time
  per settle, the free cartons, creep (every carton's final pose against its pose after its
  own settle), the final pose against the plan, collapses; and at every op the same release
  settled with every carton free, to measure the disturbed-subset settle against it;
* ``cases``: the known cases: a carton over an edge at several offsets, a heavy carton a
  millimetre either side of a light column's edge, a loaded lever, a far overhang.

The stacks are bin-state JSON files, e.g. ``tamp pack --policy hm --seed 1 --length 80
--state-out runs/world/stack_hm1.json``.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

PARTS = ("models", "episode", "cases")


def configure(p):
    p.add_argument("--states", type=Path, nargs="+", required=True, help="bin-state JSON files (full stacks)")
    p.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated, of {','.join(PARTS)}")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="a WorldConfig field for the episode and cases parts (repeatable)")
    p.add_argument("--model-seconds", type=float, default=1.0, help="simulated seconds of the models part")
    p.add_argument("--no-reference", action="store_true", help="episode part without the all-free reference")


def _config(overrides: list[str]):
    from tamp.sim.world import WorldConfig

    fields = {f.name: f.type for f in dataclasses.fields(WorldConfig)}
    kw = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in fields:
            raise ValueError(f"--set {item!r}: WorldConfig has no field {name!r}")
        kw[name] = value if fields[name] == "str" else (int(value) if fields[name] == "int" else float(value))
    return WorldConfig(**kw)


def _lifted(X, dz: float):
    from pydrake.math import RigidTransform

    return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, dz])


def _stats(values) -> dict:
    v = np.asarray(values, float)
    return {"median": round(float(np.median(v)), 4), "p95": round(float(np.percentile(v, 95)), 4),
            "max": round(float(v.max()), 4)}


def model_comparison(cell, stack, seconds: float) -> list[dict]:
    """Every carton of ``stack`` free for ``seconds`` from its planned pose, per contact model."""
    from tamp.sim.world import PhysicalWorld, WorldConfig, pose_change

    models = [("support_points", {}), ("hydroelastic", {"solver": "sap", "time_step_s": 0.002}),
              ("point", {})]
    rows = []
    for contact, kw in models:
        config = WorldConfig(contact=contact, subset="all", min_settle_s=seconds, max_settle_s=seconds, **kw)
        world = PhysicalWorld(cell, config)
        for carton, X in stack:
            world.add(carton, X)
        r = world.settle()
        drift = [pose_change(X, world.pose(c.id)) for c, X in stack]
        sink = [1e3 * (X.translation()[2] - world.pose(c.id).translation()[2]) for c, X in stack]
        edge = {f"{d:+g}": bool(_edge_case(cell, config, d)) for d in (-10.0, -5.0, 5.0)}
        rows.append({"contact": contact, "solver": config.solver, "time_step_s": config.time_step_s,
                     "boxes": len(stack), "sim_s": r.sim_s, "wall_s": round(r.wall_s, 3),
                     "max_drift_mm": round(1e3 * max(d for d, _ in drift), 3),
                     "max_rotation_deg": round(max(a for _, a in drift), 3), "max_sink_mm": round(max(sink), 3),
                     "edge_case_falls": edge})
        print(f"  {contact:15s} {config.solver} {1e3 * config.time_step_s:.0f} ms: "
              f"drift {rows[-1]['max_drift_mm']:.2f} mm "
              f"{rows[-1]['max_rotation_deg']:.2f} deg, sink {rows[-1]['max_sink_mm']:.2f} mm, "
              f"wall {r.wall_s:.1f} s; CoG past the edge by -10/-5/+5 mm falls: {edge}", flush=True)
    return rows


def _edge_case(cell, config, offset_mm: float) -> set[int]:
    """A 300 x 300 x 120 mm carton released with its centre ``offset_mm`` beyond the edge of an equal
    carton below it (negative: inside); the collapsed cartons."""
    from pydrake.math import RigidTransform

    from tamp.sim.world import Carton, PhysicalWorld

    size = np.array([0.3, 0.3, 0.12])
    world = PhysicalWorld(cell, dataclasses.replace(config, min_settle_s=0.1, max_settle_s=1.0))
    world.add(Carton(0, size, 5.0), cell.X_WBin @ RigidTransform([0.15, 0.3, 0.06]))
    _deliver(world, cell, Carton(1, size, 5.0),
             cell.X_WBin @ RigidTransform([0.3 + offset_mm / 1e3, 0.3, 0.18]), world.config.release_height_m)
    return world.collapsed()


def _deliver(world, cell, carton, X_WC, lift: float):
    from pydrake.math import RigidTransform

    world.add(carton, cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, carton.size_m[2] / 2]))
    world.pick(carton.id)
    return world.release(carton.id, _lifted(X_WC, lift))


def episode(cell, stack, config, reference: bool) -> dict:
    """Build ``stack`` op by op (see module docstring)."""
    from pydrake.math import RigidTransform

    from tamp.sim.world import PhysicalWorld, pose_change

    world = PhysicalWorld(cell, config)
    all_free = dataclasses.replace(config, subset="all")
    settles, agreement, settled = [], [], {}
    for carton, X in stack:
        world.add(carton, cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, carton.size_m[2] / 2]))
        world.pick(carton.id)
        twin = world.copy(all_free) if reference else None
        r = world.release(carton.id, _lifted(X, config.release_height_m))
        settled[carton.id] = r.X_WC_released
        row = {"id": carton.id, "free": len(r.free_ids), "sim_s": r.sim_s, "wall_s": round(r.wall_s, 4),
               "cpu_s": round(r.cpu_s, 4),
               "at_rest": r.at_rest, "others_max_mm": round(r.max_displacement_mm, 4),
               "placement_mm": round(1e3 * pose_change(X, r.X_WC_released)[0], 3)}
        if twin is not None:
            r_all = twin.release(carton.id, _lifted(X, config.release_height_m))
            gap = max(pose_change(twin.pose(i), world.pose(i))[0] for i in world.poses())
            row.update(all_free_wall_s=round(r_all.wall_s, 4), all_free_gap_mm=round(1e3 * gap, 4))
            agreement.append(1e3 * gap)
        settles.append(row)
        print(f"    op {len(settles):2d} carton {carton.id:3d}: {row['free']:2d} free, sim {r.sim_s:.2f} s, "
              f"wall {r.wall_s:.2f} s (cpu {r.cpu_s:.2f}), rest {r.at_rest}"
              + (f", all-free {r_all.wall_s:.2f} s, gap {row['all_free_gap_mm']:.3f} mm" if twin else ""), flush=True)
    creep = [pose_change(settled[c.id], world.pose(c.id)) for c, _ in stack]
    vs_plan = [pose_change(X, world.pose(c.id)) for c, X in stack]
    out = {"boxes": len(stack), "wall_s": _stats([s["wall_s"] for s in settles]),
           "cpu_s": _stats([s["cpu_s"] for s in settles]),
           "sim_s": _stats([s["sim_s"] for s in settles]), "free": _stats([s["free"] for s in settles]),
           "all_at_rest": all(s["at_rest"] for s in settles),
           "creep_max_mm": round(1e3 * max(d for d, _ in creep), 4),
           "creep_max_deg": round(max(a for _, a in creep), 4),
           "final_vs_plan_max_mm": round(1e3 * max(d for d, _ in vs_plan), 3),
           "final_vs_plan_max_deg": round(max(a for _, a in vs_plan), 3),
           "collapsed": sorted(world.collapsed()), "settles": settles}
    if agreement:
        out["all_free_gap_mm"] = _stats(agreement)
        out["all_free_wall_s"] = _stats([s["all_free_wall_s"] for s in settles])
    return out


def known_cases(cell, config) -> list[dict]:
    """The known cases (see module docstring), each with the collapse it should (not) show."""
    from pydrake.math import RigidTransform

    from tamp.sim.world import Carton, PhysicalWorld

    def at(x, y, z, size):
        return cell.X_WBin @ RigidTransform(np.array([x, y, z]) + np.asarray(size) / 2)

    rows = []
    for d in (5.0, 2.0, 1.0, -1.0, -2.0, -5.0):
        # within ~1 mm of the edge the drop's impact decides: reported, not expected
        rows.append({"case": f"carton centre {d:+g} mm past its support's edge",
                     "collapsed": bool(_edge_case(cell, config, d)), "expected": True if d > 0 else (
                         False if d <= -2 else None)})
    for d, drop in ((1.0, None), (-3.0, None), (-1.0, None), (-1.0, 0.0)):
        # a heavy 240 mm carton half over a light two-carton column (edge at x = 0.32 m); the
        # drop's impact acts at the middle of the support, not at the CoG
        lift = config.release_height_m if drop is None else drop
        world = PhysicalWorld(cell, config)
        world.add(Carton(0, [0.12, 0.12, 0.24], 1.0), at(0.2, 0.2, 0.0, [0.12, 0.12, 0.24]))
        world.add(Carton(1, [0.12, 0.12, 0.12], 1.0), at(0.2, 0.2, 0.24, [0.12, 0.12, 0.12]))
        size = np.array([0.24, 0.12, 0.18])
        _deliver(world, cell, Carton(2, size, 500.0 * size.prod(), [d / 1e3, 0.0, 0.0]),
                 at(0.2, 0.2, 0.36, size), lift)
        rows.append({"case": f"heavy carton, CoG {d:+g} mm past a light column's edge, released {1e3 * lift:g} mm up",
                     "collapsed": bool(world.collapsed()),
                     "expected": True if d > 0 else (False if d <= -3 else None)})
    world = PhysicalWorld(cell, config)
    world.add(Carton(0, [0.12, 0.12, 0.12], 1.0), at(0.2, 0.2, 0.0, [0.12, 0.12, 0.12]))
    _deliver(world, cell, Carton(1, [0.3, 0.12, 0.12], 1.0), at(0.11, 0.2, 0.12, [0.3, 0.12, 0.12]),
             config.release_height_m)
    lever_stands = not world.collapsed()
    _deliver(world, cell, Carton(2, [0.12, 0.12, 0.3], 10.0), at(0.29, 0.2, 0.24, [0.12, 0.12, 0.3]),
             config.release_height_m)
    rows.append({"case": "lever (CoG over its support) loaded on its free end",
                 "collapsed": lever_stands and {1, 2} <= world.collapsed(), "expected": True})
    world = PhysicalWorld(cell, config)
    world.add(Carton(0, [0.12, 0.12, 0.12], 2.0), at(0.2, 0.2, 0.0, [0.12, 0.12, 0.12]))
    _deliver(world, cell, Carton(1, [0.3, 0.12, 0.12], 2.0), at(0.23, 0.2, 0.12, [0.3, 0.12, 0.12]),
             config.release_height_m)
    rows.append({"case": "300 mm carton on a 120 mm one, centre 90 mm past the edge",
                 "collapsed": bool(world.collapsed()), "expected": True})
    for row in rows:
        print(f"  {row['case']}: collapsed {row['collapsed']} (expected {row['expected']})", flush=True)
    return rows


def run(args) -> dict:
    from tamp.motion.cell import load_cell
    from tamp.sim.world import cartons_from_state

    parts = [p for p in args.parts.split(",") if p]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise ValueError(f"--parts: unknown part(s) {bad}; use {','.join(PARTS)}")
    for path in args.states:
        if not path.is_file():
            raise ValueError(f"--states: no such file {path}")
    config = _config(args.overrides)
    cell = load_cell(args.preset)
    stacks = {str(p): cartons_from_state(cell, p.read_text(), np.random.default_rng(args.seed)) for p in args.states}
    out = {"preset": args.preset, "seed": args.seed, "config": dataclasses.asdict(config)}
    t0 = time.perf_counter()
    if "models" in parts:
        name, stack = next(iter(stacks.items()))
        print(f"contact models on {name} ({len(stack)} cartons, all free, {args.model_seconds} s):")
        out["models"] = {"state": name, "rows": model_comparison(cell, stack, args.model_seconds)}
    if "episode" in parts:
        out["episodes"] = {}
        for name, stack in stacks.items():
            print(f"episode {name} ({len(stack)} cartons):")
            ep = episode(cell, stack, config, not args.no_reference)
            out["episodes"][name] = ep
            print(f"  wall per settle median {ep['wall_s']['median']:.3f} s p95 {ep['wall_s']['p95']:.3f} s "
                  f"(cpu {ep['cpu_s']['median']:.3f} / {ep['cpu_s']['p95']:.3f} s); "
                  f"creep {ep['creep_max_mm']:.3f} mm {ep['creep_max_deg']:.3f} deg; collapsed {ep['collapsed']}"
                  + (f"; all-free gap max {ep['all_free_gap_mm']['max']:.3f} mm" if "all_free_gap_mm" in ep else ""))
        walls = [s["wall_s"] for ep in out["episodes"].values() for s in ep["settles"]]
        out["wall_per_settle_s"] = _stats(walls)
        out["cpu_per_settle_s"] = _stats([s["cpu_s"] for ep in out["episodes"].values() for s in ep["settles"]])
    if "cases" in parts:
        print("known cases:")
        out["cases"] = known_cases(cell, config)
        out["cases_as_expected"] = all(r["collapsed"] == r["expected"]
                                       for r in out["cases"] if r["expected"] is not None)
    out["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return out
