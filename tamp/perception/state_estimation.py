"""Bin state estimation: each visible carton's pose from the ceiling camera's depth image and
its known size, and the re-registration of cartons that settled off their belief.

``observe_cartons`` segments every believed carton on its own, guided by its believed pose
(all in the bin frame B; a carton's frame has x along its item's l, y along w, origin at its
centre):
1. the depth image is median-filtered (``MEDIAN_KSIZE``) and back-projected;
2. the carton's *top* is the points in its believed footprint within ``TOP_BAND_CELLS`` of
   its believed top height, side faces left out (3 x 3 height range above ``STEEP_M``);
   fewer than ``MIN_TOP_PIXELS`` of them and the carton is ``hidden`` (it keeps its belief).
   A robust plane fit to them gives the top's height and tilt (level where the seen top spans
   less than ``MIN_TILT_SPAN_M`` across an axis; tilted beyond ``MAX_TILT_DEG``: hidden);
3. its top region is the points from ``STEP_CELLS`` below to ``PLANE_BAND_CELLS`` above that
   plane, within ``MARGIN_M`` of the believed footprint; its *edges* are the region's outline
   pixels whose 4-neighbour across lies more than ``STEP_CELLS`` below the plane (the carton
   occludes what lies there). The band reaches far down because the median filter lowers the
   top's pixels next to a drop (their window's median is one of its deeper top samples, up to
   about one sigma of the depth noise: 7 mm at the bin floor); so a neighbour less than
   ``STEP_CELLS`` lower joins the region and that side is not seen. An edge pixel counts only
   where the top goes on for two more pixels inward (a sliver of a top peeping out from under
   another carton has no edge to trust). An outline against a higher neighbour (a taller
   carton hiding part of this top) or against a surface at about the same height (a flush
   neighbour: depth cannot separate them) is no edge;
4. the edge pixels are intersected with the plane along their rays, assigned to the nearest
   believed side whose outside their drop faces (corners left out), and one least-squares fit
   gives a small rotation (only when a side is seen along ``YAW_SPAN_M``: a short stretch
   of edge would turn the carton by its noise) and each seen side's offset (two rounds,
   outliers dropped);
5. along each carton axis the centre comes from both sides (midpoint) or from one side and
   the known size; an axis with no side seen, or whose two sides disagree with the known size
   by more than half a cell, keeps the belief (``partial``; neither axis: ``hidden``).

``reregister`` turns the observations into a corrected ``BinState``: see its docstring.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from tamp.packing.state import BinState

from .heightmap import FAR_DEPTH_M, PinholeCamera, check_depth, finite_depth

TOP_BAND_CELLS = 0.7    # top points lie this close to the believed top height
MEDIAN_KSIZE = 3        # the depth median: a 5 x 5 one closes the few-pixel gaps between cartons
PLANE_BAND_CELLS = 1.0  # the top region reaches this far above the fitted plane ...
STEP_CELLS = 1.5        # ... and this far below it; an edge drops more than this to the neighbour across
MARGIN_M = 0.025        # how far outside its believed footprint a carton's top is sought
CORNER_M = 0.015        # side points this close to a believed corner (along the side) are left out
OUTLIER_M = 0.003       # edge points this far from their fitted side are dropped in round two
MIN_TOP_PIXELS = 30
CELL_HYSTERESIS_CELLS = 0.1  # a carton is re-registered off its cells beyond the tolerance plus this
MIN_SIDE_PIXELS = 10
YAW_SPAN_M = 0.08       # the yaw is measured only from a side seen along this length (else: the belief)
MIN_TILT_SPAN_M = 0.06  # the top's tilt is measured only where it is seen this far across both axes
MAX_TILT_DEG = 5.0      # a fitted top tilted more than this is no top (side-face points, clutter)
STEEP_M = 0.01          # a 3 x 3 height range above this marks a side face (no top point)


@dataclass(frozen=True)
class CartonObservation:
    """What the ceiling camera saw of one believed carton.

    Fields:
        item_id:   the carton.
        status:    "observed" (both axes), "partial" (one axis; the other keeps the belief) or
                   "hidden" (no top or no edge seen; ``pose`` is the belief).
        pose:      (RigidTransform) observed pose of the carton's centre, x along its l, in the
                   frame of the believed poses given (tilt included).
        offset_m:  (2,) observed minus believed centre along the believed carton's x, y (m).
        yaw_rad:   observed minus believed rotation about z (rad).
        dz_m:      observed minus believed centre height (m).
        tilt_rad:  angle between the observed top's normal and the vertical.
        sides:     edge pixels used per believed side (+x, -x, +y, -y).
        top_pixels: points found on its top.
    """

    item_id: int
    status: str
    pose: RigidTransform
    offset_m: tuple[float, float] = (0.0, 0.0)
    yaw_rad: float = 0.0
    dz_m: float = 0.0
    tilt_rad: float = 0.0
    sides: tuple[int, int, int, int] = (0, 0, 0, 0)
    top_pixels: int = 0

    def to_dict(self) -> dict:
        return {"item": self.item_id, "status": self.status,
                "offset_mm": [round(1e3 * v, 2) for v in self.offset_m],
                "yaw_deg": round(float(np.degrees(self.yaw_rad)), 3),
                "dz_mm": round(1e3 * self.dz_m, 2), "tilt_deg": round(float(np.degrees(self.tilt_rad)), 3),
                "sides": list(self.sides), "top_pixels": self.top_pixels}


def symbolic_poses(state: BinState) -> dict[int, RigidTransform]:
    """``{id: X_BC}``: each packed carton's centre as its cells have it, x along its l (a
    ``rotated`` placement turns it 90 deg about z)."""
    poses = {}
    for i, rec in state.items.items():
        _, centre = state.box_pose_m(rec)
        R = RotationMatrix.MakeZRotation(np.pi / 2 if rec.placement.rotated else 0.0)
        poses[i] = RigidTransform(R, np.asarray(centre, float))
    return poses


def observe_cartons(depth, camera: PinholeCamera, state: BinState, believed: dict | None = None, *,
                    rays_B: np.ndarray | None = None, clearance_m: float = 0.0) -> dict[int, CartonObservation]:
    """``{id: CartonObservation}`` for every carton of ``state`` from a ceiling depth image.

    ``believed``: ``{id: X_BC}`` believed poses in the camera's frame B (default: the
    symbolic ones, ``symbolic_poses``); a carton's size is its item's dims, less
    ``clearance_m`` in l and w (real cartons are that much smaller than their cells). See the
    module docstring.
    """
    if not (np.isfinite(clearance_m) and 0 <= clearance_m < state.spec.cell_m):
        raise ValueError(f"clearance_m must be in [0, one cell), got {clearance_m!r}")
    depth = check_depth(depth, camera)
    med = cv2.medianBlur(finite_depth(depth), MEDIAN_KSIZE).astype(np.float64)
    rays = (camera.rays_B() if rays_B is None else rays_B).astype(np.float64)
    origin = camera.X_BC[:3, 3].astype(np.float64)
    valid = (med > 0) & (med < FAR_DEPTH_M)
    shape = (camera.height, camera.width)
    points = rays * med.ravel() + origin[:, None]
    z_img = np.where(valid, points[2].reshape(shape), np.nan)
    z_fill = np.where(valid, z_img, -10.0).astype(np.float32)
    kernel = np.ones((3, 3), np.uint8)
    steep = (cv2.dilate(z_fill, kernel) - cv2.erode(z_fill, kernel)) > STEEP_M
    believed = symbolic_poses(state) if believed is None else believed
    cell = state.spec.cell_m
    out = {}
    for i, rec in state.items.items():
        if i not in believed:
            raise ValueError(f"no believed pose for carton {i}")
        size = np.asarray(rec.item.dims, float) * cell - [clearance_m, clearance_m, 0.0]
        out[i] = _observe_one(i, size, believed[i], camera, rays, points, z_img, steep, origin, cell)
    return out


def _roi(camera: PinholeCamera, X_BC: RigidTransform, half: np.ndarray) -> tuple[slice, slice] | None:
    """Image rows and columns (padded by 2 px) that see the believed top rectangle of
    half-sides ``half`` (2,) around ``X_BC``, or None if it is out of view."""
    corners = np.array([[sx * half[0], sy * half[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)]).T
    p_B = X_BC.multiply(corners)
    X_CB = np.linalg.inv(camera.X_BC)
    p_C = X_CB[:3, :3] @ p_B + X_CB[:3, 3:4]
    if np.any(p_C[2] <= 0):
        return None
    u = camera.fx * p_C[0] / p_C[2] + camera.cx
    v = camera.fy * p_C[1] / p_C[2] + camera.cy
    c0, c1 = max(0, int(np.floor(u.min())) - 2), min(camera.width, int(np.ceil(u.max())) + 3)
    r0, r1 = max(0, int(np.floor(v.min())) - 2), min(camera.height, int(np.ceil(v.max())) + 3)
    if c1 <= c0 or r1 <= r0:
        return None
    return slice(r0, r1), slice(c0, c1)


def _observe_one(item_id, size, X_BC, camera, rays, points, z_img, steep, origin, cell) -> CartonObservation:
    hidden = CartonObservation(item_id, "hidden", X_BC)
    l, w, h = size
    top_B = X_BC.multiply(np.array([0.0, 0.0, h / 2]))
    X_BT = RigidTransform(X_BC.rotation(), top_B)   # the believed top's centre
    roi = _roi(camera, X_BT, np.array([l / 2 + MARGIN_M, w / 2 + MARGIN_M]))
    if roi is None:
        return hidden
    rows, cols = roi
    H, W = z_img.shape
    idx = (np.arange(H)[rows, None] * W + np.arange(W)[None, cols]).ravel()
    R_BC = X_BC.rotation().matrix()
    q = R_BC.T @ (points[:, idx] - top_B[:, None])   # (3, k) in the believed top's frame
    z_roi = z_img[rows, cols]
    finite = np.isfinite(z_roi).ravel()
    inside = (finite & ~steep[rows, cols].ravel() & (np.abs(q[0]) < l / 2) & (np.abs(q[1]) < w / 2)
              & (np.abs(q[2]) < TOP_BAND_CELLS * cell))
    if int(inside.sum()) < MIN_TOP_PIXELS:
        return hidden
    plane = _fit_plane(q[:, inside], cell)
    if plane is None:
        return hidden
    if min(np.ptp(q[0, inside]), np.ptp(q[1, inside])) < MIN_TILT_SPAN_M:
        plane[1:] = 0.0   # too narrow a view of the top to measure its tilt: take it level
    if np.hypot(plane[1], plane[2]) > np.tan(np.radians(MAX_TILT_DEG)):
        return hidden     # not a carton's top: a settled carton is not tilted this much
    resid = q[2] - (plane[0] + plane[1] * q[0] + plane[2] * q[1])
    region = (finite & (np.abs(q[0]) < l / 2 + MARGIN_M) & (np.abs(q[1]) < w / 2 + MARGIN_M)
              & (resid < PLANE_BAND_CELLS * cell) & (resid > -STEP_CELLS * cell)).reshape(z_roi.shape)
    plane_z = (z_roi.ravel() - resid * R_BC[2, 2]).reshape(z_roi.shape)  # the plane's height at each pixel (B)
    edge, out_rc = _edge_pixels(region, plane_z, z_img, rows, cols, STEP_CELLS * cell)
    top_pixels = int(inside.sum())
    if not edge.any():
        return CartonObservation(item_id, "hidden", X_BC, top_pixels=top_pixels)
    # Edge pixels onto the fitted plane along their rays (removes the depth noise from x, y).
    e_idx = idx[edge.ravel()]
    n_T = np.array([-plane[1], -plane[2], 1.0])
    n_T /= np.linalg.norm(n_T)
    o_T = R_BC.T @ (origin - top_B)
    r_T = R_BC.T @ rays[:, e_idx]
    p0 = np.array([0.0, 0.0, plane[0]])
    t = (n_T @ p0 - n_T @ o_T) / (n_T @ r_T)
    uv = (o_T[:, None] + t * r_T)[:2].T
    pitch = float(np.median(t)) / camera.fx    # one pixel on the top (m)
    # image row / column steps as directions in the top's frame (camera x: columns, y: rows)
    R_TCam = R_BC.T @ camera.X_BC[:3, :3]
    outward = (out_rc[:, 1:2] * R_TCam[:2, 0] + out_rc[:, 0:1] * R_TCam[:2, 1])
    fit = _fit_sides(uv, outward, l, w, pitch)
    if fit is None:
        return CartonObservation(item_id, "hidden", X_BC, top_pixels=top_pixels)
    delta, centre_uv, seen, counts = fit
    status = "observed" if all(seen) else "partial"
    # Observed pose: the believed top frame turned by delta and tilted onto the plane.
    c, s = np.cos(delta), np.sin(delta)
    centre_T = np.array([centre_uv[0], centre_uv[1], plane[0] + plane[1] * centre_uv[0] + plane[2] * centre_uv[1]])
    R_tilt = _rotation_onto(n_T)
    R_TC = R_tilt @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre_B = top_B + R_BC @ (centre_T - R_TC[:, 2] * h / 2)
    offset = R_BC.T @ (centre_B - X_BC.translation())
    for axis in range(2):
        if not seen[axis]:   # keep the belief along an axis whose sides were not seen
            centre_B -= R_BC[:, axis] * offset[axis]
            offset[axis] = 0.0
    pose = RigidTransform(RotationMatrix(R_BC @ R_TC), centre_B)
    return CartonObservation(item_id, status, pose, (float(offset[0]), float(offset[1])), float(delta),
                             float(centre_B[2] - X_BC.translation()[2]), float(np.arccos(min(1.0, n_T[2]))),
                             counts, top_pixels)


def _fit_plane(q: np.ndarray, cell: float) -> np.ndarray | None:
    """``(a, b, c)`` of z = a + b x + c y through points ``q`` (3, k), robustly (median band,
    least squares, 3-sigma rejection)."""
    keep = np.abs(q[2] - np.median(q[2])) < 0.4 * cell
    for _ in range(2):
        if keep.sum() < MIN_TOP_PIXELS:
            return None
        A = np.stack([np.ones(int(keep.sum())), q[0, keep], q[1, keep]], axis=1)
        coef = np.linalg.lstsq(A, q[2, keep], rcond=None)[0]
        r = q[2] - (coef[0] + coef[1] * q[0] + coef[2] * q[1])
        keep = np.abs(r) < max(3 * float(np.std(r[keep])), 1e-4)
    return coef


def _edge_pixels(region: np.ndarray, plane_z: np.ndarray, z_img: np.ndarray, rows: slice, cols: slice,
                 step: float) -> np.ndarray:
    """Pixels of ``region`` (ROI-shaped bool) whose 4-neighbour across is off the region and
    where that neighbour or the next one beyond it (in the whole image) lies more than ``step``
    below the top's plane there (``plane_z``, ROI-shaped): the region's outline where it
    occludes a lower surface (a side face seen at a grazing angle can drop less than ``step``
    in one pixel, so two are looked at). Returns ``(edge, outward)``: the ROI-shaped mask and
    (n, 2) the (row, column) direction towards the lower side of each edge pixel."""
    H, W = z_img.shape
    r = np.arange(H)[rows]
    c = np.arange(W)[cols]
    padded = np.pad(region, 2)
    hr, hc = region.shape
    edge = np.zeros_like(region)
    out_r = np.zeros(region.shape)
    out_c = np.zeros(region.shape)
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        off = ~padded[2 + dr:2 + dr + hr, 2 + dc:2 + dc + hc]
        backed = (padded[2 - dr:2 - dr + hr, 2 - dc:2 - dc + hc]
                  & padded[2 - 2 * dr:2 - 2 * dr + hr, 2 - 2 * dc:2 - 2 * dc + hc])
        low = np.zeros_like(region)
        for k in (1, 2):
            zn = z_img[np.clip(r + k * dr, 0, H - 1)[:, None], np.clip(c + k * dc, 0, W - 1)[None, :]]
            with np.errstate(invalid="ignore"):
                low |= zn < plane_z - step
        here = region & off & low & backed
        edge |= here
        out_r += dr * here
        out_c += dc * here
    return edge, np.stack([out_r[edge], out_c[edge]], axis=1)


def _fit_sides(uv: np.ndarray, outward: np.ndarray, l: float, w: float, pitch: float):
    """``(delta, centre (2,), seen (u axis, v axis), counts per side)`` of the known-size
    rectangle through edge points ``uv`` (k, 2) (believed top frame) whose drop lies in the
    direction ``outward`` (k, 2) (a point counts for a side only if its drop faces out of
    that side: the facing edge of a neighbour across a gap is no side of this carton), or
    None if no side has ``MIN_SIDE_PIXELS`` points, at least one every two pixels (``pitch``,
    m) of its span."""
    lines = np.array([l / 2, -l / 2, w / 2, -w / 2])   # side offsets: believed, then fitted
    delta = 0.0
    for round_ in range(2):
        c, s = np.cos(delta), np.sin(delta)
        u = c * uv[:, 0] + s * uv[:, 1]
        v = -s * uv[:, 0] + c * uv[:, 1]
        dist = np.abs(np.stack([u, u, v, v]) - lines[:, None])
        side = np.argmin(dist, axis=0)
        d_side = dist[side, np.arange(side.size)]
        along = np.where(side < 2, np.abs(v), np.abs(u))
        facing = (outward @ np.array([c, s])) * np.array([1, -1, 0, 0])[side] \
            + (outward @ np.array([-s, c])) * np.array([0, 0, 1, -1])[side] > 0
        keep = (along < np.where(side < 2, w / 2, l / 2) - CORNER_M) & (d_side < (OUTLIER_M if round_ else MARGIN_M))
        keep &= facing
        counts = np.bincount(side[keep], minlength=4)
        along_signed = np.where(side < 2, v, u)
        spans = np.array([np.ptp(along_signed[keep & (side == k)]) if counts[k] else 0.0 for k in range(4)])
        # a side is a continuous run of edge: at least one point every two pixels along it
        present = (counts >= MIN_SIDE_PIXELS) & (counts >= 0.5 * spans / pitch)
        if not present.any():
            return None
        use = keep & present[side]
        uk, vk, sk = u[use], v[use], side[use]
        cols = np.flatnonzero(present)
        A = np.zeros((sk.size, 1 + cols.size))
        A[:, 0] = np.where(sk < 2, -vk, uk)   # turned by a small d: u = a_k - d v on x sides, v = b_k + d u on y sides
        A[np.arange(sk.size), 1 + np.searchsorted(cols, sk)] = 1.0
        if spans[cols].max() < YAW_SPAN_M:
            A[:, 0] = 0.0   # too short a stretch of edge to turn the belief by
        sol = np.linalg.lstsq(A, np.where(sk < 2, uk, vk), rcond=None)[0]
        delta += float(sol[0])
        offsets = np.full(4, np.nan)
        offsets[cols] = sol[1:]
        lines[cols] = sol[1:]
    # edge pixel centres lie half a pixel inside the edge on average
    offsets += np.array([1, -1, 1, -1]) * pitch / 2
    centre, seen = np.zeros(2), [False, False]
    for axis, (hi, lo, half) in enumerate(((offsets[0], offsets[1], l / 2), (offsets[2], offsets[3], w / 2))):
        if np.isfinite(hi) and np.isfinite(lo):
            if abs((hi - lo) - 2 * half) > 0.005:
                continue   # the two sides disagree with the known size: keep the belief
            centre[axis], seen[axis] = (hi + lo) / 2, True
        elif np.isfinite(hi):
            centre[axis], seen[axis] = hi - half, True
        elif np.isfinite(lo):
            centre[axis], seen[axis] = lo + half, True
    if not any(seen):
        return None
    # the fit's centre is in the frame turned by delta; back to the believed top frame
    c, s = np.cos(delta), np.sin(delta)
    centre_uv = np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
    for axis in range(2):
        if not seen[axis]:
            centre_uv[axis] = 0.0
    return delta, centre_uv, tuple(seen), tuple(int(n) for n in counts)


def _rotation_onto(n: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking z onto the unit vector ``n`` (Rodrigues)."""
    k = np.array([-n[1], n[0], 0.0])            # z x n
    s, c = float(np.linalg.norm(k)), float(n[2])
    if s < 1e-12:
        return np.eye(3)
    k /= s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


