"""``tamp bench perception``: rendered heightmaps and carton sizes against the truth.

Bins are filled by random stable loading (uniform among LBCP-stable EMS candidates); after
every placement the ceiling camera renders the bin and the depth image becomes a heightmap,
once noise-free and once with the default depth noise (``DepthNoise()``), and each arriving
carton is measured by the conveyor camera (random yaw and offset on the belt, default noise).

The heightmap of a frame is fused with the earlier frames of its bin (``HeightmapTracker``:
a cell in shadow keeps the height it had when last seen); the single-frame figures (each
image on its own, shadows filled) are reported beside it.

Reported: the share of cells whose perceived height is within one cell of the truth (over
every frame of the filling, and over the final full bins alone), the
time of one frame (scene update + render + conversion of the noisy image; the noise itself
is the sensor, not the pipeline), the share of the next item's fitting candidates whose
LBCP verdict changes when the perceived (noisy, fused) heightmap replaces the true one (the
feasibility map is kept: it is not observable), and the carton size error.
"""
from __future__ import annotations

import time

import numpy as np

from tamp.packing.ems import candidates
from tamp.packing.policies import heuristic
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import preset
from tamp.packing.state import BinState


def configure(p):
    p.add_argument("--bins", type=int, default=10, help="bins filled by random stable loading")
    p.add_argument("--length", type=int, default=150, help="items per sequence")
    p.add_argument("--camera", choices=["scenario", "default"], default="scenario",
                   help="ceiling camera pose: the cell scenario's camera mount, or 2.5 m over the bin centre")
    p.add_argument("--pixels", type=int, default=480, help="bin camera image side (pixels)")


def camera_pose(spec, which: str):
    """``(X_BC, source)``: the scenario's ceiling camera in the bin frame, or the default."""
    from tamp.perception.scene import DEFAULT_CAMERA_HEIGHT_M, looking_down

    L, W, _ = (s * spec.cell_m for s in spec.size_cells)
    if which == "scenario":
        try:
            from tamp.motion.cell import load_cell

            cell = load_cell(spec.name)
            return cell.X_WBin.inverse() @ cell.X_WCamera, f"scenario {spec.name} camera_mount"
        except (ImportError, FileNotFoundError, ValueError) as e:
            print(f"no scenario camera for {spec.name} ({e}); using the default pose")
    return looking_down([L / 2, W / 2, DEFAULT_CAMERA_HEIGHT_M]), f"default {DEFAULT_CAMERA_HEIGHT_M} m over the bin centre"


