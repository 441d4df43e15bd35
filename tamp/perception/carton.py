"""An incoming carton's size and pose from the conveyor camera's top view (numpy + opencv).

Everything is measured in the conveyor's pick frame P (its x-y plane is the belt top):
1. the median-filtered depth image is back-projected; the pixels more than ``MASK_HEIGHT_M``
   above the belt and within reach of the pick point are the carton (its top face and the side faces the camera sees);
2. its top face is the pixels within ``TOP_BAND_M`` of the upper percentile of their heights,
   and h is the median of the top face's heights (the side faces are left out: depth noise
   moves their points sideways, out of the footprint);
3. the top face's outline pixels (those with a 4-neighbour off the face) are intersected with
   the plane z = h along their pixel rays, which removes the depth noise from their x, y;
4. a rectangle is fitted to the outline: ``cv2.minAreaRect`` starts it, then the outline
   points are assigned to the nearest side (corners left out) and one least-squares fit
   gives a common small rotation and each side's offset (two rounds). The outline pixel
   centres lie on average half a pixel inside the edge, so l and w get one pixel pitch added.

The result's x axis lies along the longer side (l >= w), its yaw about P's z is taken in
(-45, 135] deg, so that a carton lying with either side along P's x gets a yaw near 0 or 90
deg (no flips between +90 and -90 from image to image), and its centre's z is h/2 of the
rounded height (the carton rests on the belt).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from .heightmap import FAR_DEPTH_M, PinholeCamera, filter_depth

MASK_HEIGHT_M = 0.005
TOP_PERCENTILE = 98.0
TOP_BAND_M = 0.008
MIN_PIXELS = 20
CORNER_M = 0.006       # outline points this close to a corner (along the side) are left out
OUTLIER_M = 0.003      # outline points this far from their fitted side are dropped in round two


@dataclass(frozen=True)
class CartonEstimate:
    """A carton seen on the belt.

    Fields:
        size_m:     (l, w, h) metres measured, ``l >= w``.
        dims_cells: the size rounded to cells (the believed item's dims).
        X_PC:       pose of its centre in the pick frame P: x along the l side, yaw about z in
                    (-pi/4, 3pi/4], z = dims h / 2 (on the belt).
        pixels:     how many pixels saw it above the belt.
    """

    size_m: tuple[float, float, float]
    dims_cells: tuple[int, int, int]
    X_PC: RigidTransform
    pixels: int

    @property
    def yaw_rad(self) -> float:
        """Yaw of the l side about P's z."""
        R = self.X_PC.rotation().matrix()
        return float(np.arctan2(R[1, 0], R[0, 0]))


def estimate_carton(depth: np.ndarray, camera: PinholeCamera, X_BP: np.ndarray, cell_m: float, *,
                    rays_B: np.ndarray | None = None, reach_m: float = np.inf,
                    keep_out_B: np.ndarray | None = None) -> CartonEstimate:
    """Size and pose of the one carton on the belt (see module docstring); ``X_BP`` (4, 4) is
    the pick frame in the camera's frame B; points farther than ``reach_m`` from the pick
    point (x-y), or over the rectangle ``keep_out_B`` ((2, 2): x-y min and max corners in B,
    e.g. the bin and its walls), are not the carton. ValueError if no carton is in view."""
    X_PB = np.linalg.inv(np.asarray(X_BP, float))
    rays = camera.rays_B() if rays_B is None else rays_B
    rays_P = X_PB[:3, :3] @ rays                        # (3, n) per pixel, unit optical depth
    origin_P = X_PB[:3, :3] @ camera.X_BC[:3, 3] + X_PB[:3, 3]
    d = filter_depth(depth).ravel().astype(np.float64)
    valid = (d > 0) & (d < FAR_DEPTH_M)
    p = origin_P[:, None] + d * rays_P
    near = np.hypot(p[0], p[1]) <= reach_m
    if keep_out_B is not None:
        p_B = camera.X_BC[:3, 3:4] + d * rays[:, :]
        lo, hi = np.asarray(keep_out_B, float)
        near &= ~np.all((p_B[:2] >= lo[:, None]) & (p_B[:2] <= hi[:, None]), axis=0)
    z = np.where(valid & near, p[2], -np.inf)
    above = z > MASK_HEIGHT_M
    if int(above.sum()) < MIN_PIXELS:
        raise ValueError(f"no carton on the conveyor: only {int(above.sum())} pixels stand above the belt")
    top_z = np.percentile(z[above], TOP_PERCENTILE)
    top = above & (np.abs(z - top_z) < TOP_BAND_M)
    h = float(np.median(z[top]))
    top_img = top.reshape(camera.height, camera.width).astype(np.uint8)
    inner = cv2.erode(top_img, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)), borderValue=0)
    outline = np.flatnonzero((top_img > 0) & (inner == 0))
    t = (h - origin_P[2]) / rays_P[2, outline]
    xy = origin_P[:2, None] + t * rays_P[:2, outline]    # (2, k) outline on the plane z = h
    pitch = float((origin_P[2] - h) / camera.fx)          # one pixel at the top face (m)
    centre, yaw, (a, b) = _fit_rectangle(xy.T)
    a, b = a + pitch, b + pitch
    if a < b:
        a, b, yaw = b, a, yaw + np.pi / 2
    yaw = float(np.pi * 0.75 - (np.pi * 0.75 - yaw) % np.pi)  # into (-pi/4, 3pi/4]
    size = (float(a), float(b), h)
    dims = tuple(max(1, int(round(s / cell_m))) for s in size)
    X_PC = RigidTransform(RotationMatrix.MakeZRotation(yaw), [centre[0], centre[1], dims[2] * cell_m / 2])
    return CartonEstimate(size, dims, X_PC, int(above.sum()))


