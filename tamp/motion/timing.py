"""Time-optimal timing of a joint path with toppra under joint speed and acceleration limits.

A straight joint-space line (a direct transit) is timed in closed form: rest to rest along one
line under box limits the fastest law is a trapezoid (or triangle) in the path speed, at
``FIT`` of the tightest joint's limits. Other waypoints are joined by a not-a-knot cubic
spline (:class:`Spline`, the one toppra's ``SplineInterpolator`` builds with scipy, compiled)
over a lever-arm-weighted chord parameter ``s``; toppra's reachability algorithm gives the fastest path speed ``sd(s)`` at its grid points (every
waypoint, where the spline's second derivative peaks, and points between them) under the
velocity and acceleration constraints, with constant path acceleration between grid points.
The trajectory is evaluated from that profile directly (vectorised), its peaks measured on a
1 ms grid (plus both sides of every grid point) and, where the constant-acceleration law
overshoots a limit between grid points, slowed uniformly in time (``time_scale`` > 1) by the
factor that brings the peaks to ``FIT`` of the limits (|qd| scales with 1 / time_scale,
|qdd| with its square).
"""
from __future__ import annotations

import functools

import numpy as np
import toppra
import toppra.algorithm as algo
import toppra.constraint as constraint
import toppra.solverwrapper
from toppra.constants import MAX_TRIES, SMALL, TINY
from numba import njit
from toppra.interpolator import AbstractGeometricPath

from .collision import LEVER_M

toppra.setup_logging("WARNING")
# toppra looks its optional solver packages up on the file system for every instance (~1-3 ms)
toppra.solverwrapper.available_solvers = functools.lru_cache(maxsize=None)(toppra.solverwrapper.available_solvers)
FIT = 0.995  # the dense-grid peak a timed path is scaled down to, as a fraction of each limit
PEAK_DT_S = 1e-3  # time grid (of the unscaled law) on which the peaks are measured
GRID_PER_KNOT = 2  # toppra grid points per waypoint interval


class TimedPath:
    """A rest-to-rest timed joint trajectory.

    ``q(t)``, ``qd(t)``, ``qdd(t)`` take times (n,) in ``[0, duration]`` s and return (n, 6)
    rad, rad/s, rad/s^2. ``waypoints`` (m, 6) are the configurations the path passes through.
    """

    def __init__(self, path, s_grid, sd_grid, waypoints, time_scale: float = 1.0):
        self.path, self.s, self.sd, self.waypoints = path, s_grid, sd_grid, waypoints
        ds = np.diff(s_grid)
        self.sdd = (sd_grid[1:] ** 2 - sd_grid[:-1] ** 2) / (2 * ds)
        self.t_grid = np.r_[0.0, np.cumsum(2 * ds / np.maximum(sd_grid[1:] + sd_grid[:-1], 1e-12))]
        self.time_scale = time_scale
        self.duration = float(self.t_grid[-1] * time_scale)

    def _law(self, t):
        tau = np.clip(np.atleast_1d(np.asarray(t, float)) / self.time_scale, 0.0, self.t_grid[-1])
        k = np.clip(np.searchsorted(self.t_grid, tau, side="right") - 1, 0, len(self.s) - 2)
        dt = tau - self.t_grid[k]
        s = np.minimum(self.s[k] + self.sd[k] * dt + 0.5 * self.sdd[k] * dt * dt, self.s[-1])
        return s, self.sd[k] + self.sdd[k] * dt, self.sdd[k]

    def q(self, t):
        return self.path(self._law(t)[0])

    def qd(self, t):
        s, sd, _ = self._law(t)
        return self.path(s, 1) * (sd / self.time_scale)[:, None]

    def qdd(self, t):
        s, sd, sdd = self._law(t)
        lam2 = self.time_scale ** 2
        return (self.path(s, 2) * (sd * sd)[:, None] + self.path(s, 1) * sdd[:, None]) / lam2

    def grid(self, dt: float) -> np.ndarray:
        """Times (s): a uniform ``dt`` grid plus both sides of every toppra grid point (where the
        path acceleration switches), so peaks of |qdd| are not missed."""
        knots = self.t_grid * self.time_scale
        uniform = np.linspace(0.0, self.duration, max(2, int(np.ceil(self.duration / dt)) + 1))
        return np.unique(np.clip(np.r_[uniform, knots, knots - 1e-9], 0.0, self.duration))

    def peak_ratios(self, v_max, a_max, dt: float = 1e-3) -> tuple[float, float]:
        """Peak |qd| / v_max and |qdd| / a_max on :meth:`grid`."""
        return self.limits(v_max, a_max, None, None, dt)[:2]

    def limits(self, v_max, a_max, lower, upper, dt: float = 1e-3) -> tuple[float, float, bool]:
        """``(peak |qd| / v_max, peak |qdd| / a_max, q within [lower, upper] (1e-9 rad))`` on
        :meth:`grid` (no position bounds when ``lower`` / ``upper`` are None), in one compiled
        pass that evaluates the law and the spline at each time."""
        inf = np.full(len(v_max), np.inf)
        return _limit_peaks(self.path._ss, self.path._c, self.s, self.sd, self.sdd, self.t_grid, self.time_scale, dt,
                            np.asarray(v_max, float), np.asarray(a_max, float),
                            -inf if lower is None else np.asarray(lower, float), inf if upper is None else np.asarray(upper, float))