def run(args) -> dict:
    from tqdm import tqdm

    from tamp.perception.noise import DepthNoise
    from tamp.perception.scene import PerceptionScene, bin_camera

    if args.bins < 1:
        raise ValueError(f"--bins must be >= 1, got {args.bins}")
    spec = preset(args.preset)
    X_BC, source = camera_pose(spec, args.camera)
    scene = PerceptionScene(spec, camera=bin_camera(spec, X_BC, args.pixels))
    noise = DepthNoise()
    rng = np.random.default_rng(args.seed)
    scene.heightmap(BinState(spec))  # compile and warm the renderer once
    within = [0, 0, 0, 0]  # tracked clean, tracked noisy, single-frame clean, single-frame noisy
    cells_total = 0
    frame_ms, frame_cpu_ms, mismatch, mismatch_nf, size_err, dims_exact = [], [], [0, 0], [0, 0], [], []
    final = []
    for b in tqdm(range(args.bins), desc="perception", disable=None):
        items = generate_sequence(spec, args.length, args.seed + b)
        policy = heuristic("random", args.seed + b)
        state = BinState(spec)
        track_clean, track_noisy = scene.tracker(), scene.tracker()
        for n, item in enumerate(items):
            _measure_carton(scene, item, spec, noise, rng, size_err, dims_exact)
            cands = candidates(state, item)
            fit = np.flatnonzero(cands.fits)
            truth, _ = state.validate(item, cands.x[fit], cands.y[fit], cands.rotated[fit])
            if not truth.any():
                break
            a = policy.select(state, item, cands, _full_mask(cands, fit, truth))
            state.place(item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]), check=False)
            t0, c0 = time.perf_counter(), time.process_time()
            scene.set_state(state)
            depth_clean = scene.render_bin()
            t_render, c_render = time.perf_counter() - t0, time.process_time() - c0
            depth_noisy = noise.apply(depth_clean, rng)
            t1, c1 = time.perf_counter(), time.process_time()
            hm_noisy = track_noisy.update(*scene.observe(depth_noisy))
            frame_ms.append(1e3 * (t_render + time.perf_counter() - t1))
            frame_cpu_ms.append(1e3 * (c_render + time.process_time() - c1))
            single_clean, seen_clean = scene.observe(depth_clean)
            hm_clean = track_clean.update(single_clean, seen_clean)
            single_noisy = scene.depth_to_heightmap(depth_noisy)
            for k, hm in enumerate((hm_clean, hm_noisy, single_clean, single_noisy)):
                within[k] += int(np.sum(np.abs(hm - state.heightmap) <= 1))
            cells_total += state.heightmap.size
            last = [np.mean(np.abs(hm - state.heightmap) <= 1) for hm in (hm_clean, hm_noisy, single_clean, single_noisy)]
            nxt = items[n + 1] if n + 1 < len(items) else None
            if nxt is not None:
                for counter, hm in ((mismatch, hm_noisy), (mismatch_nf, hm_clean)):
                    _count_mismatch(state, nxt, hm, counter)
        final.append(last)
    err = np.array(size_err).reshape(-1, 3)
    fin = np.mean(np.array(final), axis=0) if final else np.full(4, np.nan)
    out = {
        "preset": spec.name, "bins": args.bins, "frames": len(frame_ms), "camera": source,
        "camera_height_m": round(float(X_BC.translation()[2]), 3), "pixels": args.pixels,
        "noise": {"sigma_at_1m_m": noise.sigma_at_1m_m, "dropout": noise.dropout,
                  "quantization_m": noise.quantization_m},
        "noise_free": {"within_one_cell": round(within[0] / max(1, cells_total), 5),
                       "within_one_cell_single_frame": round(within[2] / max(1, cells_total), 5),
                       "final_bins_within_one_cell": round(float(fin[0]), 5),
                       "final_bins_within_one_cell_single_frame": round(float(fin[2]), 5)},
        "noisy": {"within_one_cell": round(within[1] / max(1, cells_total), 5),
                  "within_one_cell_single_frame": round(within[3] / max(1, cells_total), 5),
                  "final_bins_within_one_cell": round(float(fin[1]), 5),
                  "final_bins_within_one_cell_single_frame": round(float(fin[3]), 5)},
        "frame_ms_median": round(float(np.median(frame_ms)), 2) if frame_ms else None,
        "frame_cpu_ms_median": round(float(np.median(frame_cpu_ms)), 2) if frame_cpu_ms else None,
        "lbcp_decision_mismatch": round(mismatch[0] / max(1, mismatch[1]), 5),
        "lbcp_decision_mismatch_noise_free": round(mismatch_nf[0] / max(1, mismatch_nf[1]), 5),
        "lbcp_candidates_compared": mismatch[1],
        "item_size_error_mm": round(float(np.mean(err)), 3) if err.size else None,
        "item_size_error_mm_max": round(float(np.max(err)), 3) if err.size else None,
        "item_size_error_mm_by_axis": [round(float(v), 3) for v in err.mean(axis=0)] if err.size else None,
        "item_dims_exact_rate": round(float(np.mean(dims_exact)), 5) if dims_exact else None,
        "cartons": len(dims_exact),
    }
    print(f"{spec.name}: within one cell {out['noise_free']['within_one_cell']:.4f} noise-free, "
          f"{out['noisy']['within_one_cell']:.4f} noisy; frame {out['frame_ms_median']} ms; "
          f"LBCP mismatch {out['lbcp_decision_mismatch']:.4f}; carton error {out['item_size_error_mm']} mm")
    return out


def _full_mask(cands, fit, ok) -> np.ndarray:
    mask = np.zeros(cands.fits.shape[0], np.bool_)
    mask[fit] = ok
    return mask


def _count_mismatch(state: BinState, item, hm: np.ndarray, counter: list) -> None:
    """Add the next item's fitting candidates and those whose LBCP verdict flips on ``hm``."""
    cands = candidates(state, item)
    fit = np.flatnonzero(cands.fits)
    if fit.size == 0:
        return
    truth, _ = state.validate(item, cands.x[fit], cands.y[fit], cands.rotated[fit])
    seen = state.copy()
    seen.set_heightmap(hm)
    perceived, _ = seen.validate(item, cands.x[fit], cands.y[fit], cands.rotated[fit])
    counter[0] += int(np.sum(truth != perceived))
    counter[1] += int(fit.size)


def _measure_carton(scene, item, spec, noise, rng, size_err: list, dims_exact: list) -> None:
    """Put ``item`` on the belt at a random yaw and offset, estimate its size, record the error."""
    true_m = np.array(item.dims, float) * spec.cell_m
    scene.set_carton(true_m, scene.carton_on_belt(true_m, float(rng.uniform(-np.pi / 2, np.pi / 2)),
                                                  rng.uniform(-0.03, 0.03, 2)))
    est = scene.estimate_carton(noise=noise, rng=rng)
    truth = np.array(sorted(true_m[:2], reverse=True) + [true_m[2]])
    size_err.append(np.abs(np.array(est.size_m) - truth) * 1e3)
    dims_exact.append(tuple(est.dims_cells) == (max(item.dims[:2]), min(item.dims[:2]), item.dims[2]))
