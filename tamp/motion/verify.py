"""Dense verification of a timed trajectory: collision-free with zero padding (carried box
attached), joint positions, speeds and accelerations within the limits, and the carried box's
tilt.

Between two consecutive collision checks either no point of the arm or of the carried box
moves more than ``step_m``, or the clearance at one of the two checks certifies the whole
interval (:func:`_certified_checks`). Two bounds on point motion:
- :class:`~tamp.motion.collision.PointMotion` (grounding): the arm's collision geometry as
  points with radii (segment ends of cylinders and capsules, box corners) on each body, moved
  by the real body poses; a point at radius r from a reference point moves at most
  |dp| + 2 sin(theta/2) r when its body turns by theta. Summed per body (in the world, and
  relative to another body) on a 5 ms grid for clearance skips, and on a fine grid (each 5 ms
  interval split in proportion to its motion, no interval above ``step_m / 4``) for the
  ``step_m`` checks, each the farthest grid point within ``step_m`` of the last.
- the lever-arm bound ``LEVER_M @ |dq|`` (no model; 2-4 times the real motion in most poses):
  the benchmark's independent re-check, a check every ``step_m`` and no skips.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .collision import LEVER_M, CellCollisionChecker, PointMotion, Scene
from .kinematics import inverse_branches_many
from .scenario import JointLimits
from .timing import Spline, line_optimal


CONTACT_MARGIN_M = 2e-4  # ground's own checks count the arm or carton this near the environment as a collision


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
    """Compile (or load from numba's cache) the kernels of dense verification, of the batched
    IK and of the timing's spline once per process, so that the first op's planning time is
    not spent on it (a cold cache takes seconds, past a grounding budget)."""
    if not getattr(compile_kernels, "done", False):
        motion.motions(np.zeros((2, 6)), None, np.zeros((1, 2), np.int64))
        motion.approach(np.zeros(6), np.zeros((1, 6)), None, np.zeros(1, np.int64), np.zeros((1, 3)))
        _greedy_marks(np.array([0.0, 1e-3]), 5e-3)
        _reach(np.zeros((2, 1)), 0, np.ones(1))
        _reach_back(np.zeros((2, 1)), 1, np.ones(1))
        inverse_branches_many(np.eye(4))  # grounding's batched IK
        motion.keeps_apart(np.zeros((2, 6)), np.zeros((1, len(motion.chain))), np.zeros(3), np.ones(3), 1e-3)
        Spline(np.linspace(0.0, 1.0, 4), np.zeros((4, 6)))(np.zeros(1), 1)  # the timing's spline, its peaks
        line_optimal(np.zeros(6), np.ones(6), np.ones(6), np.ones(6)).limits(np.ones(6), np.ones(6), None, None)
        compile_kernels.done = True


def sample_times(timed, step_m: float, dt: float = 5e-4) -> np.ndarray:
    """Times along ``timed`` such that between consecutive ones no robot point moves more than
    ``step_m`` by the lever-arm bound, including both ends."""
    ts = np.linspace(0.0, timed.duration, max(2, int(np.ceil(timed.duration / dt)) + 1))
    arc = np.r_[0.0, np.cumsum(np.abs(np.diff(timed.q(ts), axis=0)) @ LEVER_M)]
    if len(arc) > 1 and float(np.max(np.diff(arc))) > 0.5 * step_m:
        return sample_times(timed, step_m, dt / 4)
    return ts[_greedy_marks(arc, step_m)]


def _split(times: np.ndarray, motion_m: np.ndarray, piece_m: float) -> np.ndarray:
    """``times`` (m,) with each interval split into ceil(``motion_m`` / ``piece_m``) equal parts."""
    parts = np.maximum(1, np.ceil(motion_m / piece_m)).astype(np.int64)
    start = np.repeat(np.cumsum(parts) - parts, parts)
    within = (np.arange(int(parts.sum())) - start) / np.repeat(parts, parts)
    return np.concatenate([np.repeat(times[:-1], parts) + within * np.repeat(np.diff(times), parts), times[-1:]])


def _fine(timed, motion: PointMotion, carried, step_m: float, times: np.ndarray, world: np.ndarray, pairs=None):
    """``(times (n,), q (n, 6), world (n - 1, J), relative (n - 1, P), tilt (n,))`` between the
    first and last of ``times`` (m,) (``world`` (m - 1, J) their motions): each interval split in
    proportion to its motion, ``step_m / 5`` apart, halved until no interval moves a point more
    than ``step_m / 4`` (ValueError if a million samples do not get there: the trajectory jumps)."""
    piece = step_m / 5
    while True:
        ts = _split(times, world.max(axis=1, initial=0.0), piece)
        q = timed.q(ts)
        fine_world, rel, tilt = motion.motions(q, carried, pairs)
        if len(fine_world) == 0 or fine_world.max() <= step_m / 4:
            return ts, q, fine_world, rel, tilt
        if len(ts) > 1_000_000:
            raise ValueError(f"trajectory moves a point {fine_world.max() * 1e3:.1f} mm between samples "
                             f"{timed.duration / len(ts) * 1e6:.2f} us apart: it is not continuous")
        piece /= 2


def _fine_grid(timed, motion: PointMotion, carried, step_m: float, pairs=None):
    """:func:`_fine` over the whole of ``timed`` (from its 5 ms grid)."""
    coarse = timed.grid(5e-3)
    return _fine(timed, motion, carried, step_m, coarse, motion.motions(timed.q(coarse), carried)[0], pairs)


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


@njit(cache=True)
def _reach_back(cum, end, budget):
    """Smallest k <= ``end`` with ``cum[end, c] - cum[k, c] <= budget[c]`` for every column c
    (``end`` itself if a budget is negative)."""
    C = cum.shape[1]
    for c in range(C):
        if budget[c] < 0.0:
            return end
    k = end
    while k > 0:
        for c in range(C):
            if cum[end, c] - cum[k - 1, c] > budget[c]:
                return k
        k -= 1
    return 0


@dataclass
class _Checks:
    """What a certified dense check did: ``intervals`` between consecutive checks as
    ``(t from, t to, motion bound m, certified)``; ``hit``: the time found in collision, or None."""

    intervals: list
    clearance_queries: int = 0
    checks: int = 0
    max_tilt_rad: float = 0.0
    hit: float | None = None
    apart_failed: bool = False

    def largest(self, certified: bool) -> float:
        return max((b for _, _, b, c in self.intervals if c == certified), default=0.0)


def _certified_checks(collision: CellCollisionChecker, timed, motion: PointMotion, carried, step_m: float,
                      influence_m: float, margin_m: float, coarse_dt: float = 5e-3, planes_m: float = 0.02,
                      apart_boxes=(), contact_m: float = 0.0) -> _Checks:
    """Collision checks along ``timed``, skipping ahead by clearance (the checker's padding:
    ``contact_m`` between the robot and the environment, none between robot bodies).

    On the ``coarse_dt`` grid (halved until no interval moves a point more than 2 ``step_m``)
    every slot's world motion and every self pair's relative motion is summed. At a clearance
    query (distances d, :meth:`CellCollisionChecker.clearance`) the next check may be as far as
    every slot's summed world motion stays below its environment distance minus ``margin_m``
    and every self pair's relative motion below its distance minus ``margin_m``: no point moves
    as far as the nearest thing it could hit, so nothing in between is in collision (the same
    holds backwards from a query). An obstacle nearer than ``planes_m`` bounds instead the motion
    towards it: both shapes are convex, so the plane through the closest points, normal to the
    line between them, separates them, and the slot's points may move anywhere that does not
    take them ``d - margin_m`` towards the obstacle across it (a carton lowered between
    neighbours 2 mm away, straight down). After a skip the next query probes one more skip of the same
    length ahead; where its clearance reaches back, both skips are certified. Where a skip is
    not longer than ``step_m`` of motion, plain checks follow every ``step_m`` on a fine grid
    (1, 2, 4, ... up to 16 of them, batched, the last one the next clearance query).

    ``apart_boxes`` (world-axis boxes ``(lo (3,), hi (3,))``, obstacles the checker does not
    hold) are checked first on the same grid: every shape of the arm must stay ``margin_m`` off
    each along a world axis (:meth:`PointMotion.keeps_apart`; the carried box is not among the
    shapes), or nothing else is checked and ``apart_failed`` is set.
    """
    pairs = collision.self_pairs
    # a uniform grid: motion bounds are sums over intervals, which need no sample at the timing's
    # own grid points (the limits are checked there)
    coarse = np.linspace(0.0, timed.duration, max(2, int(np.ceil(timed.duration / coarse_dt)) + 1))
    qc = timed.q(coarse)
    world, rel, tilt = motion.motions(qc, carried, pairs)
    refined = False
    while len(world) and world.max() > 2 * step_m and len(coarse) <= 1_000_000:
        # a finer grid, found from the world motions alone; the pairs' motions once, on the final grid
        coarse = _split(coarse, world.max(axis=1), world.max() / 2)
        qc = timed.q(coarse)
        world, refined = motion.motions(qc, carried)[0], True
    if refined:
        world, rel, tilt = motion.motions(qc, carried, pairs)
    out = _Checks([], max_tilt_rad=float(tilt.max()))
    if carried is not None and len(apart_boxes):
        raise ValueError("boxes kept apart by a separating axis are checked without a carried box")
    if not all(motion.keeps_apart(qc, world, lo, hi, margin_m) for lo, hi in apart_boxes):
        out.apart_failed = True
        return out
    step = world.max(axis=1, initial=0.0)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    cum = np.vstack([np.zeros((1, world.shape[1] + rel.shape[1])), np.cumsum(np.hstack([world, rel]), axis=0)])
    end = len(coarse) - 1

    def query(q_):
        """``(q, isotropic budgets, smallest distance, separating planes)`` at ``q_``."""
        env, own, smallest, planes = collision.clearance(q_, influence_m, planes_m, contact_m)
        out.clearance_queries += 1
        out.checks += 1
        return q_, np.concatenate([env, own]) - margin_m, smallest, planes

    def forward(a_: int, result) -> int:
        """Last coarse index the query ``result`` (made at or after coarse[a_]) certifies."""
        q_, budget, _, (slots, distances, normals) = result
        reach_ = _reach(cum, a_, budget)
        if len(slots) and reach_ > a_:  # the planes too, at the coarse samples up to there
            fits = np.all(motion.approach(q_, qc[a_ + 1:reach_ + 1], carried, slots, normals)
                          <= distances - margin_m, axis=1)
            reach_ = a_ + (len(fits) if fits.all() else int(np.argmin(fits)))
        return reach_

    def backward(b_: int, result, stop: int) -> int:
        """First coarse index (>= ``stop``) from which the query ``result`` at coarse[b_] certifies."""
        q_, budget, _, (slots, distances, normals) = result
        back_ = max(_reach_back(cum, b_, budget), stop)
        if len(slots) and back_ < b_:
            fits = np.all(motion.approach(q_, qc[back_:b_][::-1], carried, slots, normals)
                          <= distances - margin_m, axis=1)
            back_ = b_ - (len(fits) if fits.all() else int(np.argmin(fits)))
        return back_

    def certify(i: int, j: int, t_from: float):
        out.intervals.append((float(t_from), float(coarse[j]), float(arc[j] - arc[i]), True))

    t, a, q, run = coarse[0], 0, qc[0], 1  # a: the coarse interval t lies in (t >= coarse[a])
    known = None  # a query already made at t
    island = None  # (first, last, query): certified by a query at coarse[last]
    while True:
        result = query(q) if known is None else known
        known = None
        if result[2] <= 0.0:
            out.hit = float(t)
            return out
        if t >= coarse[end]:
            return out
        # from coarse[a] (at or before t): certified up to and including coarse[reach]
        reach = forward(a, result)
        if reach > a and arc[reach] - arc[a] > step_m:
            certify(a, reach, t)
            if island is not None and island[0] <= reach:  # joins a probe's certificate
                certify(reach, island[1], coarse[reach])
                reach, known = island[1], island[2]
            island = None
            if reach == end:
                return out
            t, a, q, run = coarse[reach], reach, qc[reach], 1
            if known is not None:
                continue
            # probe one more such skip ahead: its clearance may certify back to here
            probe = _reach(cum, reach, result[1])
            if probe > reach:
                probed = query(qc[probe])
                if probed[2] <= 0.0:
                    out.hit = float(coarse[probe])
                    return out
                back = backward(probe, probed, reach)
                if back <= reach:
                    certify(reach, probe, coarse[reach])
                    t, a, q, known = coarse[probe], probe, qc[probe], probed
                else:
                    island = (back, probe, probed)
            continue
        island = None
        # plain checks every step_m on a fine grid from t, over about run steps of motion
        b = min(int(np.searchsorted(arc, arc[a] + (run + 1) * step_m, side="left")) + 1, end)
        times = np.concatenate([[t], coarse[a + 1:b + 1]])
        seg_motion = np.concatenate([[step[a] * (coarse[a + 1] - t) / max(coarse[a + 1] - coarse[a], 1e-12)],
                                     step[a + 1:b]])
        ts, qs, fine_world, _, fine_tilt = _fine(timed, motion, carried, step_m, times, seg_motion[:, None])
        out.max_tilt_rad = max(out.max_tilt_rad, float(fine_tilt.max()))
        fine_arc = np.concatenate([[0.0], np.cumsum(fine_world.max(axis=1))])
        marks = _greedy_marks(fine_arc, step_m)[1:run + 1]
        for i, j in zip(np.r_[0, marks[:-1]], marks):
            out.intervals.append((float(ts[i]), float(ts[j]), float(fine_arc[j] - fine_arc[i]), False))
        if len(marks) > 1:  # the last one gets the next clearance query
            free = collision.configs_free(qs[marks[:-1]])
            out.checks += len(marks) - 1
            if not free.all():
                out.hit = float(ts[marks[int(np.argmin(free))]])
                return out
        t, q = ts[marks[-1]], qs[marks[-1]]
        a = min(int(np.searchsorted(coarse, t, side="right")) - 1, end)
        run = min(2 * run, 16)


def _box_bounds(box) -> tuple[np.ndarray, np.ndarray]:
    """World-axis bounds ``(lo (3,), hi (3,))`` of a ``BoxObstacle``."""
    reach = np.abs(box.X_WB.rotation().matrix()) @ (np.asarray(box.size, float) / 2)
    return box.X_WB.translation() - reach, box.X_WB.translation() + reach


def verify_segment(timed, scene: Scene, collision: CellCollisionChecker, limits: JointLimits, *,
                   step_m: float | None = 0.005, tolerance: float = 1.02, dt: float = 1e-3,
                   motion: PointMotion | None = None, tilt: bool = False,
                   clearance_m: float | None = 0.08, margin_m: float = 0.001, apart: tuple = (),
                   contact_m: float = CONTACT_MARGIN_M) -> Verdict:
    """Check one timed segment in the scene it runs in (obstacles + carried box); limits on a
    ``dt`` grid. Check spacing by ``motion``'s point bound, or by the lever-arm bound when None;
    ``step_m=None`` checks the limits only. ``tilt`` (with ``motion``) reports the tool axis's
    worst tilt on the grids the motion bound is summed on. ``clearance_m`` (with ``motion``;
    None: a check every ``step_m``): skip ahead where the clearance, computed up to
    ``clearance_m``, certifies the motion (see :func:`_certified_checks`; ``margin_m`` is kept
    from every distance). ``apart`` (with ``motion`` and ``clearance_m``): names of obstacles of
    ``scene`` (beside no carried box) checked by a separating world axis instead of as collision
    shapes (a box just released, which the retreat rises from), the checker holding the rest;
    where the axis test fails, they are checked as shapes. ``contact_m`` (with ``motion`` and
    ``clearance_m``): nearer the environment than this counts as a collision."""
    speed, accel, inside = timed.limits(limits.velocity, limits.acceleration, limits.lower, limits.upper, dt)
    if not inside:
        return Verdict(False, "joint position limit exceeded", speed, accel, 0)
    if speed > tolerance:
        return Verdict(False, f"joint speed {speed:.3f}x the limit", speed, accel, 0)
    if accel > tolerance:
        return Verdict(False, f"joint acceleration {accel:.3f}x the limit", speed, accel, 0)
    if step_m is None:  # limits only (the caller vouches for the geometry)
        return Verdict(True, "", speed, accel, 0)
    max_tilt = None
    if motion is not None and clearance_m is not None:
        kept = {k: v for k, v in scene.obstacles.items() if k not in apart}
        collision.set_scene(Scene(kept, scene.carried) if apart else scene)
        boxes = [_box_bounds(scene.obstacles[k]) for k in apart]
        # a contact margin: between two checks 5 mm apart a shape may graze one it passes at a
        # fraction of a millimetre, deeper than the checks see
        margin_m = max(margin_m, contact_m + 5e-4)  # a certificate keeps the contact margin too
        with collision.zero_padding(contact_m):
            done = _certified_checks(collision, timed, motion, scene.carried, step_m, clearance_m, margin_m,
                                     apart_boxes=boxes, contact_m=contact_m)
            if done.apart_failed:  # too near for the axis test: as collision shapes
                collision.set_scene(scene)
                done = _certified_checks(collision, timed, motion, scene.carried, step_m, clearance_m, margin_m,
                                         contact_m=contact_m)
            if done.hit is not None:
                q_hit = timed.q([done.hit])[0]
                bodies = collision.contacts(q_hit, contact_m) or collision.colliding_bodies(q_hit)
        max_tilt = done.max_tilt_rad if tilt else None
        spacing, certified = done.largest(False), done.largest(True)
        if done.hit is not None:
            return Verdict(False, f"collision at t={done.hit:.3f} s ({', '.join(bodies) or 'robot'}, "
                                  f"within {contact_m * 1e3:.1f} mm)",
                           speed, accel, done.checks, spacing, max_tilt, certified, done.clearance_queries)
        return Verdict(True, "", speed, accel, done.checks, spacing, max_tilt, certified, done.clearance_queries)
    collision.set_scene(scene)
    if motion is None:
        check_ts = sample_times(timed, step_m, dt=min(dt, step_m / 10))
        spacing = step_m
    else:
        t_fine, _, world, _, tilts = _fine_grid(timed, motion, scene.carried, step_m)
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
            bodies = collision.contacts(q_check[k]) or collision.colliding_bodies(q_check[k])
            return Verdict(False, f"collision at t={check_ts[k]:.3f} s ({', '.join(bodies) or 'robot'})",
                           speed, accel, len(check_ts), spacing, max_tilt)
    return Verdict(True, "", speed, accel, len(check_ts), spacing, max_tilt)