@njit(cache=True)
def _limit_peaks(x, c, s_grid, sd, sdd, t_grid, lam, dt, v_max, a_max, lower, upper):
    """See :meth:`TimedPath.limits`: the times of :meth:`TimedPath.grid` (a uniform ``dt`` grid and
    both sides of every grid point of the law), unsorted; the spline of knots ``x`` and
    coefficients ``c`` (:class:`Spline`)."""
    T = t_grid[-1]
    duration = T * lam
    n_uniform = max(2, int(np.ceil(duration / dt)) + 1)
    m, last, d = s_grid.shape[0], x.shape[0] - 2, c.shape[2]
    v_peak, a_peak, inside = 0.0, 0.0, True
    for i in range(n_uniform + 2 * m):
        if i < n_uniform:
            t = duration * i / (n_uniform - 1)
        else:
            t = min(max(t_grid[(i - n_uniform) // 2] * lam - (1e-9 if (i - n_uniform) % 2 else 0.0), 0.0), duration)
        tau = min(max(t / lam, 0.0), T)
        k = min(max(np.searchsorted(t_grid, tau, side="right") - 1, 0), m - 2)
        h = tau - t_grid[k]
        s = min(s_grid[k] + sd[k] * h + 0.5 * sdd[k] * h * h, s_grid[m - 1])
        sdot, sddot = sd[k] + sdd[k] * h, sdd[k]
        kk = min(max(np.searchsorted(x, s, side="right") - 1, 0), last)
        u = s - x[kk]
        for j in range(d):
            q = c[0, kk, j] + u * (c[1, kk, j] + u * (c[2, kk, j] + u * c[3, kk, j]))
            d1 = c[1, kk, j] + u * (2.0 * c[2, kk, j] + 3.0 * u * c[3, kk, j])
            d2 = 2.0 * c[2, kk, j] + 6.0 * u * c[3, kk, j]
            v_peak = max(v_peak, abs(d1 * sdot / lam) / v_max[j])
            a_peak = max(a_peak, abs((d2 * sdot * sdot + d1 * sddot) / (lam * lam)) / a_max[j])
            if q < lower[j] - 1e-9 or q > upper[j] + 1e-9:
                inside = False
    return v_peak, a_peak, inside


_CONSTRAINTS: dict = {}


def _constraints(v_max: np.ndarray, a_max: np.ndarray) -> list:
    """toppra's joint velocity and acceleration constraints, built once per set of limits."""
    key = (tuple(v_max), tuple(a_max))
    if key not in _CONSTRAINTS:
        _CONSTRAINTS[key] = [constraint.JointVelocityConstraint(np.stack([-v_max, v_max], axis=1)),
                             constraint.JointAccelerationConstraint(np.stack([-a_max, a_max], axis=1))]
    return _CONSTRAINTS[key]


@njit(cache=True)
def _not_a_knot_slopes(x, y):
    """Slopes (n, d) at the knots ``x`` (n >= 4,) of the not-a-knot cubic spline through ``y``
    (n, d): continuity of the second derivative at every inner knot, of the third at the second
    and the second-to-last (a tridiagonal system, solved by elimination)."""
    n, d = y.shape
    h = x[1:] - x[:-1]
    delta = (y[1:] - y[:-1]) / h.reshape(-1, 1)
    lower, diag, upper = np.zeros(n), np.zeros(n), np.zeros(n)
    rhs = np.zeros((n, d))
    diag[0], upper[0] = h[1], h[0] + h[1]
    rhs[0] = ((h[0] + 2.0 * (h[0] + h[1])) * h[1] * delta[0] + h[0] ** 2 * delta[1]) / (h[0] + h[1])
    for i in range(1, n - 1):
        lower[i], diag[i], upper[i] = h[i], 2.0 * (h[i - 1] + h[i]), h[i - 1]
        rhs[i] = 3.0 * (h[i] * delta[i - 1] + h[i - 1] * delta[i])
    lower[n - 1], diag[n - 1] = h[n - 2] + h[n - 3], h[n - 3]
    rhs[n - 1] = (h[n - 2] ** 2 * delta[n - 3]
                  + (2.0 * (h[n - 3] + h[n - 2]) + h[n - 2]) * h[n - 3] * delta[n - 2]) / (h[n - 3] + h[n - 2])
    for i in range(1, n):  # forward elimination
        w = lower[i] / diag[i - 1]
        diag[i] -= w * upper[i - 1]
        rhs[i] -= w * rhs[i - 1]
    m = np.empty((n, d))
    m[n - 1] = rhs[n - 1] / diag[n - 1]
    for i in range(n - 2, -1, -1):
        m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i]
    return m


@njit(cache=True)
def _evaluate(x, c, s, order):
    """Derivative ``order`` (0-2) at ``s`` (m,) of the piecewise cubic with knots ``x`` (n,) and
    coefficients ``c`` (4, n - 1, d) (powers of s - x_k); outside the knots the end pieces go on."""
    m, d = s.shape[0], c.shape[2]
    out = np.empty((m, d))
    last = x.shape[0] - 2
    for i in range(m):
        k = min(max(np.searchsorted(x, s[i], side="right") - 1, 0), last)
        t = s[i] - x[k]
        for j in range(d):
            if order == 0:
                out[i, j] = c[0, k, j] + t * (c[1, k, j] + t * (c[2, k, j] + t * c[3, k, j]))
            elif order == 1:
                out[i, j] = c[1, k, j] + t * (2.0 * c[2, k, j] + 3.0 * t * c[3, k, j])
            else:
                out[i, j] = 2.0 * c[2, k, j] + 6.0 * t * c[3, k, j]
    return out


class Spline(AbstractGeometricPath):
    """The not-a-knot cubic spline through waypoints (n >= 2, d) at increasing parameters ``ss``
    (n,), with toppra's path interface (``path(s, order)``, order 0-2): the spline that toppra's
    ``SplineInterpolator`` builds with scipy (three points: the parabola; two: the line), its
    coefficients from one compiled tridiagonal solve instead of scipy's general banded solver and
    three polynomial objects (about 1 ms per path)."""

    def __init__(self, ss: np.ndarray, waypoints: np.ndarray):
        x, y = np.asarray(ss, float), np.asarray(waypoints, float)
        if len(x) < 2 or len(x) != len(y) or np.any(np.diff(x) <= 0.0):
            raise ValueError(f"a spline needs >= 2 waypoints at increasing parameters, got ss={x}")
        h = np.diff(x)[:, None]
        delta = np.diff(y, axis=0) / h
        if len(x) == 2:
            m = np.vstack([delta, delta])
        elif len(x) == 3:  # the parabola through the three points
            c2 = (delta[1] - delta[0]) / (x[2] - x[0])
            m = np.vstack([delta[0] - c2 * h[0], delta[0] + c2 * h[0], delta[1] + c2 * h[1]])
        else:
            m = _not_a_knot_slopes(x, y)
        # per interval k: y_k + t (m_k + t (c2_k + t c3_k)), t = s - x_k
        self._c = np.ascontiguousarray(np.stack([y[:-1], m[:-1], (3.0 * delta - 2.0 * m[:-1] - m[1:]) / h,
                                                 (m[:-1] + m[1:] - 2.0 * delta) / (h * h)]))
        self._ss, self._wp = x, y

    def __call__(self, path_positions, order: int = 0):
        if order not in (0, 1, 2):
            raise ValueError(f"Invalid order {order}")
        s = np.asarray(path_positions, float)
        out = _evaluate(self._ss, self._c, np.atleast_1d(s).ravel(), order)
        return out[0] if s.ndim == 0 else out

    @property
    def dof(self) -> int:
        return self._wp.shape[1]

    @property
    def path_interval(self):
        return np.array([self._ss[0], self._ss[-1]])

    @property
    def waypoints(self):
        return self._ss, self._wp


def line_optimal(a, b, v_max, a_max) -> TimedPath:
    """The time-optimal rest-to-rest law along the straight joint-space line ``a`` -> ``b`` (6,)
    under |qd| <= ``FIT`` v_max and |qdd| <= ``FIT`` a_max: full path acceleration, cruise at the
    speed the tightest joint allows (if reached), full deceleration."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    delta = np.abs(b - a)
    moving = delta > 0.0
    sd_max = FIT * float(np.min(np.asarray(v_max, float)[moving] / delta[moving]))
    sdd_max = FIT * float(np.min(np.asarray(a_max, float)[moving] / delta[moving]))
    ramp = sd_max ** 2 / (2.0 * sdd_max)  # path length to reach sd_max
    if ramp >= 0.5:  # triangle: turn around halfway
        s_grid, sd_grid = np.array([0.0, 0.5, 1.0]), np.array([0.0, np.sqrt(sdd_max), 0.0])
    else:
        s_grid, sd_grid = np.array([0.0, ramp, 1.0 - ramp, 1.0]), np.array([0.0, sd_max, sd_max, 0.0])
    return TimedPath(Spline(np.array([0.0, 1.0]), np.stack([a, b])), s_grid, sd_grid, np.stack([a, b]))


def densify(waypoints: np.ndarray, max_step_m: float = 0.15) -> np.ndarray:
    """Waypoints with extra points on long straight joint-space edges, so a spline hugs them."""
    wp = np.asarray(waypoints, float)
    parts = np.maximum(1, np.ceil(np.abs(np.diff(wp, axis=0)) @ LEVER_M / max_step_m)).astype(np.int64)
    if np.all(parts == 1):
        return wp
    edge = np.repeat(np.arange(len(parts)), parts)
    fraction = (np.arange(int(parts.sum())) - np.repeat(np.cumsum(parts) - parts, parts) + 1) / np.repeat(parts, parts)
    return np.vstack([wp[:1], wp[edge] + (wp[edge + 1] - wp[edge]) * fraction[:, None]])


def time_optimal(waypoints, v_max, a_max, *, gridpoints: int | None = None) -> TimedPath | None:
    """Rest-to-rest time-optimal trajectory through ``waypoints`` (n, 6); None if toppra fails.
    Waypoints on one straight line (in order) get :func:`line_optimal` unless ``gridpoints``
    asks for toppra."""
    wp = np.asarray(waypoints, float)
    wp = wp[np.r_[True, np.abs(np.diff(wp, axis=0)).max(axis=1) > 1e-9]]
    if len(wp) < 2:
        return None
    v_max, a_max = np.asarray(v_max, float), np.asarray(a_max, float)
    direction = (wp[-1] - wp[0]) / np.linalg.norm(wp[-1] - wp[0])
    off_line = wp - wp[0] - np.outer((wp - wp[0]) @ direction, direction)
    along = (wp - wp[0]) @ direction
    if not gridpoints and np.abs(off_line).max() < 1e-9 and np.all(np.diff(along) > 0):
        return line_optimal(wp[0], wp[-1], v_max, a_max)  # a straight line, travelled one way
    chord = np.r_[0.0, np.cumsum(np.abs(np.diff(wp, axis=0)) @ LEVER_M)]
    ss = chord / chord[-1]
    path = Spline(ss, wp)  # not-a-knot: collinear waypoints stay a straight line
    grid = np.linspace(0.0, 1.0, gridpoints) if gridpoints else knot_grid(ss)
    sd = rest_to_rest_speeds(algo.TOPPRA(_constraints(v_max, a_max), path, gridpoints=grid))
    if sd is None or np.any(~np.isfinite(sd)) or np.any(sd[1:-1] <= 0):
        return None
    timed = TimedPath(path, grid, np.maximum(sd, 0.0), wp)
    # a uniform time scale lam divides |qd| by lam and |qdd| by lam^2 at every path point: one
    # measurement of the unscaled law's peaks gives the scale
    v_ratio, a_ratio = timed.peak_ratios(v_max, a_max, dt=PEAK_DT_S)
    grow = max(v_ratio / FIT, np.sqrt(a_ratio / FIT))
    if grow > 1.0:
        timed = TimedPath(path, grid, np.maximum(sd, 0.0), wp, time_scale=grow * 1.001)
    return timed


def rest_to_rest_speeds(instance: algo.TOPPRA) -> np.ndarray | None:
    """Path speeds sd (N + 1,) at ``instance``'s grid points from rest to rest, or None where
    toppra's ``compute_parameterization(0, 0)`` fails: the same two passes over its solver
    wrapper's stage LPs (the controllable sets backwards, the greedy highest speed forwards, with
    its guards against round-off), without its per-stage array allocations and checks, which
    cost four times the LPs (83 us a stage against 15 us)."""
    solver = instance.solver_wrapper
    n = solver.get_no_stages()
    deltas = [float(d) for d in solver.get_deltas()]
    upper, lower = np.array([1e-9, -1.0]), np.array([-1e-9, 1.0])
    solve, nan = solver.solve_stagewise_optim, np.nan
    K = [(0.0, 0.0)] * (n + 1)  # controllable squared speeds (low, high) at each grid point
    solver.setup_solver()
    for i in range(n - 1, -1, -1):
        low, high = K[i + 1]
        x_high = solve(i, None, upper, nan, nan, low, high)[1]
        x_low = solve(i, None, lower, nan, nan, low, high)[1]
        if x_low != x_low or x_high != x_high:  # NaN: not controllable
            solver.close_solver()
            return None
        K[i] = (max(x_low, 0.0), x_high)
    solver.close_solver()
    if K[0][0] > SMALL or K[0][1] < -SMALL:  # rest is not controllable at the start
        return None
    xs = [0.0] * (n + 1)
    g = np.array([0.0, -1.0])
    solver.setup_solver()
    i, tries = 0, 0
    while i < n:
        g[0] = -2.0 * deltas[i]
        low, high = K[i + 1]
        u = solve(i, None, g, xs[i], xs[i], low, high)[0]
        if u != u:  # the next set is just out of reach by round-off: start slightly slower
            if tries >= MAX_TRIES:
                solver.close_solver()
                return None
            xs[i] = max(xs[i] - TINY, 0.999 * xs[i])
            tries += 1
            continue
        tries = 0
        x_next = xs[i] + 2.0 * deltas[i] * u
        x_next = max(x_next - TINY, 0.9999 * x_next)
        xs[i + 1] = min(high, max(low, x_next))
        i += 1
    solver.close_solver()
    return np.sqrt(np.array(xs))


def knot_grid(ss: np.ndarray, per_interval: int = GRID_PER_KNOT, at_least: int = 8) -> np.ndarray:
    """toppra's grid in the path parameter: every waypoint's ``ss`` (a cubic spline's second
    derivative is linear between knots, so its peaks are at them) and ``per_interval - 1``
    points evenly between consecutive ones; uniform points added up to ``at_least``."""
    ss = np.asarray(ss, float)
    fill = np.linspace(ss[0], ss[-1], max(at_least - len(ss), 0) + 2) if len(ss) < at_least else ss[:0]
    between = [ss[:-1] + np.diff(ss) * (k / per_interval) for k in range(1, per_interval)]
    return np.unique(np.concatenate([ss, fill, *between]))
