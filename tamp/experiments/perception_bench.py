"""``tamp bench perception``: the cameras' estimates against the world they render.

Both parts render the cell's layout (``tamp.sim.cell_perception.cell_scene``: the scenario's
ceiling camera and a conveyor camera over its pick point) with the default depth noise.

(a) **Arriving cartons**: every item type of the preset (each rs64 footprint, l < w
    included), ``--poses`` times each, on the belt at a random yaw (uniform within
    ``--yaw-deg``) and offset (uniform within ``--offset-mm`` per axis); reported: the error of
    the estimated centre (x-y, mm) and yaw (deg, modulo the box's symmetry), median / p95 /
    max, and the share whose believed dims at the estimated pose are the true box (``exact``).
(b) **Settled stacks**: ``--bins`` sequences packed by ``--policy`` (as ``tamp pack``), built
    carton by carton in the physical world (``tamp.sim.world.PhysicalWorld``, hidden masses
    and CoGs as ``cartons_from_state`` draws them, each ``--clearance-mm`` shorter in l and w
    than its cells as in the cell): each carton is released at its planned
    pose plus a placement error (centre offset Gaussian with ``--place-mm`` per axis, yaw
    Gaussian with ``--place-deg``) and the world's release height, and settles in physics
    (pushed by the neighbours it was let go against). After every placement the ceiling
    camera renders the world's true poses; reported: the perceived heightmap against the
    belief (share of cells within one cell; single frame and fused by a
    ``HeightmapTracker``), each believed carton's observation against its true pose (x-y
    error of the cartons seen on both axes, yaw error of those seen, median / p95, mm and
    deg), the share of cartons seen, the CPU time of a heightmap frame (scene update, render,
    conversion) and of the carton observations, and ``reregister``'s decisions against the
    truth: a carton truly off by more than the tolerance (half a cell in x or y, or 1 deg)
    should be re-registered (``recall``), one within it should not (``false_rate``; also
    among those clearly within it, off by less than ``CLEAR_SHARE`` of the tolerance, and
    ``recall`` among those clearly off, by more than its inverse, since the ones near the
    tolerance flip with the estimate's error; ``cells_changed``: the records that moved a
    carton's cells). Counts are per carton and frame, over the cartons seen.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from tamp.packing.episode import pack_sequence
from tamp.packing.policies import HEURISTICS, heuristic
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import preset
from tamp.packing.state import BinState

CLEAR_SHARE = 0.6   # a carton off by less than this share of the tolerance is clearly within it


def configure(p):
    p.add_argument("--poses", type=int, default=4, help="(a) belt poses per item type")
    p.add_argument("--yaw-deg", type=float, default=10.0, help="(a) arrival yaw spread: uniform within +-this")
    p.add_argument("--offset-mm", type=float, default=20.0, help="(a) arrival offset spread per axis: +-this")
    p.add_argument("--bins", type=int, default=4, help="(b) packed bins")
    p.add_argument("--length", type=int, default=80, help="(b) items per sequence")
    p.add_argument("--policy", default="dbl", choices=sorted(HEURISTICS), help="(b) packing heuristic")
    p.add_argument("--place-mm", type=float, default=2.5, help="(b) placement offset sigma per axis (mm)")
    p.add_argument("--place-deg", type=float, default=0.7, help="(b) placement yaw sigma (deg)")
    p.add_argument("--clearance-mm", type=float, default=2.0,
                   help="(b) cartons are this much shorter in l and w than their cells (the cell's default)")


def run(args) -> dict:
    from tamp.motion.cell import load_cell
    from tamp.perception.noise import DepthNoise
    from tamp.sim.cell_perception import cell_scene

    for name in ("poses", "bins", "length"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
    for name in ("yaw_deg", "offset_mm", "place_mm", "place_deg", "clearance_mm"):
        if not (np.isfinite(getattr(args, name)) and getattr(args, name) >= 0):
            raise ValueError(f"--{name.replace('_', '-')} must be >= 0, got {getattr(args, name)}")
    spec = preset(args.preset)
    cell = load_cell(spec.name)
    scene = cell_scene(cell)
    noise = DepthNoise()
    rng = np.random.default_rng(args.seed)
    out = {"preset": spec.name, "noise": {"sigma_at_1m_m": noise.sigma_at_1m_m, "dropout": noise.dropout,
                                          "quantization_m": noise.quantization_m}}
    out["arriving"] = _arriving(scene, spec, noise, rng, args)
    out["stacks"] = _stacks(cell, scene, spec, noise, rng, args)
    a, s = out["arriving"], out["stacks"]
    print(f"{spec.name}: arriving cartons {a['pose_error_mm']['p95']} mm / {a['yaw_error_deg']['p95']} deg p95, "
          f"exact {a['exact_rate']}; stacks: carton pose {s['pose_error_mm']['p95']} mm / "
          f"{s['yaw_error_deg']['p95']} deg p95, seen {s['seen_fraction']}, heightmap within one cell "
          f"{s['heightmap_within_one_cell']}")
    return out


def _stats(values) -> dict:
    v = np.asarray(values, float)
    if v.size == 0:
        return {"median": None, "p95": None, "max": None, "n": 0}
    return {"median": round(float(np.median(v)), 3), "p95": round(float(np.percentile(v, 95)), 3),
            "max": round(float(v.max()), 3), "n": int(v.size)}


def _arriving(scene, spec, noise, rng, args) -> dict:
    from tamp.perception.carton import pose_error

    err_mm, err_deg, exact, narrow, ms = [], [], [], [], []
    for dims in spec.types():
        size = np.asarray(dims, float) * spec.cell_m
        for _ in range(args.poses):
            X_true = scene.carton_on_belt(size, np.radians(rng.uniform(-args.yaw_deg, args.yaw_deg)),
                                          rng.uniform(-args.offset_mm, args.offset_mm, 2) * 1e-3)
            scene.set_carton(size, X_true)
            depth = noise.apply(scene.render_conveyor(), rng)
            t0 = time.process_time()
            est = scene.estimate_carton(depth)
            ms.append(1e3 * (time.process_time() - t0))
            e_mm, e_deg, ok = pose_error(est.dims_cells, scene.X_WP @ est.X_PC, size, X_true, spec.cell_m)
            err_mm.append(e_mm)
            err_deg.append(e_deg)
            exact.append(ok)
            narrow.append(dims[0] < dims[1])
    exact, narrow = np.array(exact), np.array(narrow)
    return {"cartons": int(exact.size), "l_lt_w": int(narrow.sum()), "pose_error_mm": _stats(err_mm),
            "yaw_error_deg": _stats(err_deg), "exact_rate": round(float(exact.mean()), 5),
            "exact_rate_l_lt_w": round(float(exact[narrow].mean()), 5) if narrow.any() else None,
            "estimate_cpu_ms_median": round(float(np.median(ms)), 2),
            "yaw_deg": args.yaw_deg, "offset_mm": args.offset_mm, "poses_per_type": args.poses}


def _release_pose(X_WC, rng, args, lift_m: float):
    """Where the cell lets a carton go: its planned pose shifted, turned and lifted."""
    from pydrake.math import RigidTransform, RotationMatrix

    R = X_WC.rotation() @ RotationMatrix.MakeZRotation(np.radians(rng.normal(0, args.place_deg)))
    return RigidTransform(R, X_WC.translation() + np.r_[rng.normal(0, args.place_mm * 1e-3, 2), lift_m])


def _stacks(cell, scene, spec, noise, rng, args) -> dict:
    from pydrake.math import RigidTransform

    from tamp.perception.state_estimation import reregister, symbolic_poses
    from tamp.sim.world import PhysicalWorld, cartons_from_state

    X_WB, clearance = scene.X_WB, args.clearance_mm * 1e-3
    tol_m, tol_deg = 0.5 * spec.cell_m, 1.0
    within = {"single": [0, 0], "fused": [0, 0]}
    err_mm, err_deg, seen, total, ms, frame_ms = [], [], 0, 0, [], []
    should, caught, fine, false, clear, clear_false, far, far_caught = 0, 0, 0, 0, 0, 0, 0, 0
    sum_records, moved_cells, clear_false_cells = 0, 0, 0
    frames, collapsed = 0, 0
    for b in range(args.bins):
        items = generate_sequence(spec, args.length, args.seed + b)
        final = pack_sequence(spec, items, heuristic(args.policy, args.seed + b)).state
        state, tracker = BinState(spec), scene.tracker()
        physical = PhysicalWorld(cell)
        lift = physical.config.release_height_m
        for (nominal, X_planned), rec in zip(cartons_from_state(cell, final, rng), final.items.values()):
            carton = replace(nominal, size_m=nominal.size_m - [clearance, clearance, 0.0])
            state.place(rec.item, rec.placement.x, rec.placement.y, rec.placement.rotated, check=False)
            believed = symbolic_poses(state)
            physical.add(carton, cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, carton.size_m[2] / 2]))
            physical.pick(carton.id)
            physical.release(carton.id, _release_pose(X_planned, rng, args, lift))
            world = physical.boxes()
            t0 = time.process_time()
            clean = scene.render_bin(world)
            t_render = time.process_time() - t0
            depth = noise.apply(clean, rng)
            t0 = time.process_time()
            single, observed = scene.observe(depth)
            frame_ms.append(1e3 * (t_render + time.process_time() - t0))
            t0 = time.process_time()
            obs = scene.observe_cartons(depth, state, clearance_m=clearance)
            ms.append(1e3 * (time.process_time() - t0))
            fused = tracker.update(single, observed)
            for key, hm in (("single", single), ("fused", fused)):
                within[key][0] += int(np.sum(np.abs(hm - state.heightmap) <= 1))
                within[key][1] += hm.size
            frames += 1
            records = reregister(state, obs, tol_m=tol_m, tol_deg=tol_deg).records
            corrected = {r["item"] for r in records}
            moved = {r["item"] for r in records if r["cells_changed"]}
            moved_cells += sum(r["cells_changed"] for r in records)
            sum_records += len(records)
            for i, o in obs.items():
                X_true_B = X_WB.inverse() @ world[i][1]
                R_b = believed[i].rotation().matrix()
                off = R_b.T @ (X_true_B.translation() - believed[i].translation())
                R_rel = R_b.T @ X_true_B.rotation().matrix()
                yaw_true = np.degrees(np.arctan2(R_rel[1, 0], R_rel[0, 0]))
                off_share = max(abs(off[0]) / tol_m, abs(off[1]) / tol_m, abs(yaw_true) / tol_deg)
                total += 1
                if o.status == "hidden":
                    continue
                seen += 1
                if o.status == "observed":
                    err_mm.append(1e3 * np.linalg.norm(o.pose.translation()[:2] - X_true_B.translation()[:2]))
                err_deg.append(abs(np.degrees(o.yaw_rad) - yaw_true))
                if off_share > 1:
                    should += 1
                    caught += i in corrected
                else:
                    fine += 1
                    false += i in corrected
                if off_share < CLEAR_SHARE:
                    clear += 1
                    clear_false += i in corrected
                    clear_false_cells += i in moved
                if off_share > 1 / CLEAR_SHARE:
                    far += 1
                    far_caught += i in corrected
        collapsed += len(physical.collapsed())
    return {"bins": args.bins, "policy": args.policy, "frames": frames, "carton_frames": total,
            "place_mm": args.place_mm, "place_deg": args.place_deg, "clearance_mm": args.clearance_mm,
            "world_collapsed": collapsed,
            "heightmap_within_one_cell": round(within["single"][0] / max(1, within["single"][1]), 5),
            "heightmap_within_one_cell_fused": round(within["fused"][0] / max(1, within["fused"][1]), 5),
            "pose_error_mm": _stats(err_mm), "yaw_error_deg": _stats(err_deg),
            "seen_fraction": round(seen / max(1, total), 4),
            "both_axes_fraction": round(len(err_mm) / max(1, total), 4),
            "reregister": {"truly_off": should, "recall": round(caught / max(1, should), 4),
                           "within_tolerance": fine, "false_rate": round(false / max(1, fine), 4),
                           "clearly_within": clear, "false_rate_clearly_within": round(clear_false / max(1, clear), 4),
                           "false_cells_changed_clearly_within": clear_false_cells,
                           "clearly_off": far, "recall_clearly_off": round(far_caught / max(1, far), 4),
                           "records": sum_records, "cells_changed": moved_cells},
            "heightmap_frame_cpu_ms_median": round(float(np.median(frame_ms)), 1),
            "observe_cartons_cpu_ms_median": round(float(np.median(ms)), 1)}