@dataclass
class Reregistration:
    """The belief corrected by what the camera saw.

    Fields:
        state:    the corrected ``BinState`` (a new state; the input is not changed).
        records:  one dict per re-registered carton: ``item``, ``from`` / ``to`` placements
                  ``[x, y, z, rotated]`` (cells), the observed ``offset_mm``, ``yaw_deg``,
                  ``dz_mm``; ``conflict`` when its observed cells overlapped another carton
                  (then the nearest free cells were taken, or none: it keeps its cells);
                  ``cells_changed`` (False: only its metric pose is corrected, e.g. a turn).
        moved_by_support: ids of cartons not corrected themselves whose support height
                  changed because a carton under them was re-registered.
        stable:   every carton of the corrected state is LBCP-stable where it now is.
        unstable: the ids that are not.
        poses:    ``{id: pose}``: the observed pose of every carton seen, the belief of the others.
    """

    state: BinState
    records: list = field(default_factory=list)
    moved_by_support: list = field(default_factory=list)
    stable: bool = True
    unstable: list = field(default_factory=list)
    poses: dict = field(default_factory=dict)


def reregister(state: BinState, observations: dict, believed: dict | None = None, *, tol_m: float | None = None,
               tol_deg: float = 1.0) -> Reregistration:
    """Re-register every carton observed off its belief by more than ``tol_m`` (default half a
    cell) in x, y or z, or by more than ``tol_deg`` in yaw, or off its cells by more than
    ``tol_m`` plus ``CELL_HYSTERESIS_CELLS`` in x or y (a belief that follows the observations
    could otherwise drift off the cells op by op unnoticed; the margin keeps a carton lying at
    half a cell from flipping between two cells).

    A re-registered carton goes to the cells nearest its observed centre (its orientation: the
    cell axis its observed l lies nearer to). The corrected state is rebuilt by placing every
    carton again in the belief's placement order (an order in which each carton's supports
    come first), each at its corrected cells or its believed ones, through ``BinState.place``,
    so each support height and LBCP is recomputed on the corrected surface. That is what
    happens to the cartons that rest on a re-registered one: they stay at their cells, their
    support height follows the corrected surface (listed in ``moved_by_support`` when it
    changes), and their stability is judged anew. Poses and observations are in the bin frame.
    """
    spec = state.spec
    cell = spec.cell_m
    tol_m = 0.5 * cell if tol_m is None else float(tol_m)
    if not (np.isfinite(tol_m) and tol_m > 0):
        raise ValueError(f"tol_m must be a positive length (m), got {tol_m!r}")
    if not (np.isfinite(tol_deg) and tol_deg > 0):
        raise ValueError(f"tol_deg must be a positive angle (deg), got {tol_deg!r}")
    believed = symbolic_poses(state) if believed is None else believed
    missing = sorted(set(state.items) - set(believed))
    if missing:
        raise ValueError(f"no believed pose for cartons {missing}")
    poses = {i: (observations[i].pose if i in observations and observations[i].status != "hidden" else believed[i])
             for i in state.items}
    cells_pose = symbolic_poses(state)
    target = {}
    records = []
    for i, obs in observations.items():
        if obs.status == "hidden" or i not in state.items:
            continue
        off = max(abs(obs.offset_m[0]), abs(obs.offset_m[1]), abs(obs.dz_m))
        off_cells = np.abs(obs.pose.translation()[:2] - cells_pose[i].translation()[:2]).max()
        if (off <= tol_m and abs(np.degrees(obs.yaw_rad)) <= tol_deg
                and off_cells <= tol_m + CELL_HYSTERESIS_CELLS * cell):
            continue
        rec = state.items[i]
        x, y, rotated, conflict = _nearest_free_cells(state, rec, obs.pose)
        target[i] = (x, y, rotated)
        p = rec.placement
        records.append({"item": i, "from": [p.x, p.y, p.z, p.rotated], "to": [x, y, None, rotated],
                        **{k: v for k, v in obs.to_dict().items() if k in ("offset_mm", "yaw_deg", "dz_mm")},
                        "conflict": conflict})
    new = BinState(spec)
    unstable, moved = [], []
    for i, rec in state.items.items():
        x, y, rotated = target.get(i, (rec.placement.x, rec.placement.y, rec.placement.rotated))
        ok, _ = new.validate(rec.item, [x], [y], [rotated])
        if not ok[0]:
            unstable.append(i)
        placed = new.place(rec.item, x, y, rotated, check=False)
        if i not in target and placed.placement.z != rec.placement.z:
            moved.append(i)
    new.staging = list(state.staging)
    for r in records:
        r["to"][2] = new.items[r["item"]].placement.z
        r["cells_changed"] = r["to"] != r["from"]
    return Reregistration(new, records, moved, not unstable, unstable, poses)


