"""The cell's two cameras as the closed loop uses them (a thin layer over ``tamp.perception``).

Both cameras render the *world* (the cartons' true sizes and poses, handed in by the world
model), add sensor noise, and estimate from the images what the robot believes:

* Conveyor camera over ``cell.X_WConveyorPick`` (``scene.conveyor_at``, sized to the spec's
  largest carton): the arriving
  carton's size (the believed ``Item``, dims with l >= w) and its pose ``X_WC_est`` (x along
  the believed l), on which the grasp is planned.
* Ceiling camera (``cell.X_WCamera``): after an operation, each believed carton's observed
  pose (``tamp.perception.state_estimation``), and the perceived heightmap compared with the
  heightmap the same camera makes of the belief (its cartons at their real sizes and believed
  poses, rendered without noise): a cell seen in both whose height lies more than
  ``tolerance_cells`` outside the expected heights of its 3 x 3 neighbourhood (an edge may run
  through it) is a mismatch, and a frame whose mismatched fraction exceeds
  ``max_mismatch_fraction`` is inconsistent.
  ``corrections`` re-registers the cartons seen off their belief.

All poses here are in the cell's world frame; the frames of a carton have x along its l.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from tamp.packing.spec import Item
from tamp.packing.state import BinState


@dataclass(frozen=True)
class CameraCheckConfig:
    """``noise``: apply the default depth-noise model; tolerances of the heightmap check
    (cells, fraction); ``pixels``: the ceiling camera's image side (None: ``cell_scene``'s
    default); ``carton_clearance_m``: real cartons are this much shorter in l and w than their
    cells (the cell's ``EpisodeConfig.carton_clearance_m``), which the carton observations and
    the rendered belief take as their size."""

    noise: bool = True
    tolerance_cells: int = 1
    max_mismatch_fraction: float = 0.02
    pixels: int | None = None
    carton_clearance_m: float = 0.0


@dataclass
class HeightmapCheck:
    """Perceived vs expected (the belief rendered) heightmap over the cells both frames see:
    ``mean_abs_cells``, ``max_abs_cells``, ``mismatch_fraction`` (cells off by more than the
    tolerance), ``consistent`` (fraction within the bound), ``seen_fraction`` (of all cells)."""

    mean_abs_cells: float
    max_abs_cells: int
    mismatch_fraction: float
    consistent: bool
    seen_fraction: float = 1.0

    def to_dict(self) -> dict:
        return {"mean_abs_cells": round(self.mean_abs_cells, 4), "max_abs_cells": self.max_abs_cells,
                "mismatch_fraction": round(self.mismatch_fraction, 5), "consistent": self.consistent,
                "seen_fraction": round(self.seen_fraction, 4)}


MAX_PIXEL_PITCH_M = 0.0025  # the ceiling camera's pixel footprint on the bin floor, at most


def cell_scene(cell, pixels: int | None = None):
    """A ``PerceptionScene`` laid out as ``cell`` is: bin frame at ``cell.X_WBin``, ceiling
    camera at ``cell.X_WCamera`` (its field of view widened to the whole bin; ``pixels`` a side,
    default: the fewest, from 480 up, whose footprint on the bin floor is at most
    ``MAX_PIXEL_PITCH_M``, as an industrial camera over a pallet resolves), the bin's rim as
    high as the cell's fixtures have it (``rim_height``), conveyor camera over
    ``cell.X_WConveyorPick``."""
    from tamp.perception.scene import PerceptionScene, bin_camera, conveyor_at, largest_carton_m

    X_BW = cell.X_WBin.inverse()
    X_BC = X_BW @ cell.X_WCamera
    if pixels is None:
        floor_m = 480 * floor_pitch_m(bin_camera(cell.spec, X_BC, 480))  # the floor the view spans
        pixels = max(480, int(np.ceil(floor_m / MAX_PIXEL_PITCH_M / 16)) * 16)
    conveyor = conveyor_at(X_BW @ cell.X_WConveyorPick, largest_carton_m(cell.spec), belt_m=_belt_top(cell))
    return PerceptionScene(cell.spec, camera=bin_camera(cell.spec, X_BC, pixels),
                           conveyor=conveyor, X_WB=cell.X_WBin, wall_height_m=rim_height(cell))


def floor_pitch_m(camera) -> float:
    """The footprint (m) of one pixel of a looking-down ``CameraConfig`` on the bin floor."""
    return 2 * camera.X_BC.translation()[2] * np.tan(np.radians(camera.fov_y_deg / 2)) / camera.width


def rim_height(cell, touch_m: float = 1e-3) -> float:
    """Height (m) above the bin floor of the bin's rim as the cell's fixtures have it: the highest
    top of the fixture boxes that lie outside the bin's footprint and touch its edge (within
    ``touch_m``), capped at the bin's height; 0 for a pallet without a rim."""
    L, W, H = (n * cell.spec.cell_m for n in cell.spec.size_cells)
    X_BW = cell.X_WBin.inverse()
    top = 0.0
    for lo, hi in cell.fixture_aabbs:
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]).T
        c = X_BW.multiply(corners)
        (x0, y0, z0), (x1, y1, z1) = c.min(axis=1), c.max(axis=1)
        overlaps_x, overlaps_y = x0 < L + touch_m and -touch_m < x1, y0 < W + touch_m and -touch_m < y1
        outside = x1 <= touch_m or x0 >= L - touch_m or y1 <= touch_m or y0 >= W - touch_m
        if overlaps_x and overlaps_y and outside and z0 < H and z1 > touch_m:
            top = max(top, min(float(z1), H))
    return top


