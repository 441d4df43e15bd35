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
    """``ok`` and why not; peak ratios of |qd| and |qdd| to their limits; configurations checked
    (``clearance_queries`` of them with a clearance query); ``spacing_m`` (m): the largest motion
    bound between two consecutive checks that no clearance certifies; ``certified_m`` (m): the
    largest between two checks that the first one's clearance certifies (0 without clearance
    skips); ``max_tilt_rad``: worst angle of the tool axis from vertical on the fine grid (None
    when not asked)."""

    ok: bool
    reason: str
    max_speed_ratio: float
    max_accel_ratio: float
    checked: int
    spacing_m: float = 0.0
    max_tilt_rad: float | None = None
    certified_m: float = 0.0
    clearance_queries: int = 0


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
        motion.motions(np.zeros((2, 6)), None, np.zeros((1, 2), np.int64))
        _greedy_marks(np.array([0.0, 1e-3]), 5e-3)
        _reach(np.zeros((2, 1)), 0, np.ones(1))
        compile_kernels.done = True


def sample_times(timed, step_m: float, dt: float = 5e-4) -> np.ndarray:
    """Times along ``timed`` such that between consecutive ones no robot point moves more than
    ``step_m`` by the lever-arm bound, including both ends."""
    ts = np.linspace(0.0, timed.duration, max(2, int(np.ceil(timed.duration / dt)) + 1))
    arc = np.r_[0.0, np.cumsum(np.abs(np.diff(timed.q(ts), axis=0)) @ LEVER_M)]
    if len(arc) > 1 and float(np.max(np.diff(arc))) > 0.5 * step_m:
        return sample_times(timed, step_m, dt / 4)
    return ts[_greedy_marks(arc, step_m)]


def _fine_grid(timed, motion: PointMotion, carried, step_m: float, pairs=None):
    """``(times (n,), q (n, 6), world (n - 1, J), relative (n - 1, P), tilt (n,))``: a grid on
    which no interval moves a point more than ``step_m / 4`` by :meth:`PointMotion.motions`
    (which it carries), each 5 ms interval split in proportion to its motion (``step_m / 5``
    apart), halved until it fits (ValueError if a million samples do not get there, i.e. the
    trajectory jumps)."""
    coarse = timed.grid(5e-3)
    world, _, _ = motion.motions(timed.q(coarse), carried)
    parts = np.maximum(1, np.ceil(world.max(axis=1, initial=0.0) / (step_m / 5))).astype(np.int64)
    while True:
        start = np.repeat(np.cumsum(parts) - parts, parts)
        within = (np.arange(int(parts.sum())) - start) / np.repeat(parts, parts)
        ts = np.r_[np.repeat(coarse[:-1], parts) + within * np.repeat(np.diff(coarse), parts), coarse[-1]]
        q = timed.q(ts)
        world, rel, tilt = motion.motions(q, carried, pairs)
        if len(world) == 0 or world.max() <= step_m / 4:
            return ts, q, world, rel, tilt
        if len(ts) > 1_000_000:
            raise ValueError(f"trajectory moves a point {world.max() * 1e3:.1f} mm between samples "
                             f"{timed.duration / len(ts) * 1e6:.2f} us apart: it is not continuous")
        parts *= 2


def dense_times(timed, motion: PointMotion, carried, step_m: float):
    """``(check times (m,), motion bound between consecutive checks (m - 1,), fine q (n, 6))`` by
    :class:`PointMotion`'s bound summed over :func:`_fine_grid` (every ``step_m``, no skips)."""
    ts, q, world, _, _ = _fine_grid(timed, motion, carried, step_m)
    arc = np.r_[0.0, np.cumsum(world.max(axis=1))]
    marks = _greedy_marks(arc, step_m)
    return ts[marks], np.diff(arc[marks]), q


@njit(cache=True)
def _reach(cum, start, budget):
    """Largest k >= ``start`` with ``cum[k, c] - cum[start, c] <= budget[c]`` for every column c
    of the cumulative motions ``cum`` (n, C) (``start`` itself if a budget is negative)."""
    n, C = cum.shape
    for c in range(C):
        if budget[c] < 0.0:
            return start
    k = start
    while k + 1 < n:
        for c in range(C):
            if cum[k + 1, c] - cum[start, c] > budget[c]:
                return k
        k += 1
    return n - 1


@dataclass
class _Checks:
    """What a certified dense check did: fine-grid indices checked, the motion bound between
    consecutive checks split by how the interval is covered."""

    marks: list
    spacing_m: float = 0.0  # largest bound over intervals covered by the step (<= step_m)
    certified_m: float = 0.0  # largest bound over intervals covered by a clearance certificate
    clearance_queries: int = 0
    hit: int = -1  # fine-grid index found in collision, or -1


