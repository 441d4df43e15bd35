"""Dense verification of a timed trajectory: collision-free with zero padding wherever any
point of the arm or of the carried box has moved ``step_m`` since the last check, joint
positions, speeds and accelerations within the limits, and the carried box's tilt.

Two bounds on point motion pick the checked times:
- :class:`~tamp.motion.collision.PointMotion` (grounding): the arm's collision geometry as
  points with radii (segment ends of cylinders and capsules, box corners) on each body, moved
  by the real body poses; a point at radius r from a reference point moves at most
  |dp| + 2 sin(theta/2) r when its body turns by theta. The bound is summed along a fine grid
  (about 2 mm of lever-arm motion apart, refined until no interval moves anything more than
  ``step_m / 4``), and each check is the farthest grid point within ``step_m`` of the last.
- the lever-arm bound ``LEVER_M @ |dq|`` (no model; 2-4 times the real motion in most poses):
  the benchmark's independent re-check.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .collision import LEVER_M, CellCollisionChecker, PointMotion, Scene
from .kinematics import tool_axis_tilt
from .scenario import JointLimits


@dataclass
class Verdict:
    """``ok`` and why not; peak ratios of |qd| and |qdd| to their limits; configurations checked;
    ``spacing_m`` (m): the largest motion bound between two consecutive checks; ``max_tilt_rad``:
    worst angle of the tool axis from vertical on the fine grid (None when not asked)."""

    ok: bool
    reason: str
    max_speed_ratio: float
    max_accel_ratio: float
    checked: int
    spacing_m: float = 0.0
    max_tilt_rad: float | None = None


@njit(cache=True)
def _greedy_marks(arc, step_m):
    """Indices into a cumulative motion ``arc`` (n,): from each mark the farthest sample at most
    ``step_m`` further (every interval must be shorter than ``step_m``); both ends included."""
    out = [0]
    i, n = 0, len(arc)
    while i < n - 1:
        j = np.searchsorted(arc, arc[i] + step_m, side="right") - 1
        i = min(max(j, i + 1), n - 1)
        out.append(i)
    return np.array(out)


def compile_kernels(motion: PointMotion) -> None:
    """Compile (or load from numba's cache) the kernels of dense verification once per process,
    so that the first verification's time is not spent on it."""
    if not getattr(compile_kernels, "done", False):
        motion.step_motion(np.zeros((2, 6)))
        _greedy_marks(np.array([0.0, 1e-3]), 5e-3)
        compile_kernels.done = True


def sample_times(timed, step_m: float, dt: float = 5e-4) -> np.ndarray:
    """Times along ``timed`` such that between consecutive ones no robot point moves more than
    ``step_m`` by the lever-arm bound, including both ends."""
    ts = np.linspace(0.0, timed.duration, max(2, int(np.ceil(timed.duration / dt)) + 1))
    arc = np.r_[0.0, np.cumsum(np.abs(np.diff(timed.q(ts), axis=0)) @ LEVER_M)]
    if len(arc) > 1 and float(np.max(np.diff(arc))) > 0.5 * step_m:
        return sample_times(timed, step_m, dt / 4)
    return ts[_greedy_marks(arc, step_m)]


def dense_times(timed, motion: PointMotion, carried, step_m: float, fine_m: float = 0.002):
    """``(check times (m,), motion bound between consecutive checks (m - 1,), fine q (n, 6))`` by
    :class:`PointMotion`'s bound, summed over a fine grid spaced about ``fine_m`` of lever-arm
    motion (refined until no interval moves a point more than ``step_m / 4``; ValueError if a
    million samples do not get there, i.e. the trajectory jumps)."""
    coarse = timed.grid(5e-3)
    lever = np.r_[0.0, np.cumsum(np.abs(np.diff(timed.q(coarse), axis=0)) @ LEVER_M)]
    n = max(2, int(np.ceil(lever[-1] / fine_m)) + 1)
    while True:
        ts = np.interp(np.linspace(0.0, lever[-1], n), lever, coarse)
        q = timed.q(ts)
        step = motion.step_motion(q, carried)
        if len(step) == 0 or step.max() <= step_m / 4:
            break
        if n > 1_000_000:
            raise ValueError(f"trajectory moves a point {step.max() * 1e3:.1f} mm between samples "
                             f"{timed.duration / n * 1e6:.2f} us apart: it is not continuous")
        n *= 2
    arc = np.r_[0.0, np.cumsum(step)]
    marks = _greedy_marks(arc, step_m)
    return ts[marks], np.diff(arc[marks]), q


def verify_segment(timed, scene: Scene, collision: CellCollisionChecker, limits: JointLimits, *,
                   step_m: float | None = 0.005, tolerance: float = 1.02, dt: float = 1e-3,
                   motion: PointMotion | None = None, tilt: bool = False) -> Verdict:
    """Check one timed segment in the scene it runs in (obstacles + carried box); limits on a
    ``dt`` grid. Check spacing by ``motion``'s point bound, or by the lever-arm bound when None;
    ``step_m=None`` checks the limits only. ``tilt`` (with ``motion``) reports the tool axis's
    worst tilt on the fine grid."""
    ts = timed.grid(dt)
    q, qd, qdd = timed.q(ts), timed.qd(ts), timed.qdd(ts)
    speed = float(np.max(np.abs(qd) / limits.velocity))
    accel = float(np.max(np.abs(qdd) / limits.acceleration))
    if np.any(q < limits.lower - 1e-9) or np.any(q > limits.upper + 1e-9):
        return Verdict(False, "joint position limit exceeded", speed, accel, 0)
    if speed > tolerance:
        return Verdict(False, f"joint speed {speed:.3f}x the limit", speed, accel, 0)
    if accel > tolerance:
        return Verdict(False, f"joint acceleration {accel:.3f}x the limit", speed, accel, 0)
    if step_m is None:  # limits only (the caller vouches for the geometry)
        return Verdict(True, "", speed, accel, 0)
    max_tilt = None
    if motion is None:
        check_ts = sample_times(timed, step_m, dt=min(dt, step_m / 10))
        spacing = step_m
    else:
        check_ts, gaps, q_fine = dense_times(timed, motion, scene.carried, step_m)
        spacing = float(gaps.max()) if len(gaps) else 0.0
        if tilt:
            max_tilt = float(tool_axis_tilt(q_fine, motion.R_WBase).max())
    collision.set_scene(scene)
    q_check = timed.q(check_ts)
    with collision.zero_padding():
        free = collision.configs_free(q_check)
        if not free.all():
            k = int(np.argmin(free))
            bodies = collision.colliding_bodies(q_check[k])
            return Verdict(False, f"collision at t={check_ts[k]:.3f} s ({', '.join(bodies) or 'robot'})",
                           speed, accel, len(check_ts), spacing, max_tilt)
    return Verdict(True, "", speed, accel, len(check_ts), spacing, max_tilt)