def _belt_top(cell):
    """The top face of the conveyor fixture under the pick point, in the pick frame:
    ``((x_min, x_max), (y_min, y_max))``, or None if the cell has none (the fixture box whose
    top is the belt plane and that holds the pick point; the pick frame is upright)."""
    X_PW = cell.X_WConveyorPick.inverse()
    p = cell.X_WConveyorPick.translation()
    for lo, hi in cell.fixture_aabbs:
        if abs(hi[2] - p[2]) < 1e-3 and np.all(lo[:2] <= p[:2]) and np.all(p[:2] <= hi[:2]):
            corners = np.array([[x, y, hi[2]] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
            xy = (X_PW @ corners.T)[:2]
            return (xy[0].min(), xy[0].max()), (xy[1].min(), xy[1].max())
    return None


class CellCameras:
    """Both cameras of a cell (``tamp.motion.cell.Cell``: its spec and the poses ``X_WBin``,
    ``X_WCamera``, ``X_WConveyorPick``); renders with Drake's VTK engine."""

    def __init__(self, cell, config: CameraCheckConfig = CameraCheckConfig(), seed: int = 0):
        from tamp.perception.noise import DepthNoise

        self.spec, self.config = cell.spec, config
        self.scene = cell_scene(cell, config.pixels)
        self._cell, self._belief_scene = cell, None
        self.noise = DepthNoise() if config.noise else None
        self.rng = np.random.default_rng([seed, 7])

    def _noisy(self, depth: np.ndarray) -> np.ndarray:
        return self.noise.apply(depth, self.rng) if self.noise is not None else depth

    def perceive_carton(self, item_id: int, true_size_m, X_WC_true) -> tuple[Item, object, dict]:
        """``(believed item, X_WC_est, record)`` for the carton on the belt.

        ``true_size_m`` (3,) along the carton's own axes and ``X_WC_true`` (its centre, world)
        are the world's; the estimate sees only the rendered, noisy depth image. The record
        holds the perceived dims and size, ``exact`` (the believed item at ``X_WC_est`` is the
        true box: same dims with l and w matched to the sides they lie along) and the pose
        error against the truth (``pose_error_mm``: centre in x-y, ``yaw_error_deg``).
        """
        from tamp.perception.carton import pose_error

        self.scene.set_carton(true_size_m, X_WC_true)
        est = self.scene.estimate_carton(self._noisy(self.scene.render_conveyor()))
        X_WC_est = self.scene.X_WP @ est.X_PC
        item = Item(item_id, tuple(int(d) for d in est.dims_cells))
        err_mm, err_deg, exact = pose_error(item.dims, X_WC_est, true_size_m, X_WC_true, self.spec.cell_m)
        record = {"item": item_id, "true_size_m": [round(float(s), 4) for s in true_size_m],
                  "perceived_dims": list(item.dims), "size_m": [round(s, 4) for s in est.size_m],
                  "yaw_deg": round(float(np.degrees(est.yaw_rad)), 2), "exact": exact,
                  "pose_error_mm": round(err_mm, 3), "yaw_error_deg": round(err_deg, 3)}
        return item, X_WC_est, record

    def observe_bin(self, world_boxes: dict, state: BinState, believed_poses: dict | None = None
                    ) -> tuple[dict, HeightmapCheck]:
        """``({id: CartonObservation (poses in the world)}, HeightmapCheck)`` of the bin as it is.

        ``world_boxes``: ``{id: (size_m (3,), X_WC)}`` of the cartons in the world; those whose
        centre lies over the bin's footprint are rendered (a carton on the belt or the staging
        table is out of this camera's view, and in the conveyor camera's it must be the belt
        carton alone); ``state``: the belief; ``believed_poses``: ``{id: X_WC}`` of its
        cartons (default: as their cells have them).
        """
        X_BW = self.scene.X_WB.inverse()
        L, W, _ = (n * self.spec.cell_m for n in self.spec.size_cells)
        in_bin = {i: box for i, box in world_boxes.items()
                  if 0 <= (X_BW @ box[1]).translation()[0] <= L and 0 <= (X_BW @ box[1]).translation()[1] <= W}
        depth = self._noisy(self.scene.render_bin(in_bin))
        obs = self.scene.observe_cartons(depth, state, self._to_bin(believed_poses), self.config.carton_clearance_m)
        perceived, seen = self.scene.observe(depth)
        # what the camera would see of the belief: its cartons at their real sizes and believed
        # poses, through the same pipeline without noise, so that the grid's rounding (a window's
        # border cells, a gap between two windows) is no mismatch; a cell that either frame does
        # not see (a shadow beside a tall stack, filled from beyond it) cannot disagree
        if self._belief_scene is None:  # its own scene: the world's is never shown the belief
            self._belief_scene = cell_scene(self._cell, self.config.pixels)
        expected, seen_expected = self._belief_scene.observe(
            self._belief_scene.render_bin(self.believed_boxes(state, believed_poses)))
        both = seen & seen_expected
        # a cell an edge runs through reads either side of it (noise, a millimetre of pose): off only
        # beyond the expected heights of its 3 x 3 neighbourhood
        e = expected.astype(np.float32)
        kernel = np.ones((3, 3), np.uint8)
        p = perceived.astype(np.float32)
        diff = np.maximum(np.maximum(cv2.erode(e, kernel) - p, p - cv2.dilate(e, kernel)), 0.0)[both].astype(np.int64)
        if diff.size == 0:
            diff = np.zeros(1, np.int64)
        frac = float(np.mean(diff > self.config.tolerance_cells))
        check = HeightmapCheck(float(diff.mean()), int(diff.max()), frac, frac <= self.config.max_mismatch_fraction,
                               float(both.mean()))
        X_WB = self.scene.X_WB
        return {i: replace(o, pose=X_WB @ o.pose) for i, o in obs.items()}, check

    def believed_boxes(self, state: BinState, believed_poses: dict | None = None) -> dict:
        """``{id: (size_m (3,) along the carton's l, w, h, X_WC)}``: the belief's cartons as boxes,
        each its real size (a whole-cell carton its cells less ``carton_clearance_m`` in l and w) at
        its believed pose (default: as its cells have it)."""
        from tamp.perception.state_estimation import symbolic_poses

        c = self.spec.cell_m
        poses = believed_poses
        if poses is None:
            poses = {i: self.scene.X_WB @ X for i, X in symbolic_poses(state).items()}
        boxes = {}
        for i, rec in state.items.items():
            size = np.array([float(e) for e in rec.item.extent]) * c
            if rec.item.size is None:
                size[:2] -= self.config.carton_clearance_m
            boxes[i] = (size, poses[i])
        return boxes

    def corrections(self, state: BinState, observations: dict, believed_poses: dict | None = None, *,
                    tol_m: float | None = None, tol_deg: float = 1.0):
        """``Reregistration`` (``tamp.perception.state_estimation.reregister``) of ``state``
        from ``observe_bin``'s observations; its ``poses`` are in the world frame, each seen
        carton's fused with its believed pose (``fuse_pose``) unless it was re-registered."""
        from tamp.perception.state_estimation import reregister, symbolic_poses

        X_WB, X_BW = self.scene.X_WB, self.scene.X_WB.inverse()
        obs_B = {i: replace(o, pose=X_BW @ o.pose) for i, o in observations.items()}
        believed_B = self._to_bin(believed_poses)
        out = reregister(state, obs_B, believed_B, tol_m=tol_m, tol_deg=tol_deg)
        prior = symbolic_poses(state) if believed_B is None else believed_B
        moved = {r["item"] for r in out.records}
        sigma = self.pose_sigma_m()
        out.poses = {i: X_WB @ (X if i in moved or i not in prior else fuse_pose(prior[i], X, sigma))
                     for i, X in out.poses.items()}
        return out

    def pose_sigma_m(self) -> float:
        """Standard deviation (m) of a packed carton's observed position along one axis: a pixel's
        footprint on the bin floor (its sides are located to about a pixel in the noisy depth)."""
        return floor_pitch_m(self.scene.camera_config)

    def _to_bin(self, poses_W: dict | None) -> dict | None:
        if poses_W is None:
            return None
        X_BW = self.scene.X_WB.inverse()
        return {i: X_BW @ X for i, X in poses_W.items()}


PLACEMENT_SIGMA_M = 0.0005  # a released carton settles this close to where the cell put it (world: p95 < 1 mm)
POSE_GATE_SIGMAS = 3.0      # an observation this many of its sigmas off the belief is a carton that moved


def fuse_pose(prior, observed, sigma_obs_m: float, sigma_prior_m: float = PLACEMENT_SIGMA_M):
    """The believed pose of a carton after one more look: where ``observed`` lies within
    ``POSE_GATE_SIGMAS`` combined sigmas of ``prior`` (each axis of the position, and the yaw as
    the sideways motion it gives a point 0.1 m from the centre), a Kalman step from ``prior``
    towards it (gain ``sigma_prior^2 / (sigma_prior^2 + sigma_obs^2)``, position and yaw alike):
    the camera's noise does not move a carton the cell placed more precisely than it sees;
    beyond the gate, the observation (the carton moved). Both are ``RigidTransform``s of one frame."""
    from pydrake.math import RigidTransform, RotationMatrix

    d = observed.translation() - prior.translation()
    R_rel = prior.rotation().inverse() @ observed.rotation()
    yaw = float(np.arctan2(R_rel.matrix()[1, 0], R_rel.matrix()[0, 0]))
    total = np.hypot(sigma_obs_m, sigma_prior_m)
    if np.abs(d).max() > POSE_GATE_SIGMAS * total or abs(yaw) * 0.1 > POSE_GATE_SIGMAS * total:
        return observed
    gain = sigma_prior_m ** 2 / total ** 2
    return RigidTransform(prior.rotation() @ RotationMatrix.MakeZRotation(gain * yaw), prior.translation() + gain * d)