def _certified_checks(collision: CellCollisionChecker, q, world, rel, step_m: float, influence_m: float,
                      margin_m: float) -> _Checks:
    """Collision checks along the fine grid ``q`` (n, 6) with motions ``world`` (n - 1, J) and
    ``rel`` (n - 1, P) (the checker's ``self_pairs``), skipping ahead by clearance.

    At a clearance query at index i (distances d, :meth:`CellCollisionChecker.clearance`) the
    next check may be as far as every slot's world motion stays below its environment distance
    minus ``margin_m`` and every self pair's relative motion below its distance minus
    ``margin_m``: no point moves as far as the nearest thing it could hit, so nothing between
    is in collision. Where that is not farther than the ``step_m`` mark, plain checks follow at
    ``step_m`` (1, 2, 4, ... up to 16 of them, batched, before the next clearance query).
    """
    n = len(q)
    arc = np.concatenate([[0.0], np.cumsum(world.max(axis=1, initial=0.0))])
    cum = np.vstack([np.zeros((1, world.shape[1] + rel.shape[1])), np.cumsum(np.hstack([world, rel]), axis=0)])
    out = _Checks([0])
    i, run = 0, 1
    while True:
        env, own, smallest = collision.clearance(q[i], influence_m)
        out.clearance_queries += 1
        if smallest <= 0.0:
            out.hit = i
            return out
        if i == n - 1:
            return out
        reach = _reach(cum, i, np.concatenate([env, own]) - margin_m)
        plain = _greedy_step(arc, i, step_m)
        if reach > plain:  # certified up to and including reach
            out.certified_m = max(out.certified_m, float(arc[reach] - arc[i]))
            if reach == n - 1:
                return out
            out.marks.append(reach)
            i, run = reach, 1
            continue
        marks = [plain]
        while len(marks) < run and marks[-1] < n - 1:
            marks.append(_greedy_step(arc, marks[-1], step_m))
        out.spacing_m = max(out.spacing_m, float(np.max(np.diff(arc[[i] + marks]))))
        out.marks.extend(marks)
        if len(marks) > 1:  # the last one gets the next clearance query
            free = collision.configs_free(q[marks[:-1]])
            if not free.all():
                out.hit = marks[int(np.argmin(free))]
                return out
        i, run = marks[-1], min(2 * run, 16)


def _greedy_step(arc, i: int, step_m: float) -> int:
    """The farthest index whose ``arc`` is at most ``step_m`` beyond index ``i``'s (at least i + 1)."""
    j = int(np.searchsorted(arc, arc[i] + step_m, side="right")) - 1
    return min(max(j, i + 1), len(arc) - 1)


def verify_segment(timed, scene: Scene, collision: CellCollisionChecker, limits: JointLimits, *,
                   step_m: float | None = 0.005, tolerance: float = 1.02, dt: float = 1e-3,
                   motion: PointMotion | None = None, tilt: bool = False,
                   clearance_m: float | None = 0.08, margin_m: float = 0.001) -> Verdict:
    """Check one timed segment in the scene it runs in (obstacles + carried box); limits on a
    ``dt`` grid. Check spacing by ``motion``'s point bound, or by the lever-arm bound when None;
    ``step_m=None`` checks the limits only. ``tilt`` (with ``motion``) reports the tool axis's
    worst tilt on the fine grid. ``clearance_m`` (with ``motion``; None: a check every
    ``step_m``): skip ahead where the clearance, computed up to ``clearance_m``, certifies the
    motion (see :func:`_certified_checks`; ``margin_m`` is kept from every distance)."""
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
    collision.set_scene(scene)
    if motion is not None and clearance_m is not None:
        t_fine, q_fine, world, rel, tilts = _fine_grid(timed, motion, scene.carried, step_m, collision.self_pairs)
        if tilt:
            max_tilt = float(tilts.max())
        with collision.zero_padding():
            done = _certified_checks(collision, q_fine, world, rel, step_m, clearance_m, margin_m)
        checked = len(done.marks)
        if done.hit >= 0:
            bodies = collision.colliding_bodies(q_fine[done.hit])
            return Verdict(False, f"collision at t={t_fine[done.hit]:.3f} s ({', '.join(bodies) or 'robot'})",
                           speed, accel, checked, done.spacing_m, max_tilt, done.certified_m, done.clearance_queries)
        return Verdict(True, "", speed, accel, checked, done.spacing_m, max_tilt, done.certified_m,
                       done.clearance_queries)
    if motion is None:
        check_ts = sample_times(timed, step_m, dt=min(dt, step_m / 10))
        spacing = step_m
    else:
        t_fine, q_fine, world, _, tilts = _fine_grid(timed, motion, scene.carried, step_m)
        arc = np.r_[0.0, np.cumsum(world.max(axis=1))]
        marks = _greedy_marks(arc, step_m)
        check_ts = t_fine[marks]
        spacing = float(np.diff(arc[marks]).max()) if len(marks) > 1 else 0.0
        if tilt:
            max_tilt = float(tilts.max())
    q_check = timed.q(check_ts)
    with collision.zero_padding():
        free = collision.configs_free(q_check)
        if not free.all():
            k = int(np.argmin(free))
            bodies = collision.colliding_bodies(q_check[k])
            return Verdict(False, f"collision at t={check_ts[k]:.3f} s ({', '.join(bodies) or 'robot'})",
                           speed, accel, len(check_ts), spacing, max_tilt)
    return Verdict(True, "", speed, accel, len(check_ts), spacing, max_tilt)