def _nearest_free_cells(state: BinState, rec, pose: RigidTransform) -> tuple[int, int, bool, bool]:
    """``(x, y, rotated, conflict)``: the window nearest ``pose`` (bin frame) that overlaps no
    other carton's cells at the carton's believed heights; its believed window if none within
    one cell does (``conflict``: the nearest window was taken)."""
    spec, cell = state.spec, state.spec.cell_m
    L, W, _ = spec.size_cells
    R = pose.rotation().matrix()
    rotated = bool(abs(R[1, 0]) > abs(R[0, 0]))   # its l lies nearer the bin's y axis
    fx, fy = rec.item.footprint(rotated)
    wx, wy = fx + spec.buffer_cells, fy + spec.buffer_cells
    cx, cy = pose.translation()[:2] / cell
    gx, gy = cx - wx / 2, cy - wy / 2
    z0, z1 = rec.placement.z, rec.top
    others = [o for o in state.items.values() if o.item.id != rec.item.id and o.placement.z < z1 and z0 < o.top]
    options = sorted(((x, y) for x in range(int(np.floor(gx)) - 1, int(np.ceil(gx)) + 2)
                      for y in range(int(np.floor(gy)) - 1, int(np.ceil(gy)) + 2)
                      if 0 <= x <= L - wx and 0 <= y <= W - wy),
                     key=lambda xy: (xy[0] - gx) ** 2 + (xy[1] - gy) ** 2)
    for k, (x, y) in enumerate(options):
        clash = any(ox < x + wx and x < ox + owx and oy < y + wy and y < oy + owy
                    for ox, oy, owx, owy in (o.window for o in others))
        if not clash:
            return x, y, rotated, k > 0
    p = rec.placement
    return p.x, p.y, p.rotated, True