def pose_error(dims, X_WC_est, true_size_m, X_WC_true, cell_m: float) -> tuple[float, float, bool]:
    """``(centre error in x-y (mm), yaw error (deg), exact)`` of a believed box ``dims`` (cells)
    at ``X_WC_est`` against the true box. The yaw error is taken modulo the box's symmetry
    (180 deg, or 90 deg for a square footprint); ``exact``: the believed box's sides along
    its x, y, z have the true box's lengths along the same directions (to the cell)."""
    R_est, R_true = X_WC_est.rotation().matrix(), X_WC_true.rotation().matrix()
    err_mm = 1e3 * float(np.linalg.norm(X_WC_est.translation()[:2] - X_WC_true.translation()[:2]))
    true_cells = np.rint(np.asarray(true_size_m, float) / cell_m).astype(int)
    # The true side along each believed axis: the true axis most parallel to it.
    match = np.argmax(np.abs(R_true.T @ R_est), axis=0)
    exact = bool(len(set(match)) == 3 and np.array_equal(true_cells[match], np.asarray(dims)))
    yaw_est = np.arctan2(R_est[1, 0], R_est[0, 0])
    long_axis = 0 if true_size_m[0] >= true_size_m[1] else 1
    yaw_true = np.arctan2(R_true[1, long_axis], R_true[0, long_axis])
    period = np.pi / 2 if true_cells[0] == true_cells[1] else np.pi
    err_deg = float(np.degrees(abs((yaw_est - yaw_true + period / 2) % period - period / 2)))
    return err_mm, err_deg, exact


def _fit_rectangle(xy: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
    """``(centre (2,), yaw, (a, b))`` of the rectangle through outline points ``xy`` (k, 2): a
    along the yaw direction, b across it."""
    (cx, cy), (a, b), angle = cv2.minAreaRect(np.ascontiguousarray(xy, np.float32))
    centre, yaw = np.array([cx, cy], float), float(np.radians(angle))
    for round_ in range(2):
        c, s = np.cos(yaw), np.sin(yaw)
        u = (xy[:, 0] - centre[0]) * c + (xy[:, 1] - centre[1]) * s
        v = -(xy[:, 0] - centre[0]) * s + (xy[:, 1] - centre[1]) * c
        dist = np.stack([np.abs(u - a / 2), np.abs(u + a / 2), np.abs(v - b / 2), np.abs(v + b / 2)])
        side = np.argmin(dist, axis=0)
        along = np.where(side < 2, np.abs(v), np.abs(u))
        keep = along < np.where(side < 2, b / 2, a / 2) - CORNER_M
        keep &= dist[side, np.arange(side.size)] < (OUTLIER_M if round_ else 3 * OUTLIER_M)
        # a side turned by a small delta: u = a_k - delta v on the x sides, v = b_k + delta u on the y sides
        A = np.zeros((int(keep.sum()), 5))
        uk, vk, sk = u[keep], v[keep], side[keep]
        A[:, 0] = np.where(sk < 2, -vk, uk)
        A[np.arange(sk.size), 1 + sk] = 1.0
        rhs = np.where(sk < 2, uk, vk)
        if sk.size < 8 or np.any(np.bincount(sk, minlength=4) < 2):
            break  # too small a view to refine: keep minAreaRect's
        delta, ap, am, bp, bm = np.linalg.lstsq(A, rhs, rcond=None)[0]
        mid = np.array([(ap + am) / 2, (bp + bm) / 2])
        R_delta = np.array([[np.cos(delta), -np.sin(delta)], [np.sin(delta), np.cos(delta)]])
        R_yaw = np.array([[c, -s], [s, c]])
        centre = centre + R_yaw @ R_delta @ mid
        yaw += float(delta)
        a, b = float(ap - am), float(bp - bm)
    return centre, yaw, (float(a), float(b))
