"""Forward and closed-form inverse kinematics of UR-class arms (base_link -> flange).

The DH lengths are an ``ArmDH`` (default ``UR10E``, those of
``robot_models/arm/ur10e_suction.urdf``; ``UR20`` for ``ur20_suction.urdf``); each URDF is
built so that Drake's forward kinematics equals :func:`forward` with its parameters exactly.
Poses are 4x4 homogeneous matrices in the arm's base frame, metres and radians. :class:`LevelSubspace` holds this arm's
tool-down configurations (q5 and q2 + q3 + q4 fixed), where carries are planned.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

D1, A2, A3, D4, D5, D6 = 0.1807, -0.6127, -0.57155, 0.17415, 0.11985, 0.11655
DH_D = np.array([D1, 0.0, 0.0, D4, D5, D6])
DH_A = np.array([0.0, A2, A3, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])


@dataclass(frozen=True)
class ArmDH:
    """DH lengths (m) of a UR-class arm; the twists are always ``DH_ALPHA``."""

    d1: float
    a2: float
    a3: float
    d4: float
    d5: float
    d6: float

    @property
    def d(self) -> np.ndarray:
        return np.array([self.d1, 0.0, 0.0, self.d4, self.d5, self.d6])

    @property
    def a(self) -> np.ndarray:
        return np.array([0.0, self.a2, self.a3, 0.0, 0.0, 0.0])


UR10E = ArmDH(D1, A2, A3, D4, D5, D6)
UR20 = ArmDH(0.2363, -0.8620, -0.7287, 0.2010, 0.1593, 0.1543)  # vendor's published DH parameters


def _dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def forward(q, dh: ArmDH = UR10E) -> np.ndarray:
    """Flange pose (4x4) in the base frame for joint angles ``q`` (6,)."""
    T = np.eye(4)
    d, a = dh.d, dh.a
    for i in range(6):
        T = T @ _dh(q[i], d[i], a[i], DH_ALPHA[i])
    return T


def inverse(T_base_flange: np.ndarray, dh: ArmDH = UR10E) -> np.ndarray:
    """All closed-form solutions (n, 6), n <= 8, angles wrapped to (-pi, pi].

    Empty (0, 6) when the pose is out of reach. Singular wrist configurations
    (|sin q5| ~ 0) get q6 = 0.
    """
    sols = inverse_branches(T_base_flange, dh)
    return sols[~np.isnan(sols[:, 0])]


def inverse_branches(T_base_flange: np.ndarray, dh: ArmDH = UR10E) -> np.ndarray:
    """The 8 closed-form branches (8, 6), NaN rows where a branch has no solution.

    Branch b = 4 * shoulder + 2 * wrist + elbow keeps its meaning along a continuous
    motion away from singularities, so the same b traces a straight tool line.
    """
    D1, A2, A3, D4, D5, D6 = dh.d1, dh.a2, dh.a3, dh.d4, dh.d5, dh.d6
    T = np.asarray(T_base_flange, float)
    out = np.full((8, 6), np.nan)
    p06, z6 = T[:3, 3], T[:3, 2]
    p05 = p06 - D6 * z6
    r = np.hypot(p05[0], p05[1])
    if r < abs(D4) + 1e-12:
        return out
    psi = np.arctan2(p05[1], p05[0])
    phi = np.arcsin(np.clip(D4 / r, -1.0, 1.0))
    for i1, q1 in enumerate((psi + phi, psi + np.pi - phi)):
        s1, c1 = np.sin(q1), np.cos(q1)
        z1 = np.array([s1, -c1, 0.0])  # joint-2 axis in the base frame
        c5 = (p06 @ z1 - D4) / D6
        if abs(c5) > 1.0 + 1e-9:
            continue
        c5 = float(np.clip(c5, -1.0, 1.0))
        v = T[:3, :3].T @ z1  # joint-2 axis seen from the flange: (s5 c6, -s5 s6, c5)
        for i5, q5 in enumerate((np.arccos(c5), -np.arccos(c5))):
            s5 = np.sin(q5)
            q6 = 0.0 if abs(s5) < 1e-10 else np.arctan2(-v[1] / s5, v[0] / s5)
            T01 = _dh(q1, D1, 0.0, np.pi / 2)
            T45 = _dh(q5, D5, 0.0, -np.pi / 2)
            T56 = _dh(q6, D6, 0.0, 0.0)
            T14 = np.linalg.solve(T01, T) @ np.linalg.inv(T45 @ T56)
            x, y = T14[0, 3], T14[1, 3]
            c3 = (x * x + y * y - A2 * A2 - A3 * A3) / (2 * A2 * A3)
            if abs(c3) > 1.0 + 1e-9:
                continue
            c3 = float(np.clip(c3, -1.0, 1.0))
            for i3, q3 in enumerate((np.arccos(c3), -np.arccos(c3))):
                q2 = np.arctan2(y, x) - np.arctan2(A3 * np.sin(q3), A2 + A3 * np.cos(q3))
                q234 = np.arctan2(T14[1, 0], T14[0, 0])
                out[4 * i1 + 2 * i5 + i3] = wrap(np.array([q1, q2, q3, q234 - q2 - q3, q5, q6]))
    return out


def wrap(q: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(q), 2 * np.pi)


def nearest_equivalent(q: np.ndarray, q_ref: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
    """The 2 pi shift of each joint of ``q`` nearest ``q_ref`` inside ``[lower, upper]``, or None."""
    out = q_ref + wrap(np.asarray(q) - q_ref)
    for i in range(len(out)):
        if out[i] > upper[i]:
            out[i] -= 2 * np.pi
        elif out[i] < lower[i]:
            out[i] += 2 * np.pi
        if not lower[i] - 1e-12 <= out[i] <= upper[i] + 1e-12:
            return None
    return out


def inverse_branches_many(T_base_flange: np.ndarray, dh: ArmDH = UR10E) -> np.ndarray:
    """:func:`inverse_branches` for many poses at once: (n, 4, 4) -> (n, 8, 6), NaN where none."""
    T = np.ascontiguousarray(np.asarray(T_base_flange, float).reshape(-1, 4, 4))
    return _inverse_branches_many(T, dh.d1, dh.a2, dh.a3, dh.d4, dh.d5, dh.d6)


@njit(cache=True)
def _inverse_branches_many(T, D1, A2, A3, D4, D5, D6):
    """The closed form of :func:`inverse_branches`, pose by pose (rigid inverses written out)."""
    n = T.shape[0]
    out = np.full((n, 8, 6), np.nan)
    two_pi = 2.0 * np.pi
    for k in range(n):
        R = T[k, :3, :3]
        p06 = T[k, :3, 3]
        p05x, p05y = p06[0] - D6 * R[0, 2], p06[1] - D6 * R[1, 2]
        r = np.hypot(p05x, p05y)
        if r < abs(D4) + 1e-12:
            continue
        psi = np.arctan2(p05y, p05x)
        phi = np.arcsin(min(max(D4 / r, -1.0), 1.0))
        for i1 in range(2):
            q1 = psi + phi if i1 == 0 else psi + np.pi - phi
            s1, c1 = np.sin(q1), np.cos(q1)
            c5 = (p06[0] * s1 - p06[1] * c1 - D4) / D6
            if abs(c5) > 1.0 + 1e-9:
                continue
            c5 = min(max(c5, -1.0), 1.0)
            vx = R[0, 0] * s1 - R[1, 0] * c1  # joint-2 axis seen from the flange: (s5 c6, -s5 s6, c5)
            vy = R[0, 1] * s1 - R[1, 1] * c1
            # A = T01^-1 T (T01 = dh(q1, D1, 0, pi/2): rows (c1, s1, 0), (0, 0, 1), (s1, -c1, 0), offset d1 z)
            A = np.empty((3, 4))
            for v in range(4):
                t0, t1, t2 = T[k, 0, v], T[k, 1, v], T[k, 2, v]
                if v == 3:
                    t2 = t2 - D1
                A[0, v] = c1 * t0 + s1 * t1
                A[1, v] = t2
                A[2, v] = s1 * t0 - c1 * t1
            for i5 in range(2):
                q5 = np.arccos(c5) if i5 == 0 else -np.arccos(c5)
                s5 = np.sin(q5)
                q6 = 0.0 if abs(s5) < 1e-10 else np.arctan2(-vy / s5, vx / s5)
                # B = T45 T56 (dh(q5, D5, 0, -pi/2) dh(q6, D6, 0, 0)); T14 = A B^-1
                c6, s6 = np.cos(q6), np.sin(q6)
                cq5 = np.cos(q5)
                B = np.array([[cq5 * c6, -cq5 * s6, -s5, -s5 * D6],
                              [s5 * c6, -s5 * s6, cq5, cq5 * D6],
                              [-s6, -c6, 0.0, D5]])
                # B^-1 = [B_R^T, -B_R^T b]: T14[u, v] = sum_w A[u, w] B_R[v, w] (v < 3); T14[u, 3] = A[u, 3] - sum_v T14[u, v] b_v
                T14 = np.empty((3, 4))
                for u in range(3):
                    for v in range(3):
                        T14[u, v] = A[u, 0] * B[v, 0] + A[u, 1] * B[v, 1] + A[u, 2] * B[v, 2]
                    T14[u, 3] = A[u, 3] - (T14[u, 0] * B[0, 3] + T14[u, 1] * B[1, 3] + T14[u, 2] * B[2, 3])
                x, y = T14[0, 3], T14[1, 3]
                c3 = (x * x + y * y - A2 * A2 - A3 * A3) / (2 * A2 * A3)
                if abs(c3) > 1.0 + 1e-9:
                    continue
                c3 = min(max(c3, -1.0), 1.0)
                q234 = np.arctan2(T14[1, 0], T14[0, 0])
                for i3 in range(2):
                    q3 = np.arccos(c3) if i3 == 0 else -np.arccos(c3)
                    q2 = np.arctan2(y, x) - np.arctan2(A3 * np.sin(q3), A2 + A3 * np.cos(q3))
                    b = 4 * i1 + 2 * i5 + i3
                    sol = (q1, q2, q3, q234 - q2 - q3, q5, q6)
                    for j in range(6):
                        out[k, b, j] = np.pi - ((np.pi - sol[j]) % two_pi)
    return out


def _dh_many(theta: np.ndarray, d: float, a: float, alpha: float) -> np.ndarray:
    theta = np.asarray(theta, float)
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    M = np.zeros(theta.shape + (4, 4))
    M[..., 0, 0], M[..., 0, 1], M[..., 0, 2], M[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    M[..., 1, 0], M[..., 1, 1], M[..., 1, 2], M[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    M[..., 2, 1], M[..., 2, 2], M[..., 2, 3] = sa, ca, d
    M[..., 3, 3] = 1.0
    return M


def nearest_equivalent_many(q: np.ndarray, q_ref: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """:func:`nearest_equivalent` row by row: (n, 6) -> (n, 6), NaN rows where no shift fits the limits."""
    out = q_ref + wrap(np.asarray(q) - q_ref)
    out = np.where(out > upper, out - 2 * np.pi, out)
    out = np.where(out < lower, out + 2 * np.pi, out)
    bad = np.any((out < lower - 1e-12) | (out > upper + 1e-12) | np.isnan(out), axis=-1)
    out[bad] = np.nan
    return out


def forward_many(q: np.ndarray, dh: ArmDH = UR10E) -> np.ndarray:
    """:func:`forward` for many configurations: (n, 6) -> (n, 4, 4) flange poses in the base frame."""
    q = np.atleast_2d(np.asarray(q, float))
    d, a = dh.d, dh.a
    T = _dh_many(q[:, 0], d[0], a[0], DH_ALPHA[0])
    for i in range(1, 6):
        T = T @ _dh_many(q[:, i], d[i], a[i], DH_ALPHA[i])
    return T


# -- the tool-down ("level") subspace ----------------------------------------------------
# Joints 2, 3 and 4 are parallel and perpendicular to joint 1, so the flange orientation is
# Rz(q1) R(q2 + q3 + q4) R(q5) Rz(q6): with q5 and q2 + q3 + q4 held, the flange z axis is
# fixed in the base frame while q1, q2, q3, q6 move. The set is affine, so straight joint
# edges and splines through its points stay in it.
LEVEL_FREE_JOINTS = (0, 1, 2, 5)


@dataclass(frozen=True)
class LevelSubspace:
    """Configurations with ``q5 == q5`` and ``q2 + q3 + q4 == s234`` (exact values, 2 pi shifts
    included): the flange keeps one orientation up to a turn about the base z axis.

    Coordinates ``x = (q1, q2, q3, q6)`` (n, 4) rad; q4 and q5 are implied.
    """

    q5: float
    s234: float

    def full(self, x) -> np.ndarray:
        """(n, 4) -> (n, 6) configurations."""
        x = np.atleast_2d(np.asarray(x, float))
        q = np.empty((len(x), 6))
        q[:, LEVEL_FREE_JOINTS] = x
        q[:, 3] = self.s234 - x[:, 1] - x[:, 2]
        q[:, 4] = self.q5
        return q

    def reduce(self, q) -> np.ndarray:
        """(n, 6) -> (n, 4) coordinates (q4, q5 dropped; see :meth:`offset`)."""
        return np.atleast_2d(np.asarray(q, float))[:, LEVEL_FREE_JOINTS]

    def project(self, q) -> np.ndarray:
        """(n, 6) -> (n, 6): q4 and q5 reset to the subspace."""
        return self.full(self.reduce(q))

    def offset(self, q) -> float:
        """Largest |q5 - q5| or |q2 + q3 + q4 - s234| (rad) over configurations (n, 6)."""
        q = np.atleast_2d(np.asarray(q, float))
        return float(max(np.abs(q[:, 4] - self.q5).max(), np.abs(q[:, 1:4].sum(axis=1) - self.s234).max()))


def level_subspace(q) -> LevelSubspace:
    """The level subspace through configuration ``q`` (6,) (the wrist branch and 2 pi shifts of ``q``)."""
    q = np.asarray(q, float)
    return LevelSubspace(float(q[4]), float(q[1] + q[2] + q[3]))


def tool_axis_tilt(q, R_WBase: np.ndarray) -> np.ndarray:
    """Angle (rad) between the flange z axis and world -z, per configuration (n, 6) -> (n,);
    ``R_WBase`` (3, 3) is the arm base's orientation in the world (the flange orientation
    depends on the twists only, the same for every ``ArmDH``)."""
    z_W = forward_many(q)[:, :3, 2] @ np.asarray(R_WBase, float).T
    return np.arctan2(np.hypot(z_W[:, 0], z_W[:, 1]), -z_W[:, 2])
