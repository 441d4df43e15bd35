"""Lower bounds on the distances between the cell's convex collision shapes, by separating axes.

Boxes, cylinders, capsules and spheres have closed-form support functions: along a unit
direction n a shape centred at c reaches c . n +- e(n) with
- box (half extents h, axes R): e = sum_k h_k |R_k . n|;
- capsule (radius r, half length L, axis a): e = L |a . n| + r (a sphere: L = 0);
- cylinder: e = L |a . n| + r sqrt(1 - (a . n)^2).
For any n the gap between the two shapes' intervals along n is a lower bound on their distance
(convex sets at distance d are separated by at most d along every direction), and the slab
between the intervals is a separating plane with that gap. :func:`pair_gap` takes the largest
gap over candidate directions: the world axes, the shapes' own axes, their cross products and
the direction between the closest points of the shapes' cores (segment, point or box) found by
alternating projections; for boxes side by side, a box above a cylinder or two capsules it is
the distance itself. :func:`clearance_bounds` applies it per arm body at one configuration, as
:meth:`~tamp.motion.collision.CellCollisionChecker.clearance` needs it, with world-axis
bounding boxes to skip pairs that cannot lower a bound. :func:`configs_apart` decides collision
checks with it and with upper bounds (the depth of a point of one shape inside the other, two
boxes' overlap on all 15 axes), leaving the rest to Drake's check.
"""
from __future__ import annotations

import numpy as np
from numba import njit

BOX, CAPSULE, CYLINDER = 0, 1, 2


@njit(cache=True, inline="always")
def _extent(kind, dim, R, n0, n1, n2):
    """Half width of a shape (``kind``, ``dim``, axes ``R`` (3, 3)) along the unit (n0, n1, n2)."""
    if kind == BOX:
        return (dim[0] * abs(R[0, 0] * n0 + R[1, 0] * n1 + R[2, 0] * n2)
                + dim[1] * abs(R[0, 1] * n0 + R[1, 1] * n1 + R[2, 1] * n2)
                + dim[2] * abs(R[0, 2] * n0 + R[1, 2] * n1 + R[2, 2] * n2))
    along = R[0, 2] * n0 + R[1, 2] * n1 + R[2, 2] * n2
    if kind == CAPSULE:
        return dim[1] * abs(along) + dim[0]
    return dim[1] * abs(along) + dim[0] * np.sqrt(max(1.0 - along * along, 0.0))


@njit(cache=True, inline="always")
def _project(kind, dim, X, p, out):
    """The point of a shape's core nearest ``p`` into ``out``: the box itself, or the segment of a
    capsule or cylinder (``X`` (3, 4): axes and centre)."""
    if kind == BOX:
        for u in range(3):
            out[u] = X[u, 3]
        for k in range(3):
            t = X[0, k] * (p[0] - X[0, 3]) + X[1, k] * (p[1] - X[1, 3]) + X[2, k] * (p[2] - X[2, 3])
            t = min(max(t, -dim[k]), dim[k])
            for u in range(3):
                out[u] += t * X[u, k]
    else:
        t = X[0, 2] * (p[0] - X[0, 3]) + X[1, 2] * (p[1] - X[1, 3]) + X[2, 2] * (p[2] - X[2, 3])
        t = min(max(t, -dim[1]), dim[1])
        for u in range(3):
            out[u] = X[u, 3] + t * X[u, 2]


@njit(cache=True, inline="always")
def _towards(kind, dim, X, p, target):
    """Move the core point ``p`` of a capsule or cylinder (``X``: axes and centre) within the shape
    towards ``target``: by the radius, along the direction to it (a capsule) or across the axis
    (a cylinder); a box's core is the box."""
    if kind == BOX:
        return
    d0, d1, d2 = target[0] - p[0], target[1] - p[1], target[2] - p[2]
    if kind == CYLINDER:
        along = X[0, 2] * d0 + X[1, 2] * d1 + X[2, 2] * d2
        d0, d1, d2 = d0 - along * X[0, 2], d1 - along * X[1, 2], d2 - along * X[2, 2]
    norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if norm > 1e-12:
        step = min(dim[0], norm) / norm
        p[0], p[1], p[2] = p[0] + step * d0, p[1] + step * d1, p[2] + step * d2


@njit(cache=True, inline="always")
def _depth(kind, dim, X, p):
    """How deep the point ``p`` lies inside a shape (``X``: axes and centre; <= 0: not inside)."""
    l0 = X[0, 0] * (p[0] - X[0, 3]) + X[1, 0] * (p[1] - X[1, 3]) + X[2, 0] * (p[2] - X[2, 3])
    l1 = X[0, 1] * (p[0] - X[0, 3]) + X[1, 1] * (p[1] - X[1, 3]) + X[2, 1] * (p[2] - X[2, 3])
    l2 = X[0, 2] * (p[0] - X[0, 3]) + X[1, 2] * (p[1] - X[1, 3]) + X[2, 2] * (p[2] - X[2, 3])
    if kind == BOX:
        return min(dim[0] - abs(l0), dim[1] - abs(l1), dim[2] - abs(l2))
    radial = np.sqrt(l0 * l0 + l1 * l1)
    if kind == CYLINDER:
        return min(dim[0] - radial, dim[1] - abs(l2))
    beyond = max(abs(l2) - dim[1], 0.0)  # a capsule: from its segment
    return dim[0] - np.sqrt(radial * radial + beyond * beyond)


@njit(cache=True)
def pair_gap(XA, kA, dA, XB, kB, dB, normal, upper=None):
    """A lower bound (m) on the distance between shape A and shape B (``X`` (3, 4) world axes and
    centre, ``kind``, ``dim``: box half extents, or (radius, half length, 0)); ``normal`` (3,)
    receives the unit direction it was found along, pointing from B to A (<= 0: they may touch),
    ``upper`` (1,) an upper bound (negative: they overlap) unless None."""
    axes = np.empty((24, 3))
    m = 0
    for u in range(3):  # world axes
        axes[m, :] = 0.0
        axes[m, u] = 1.0
        m += 1
    own_a, own_b = (3 if kA == BOX else 1), (3 if kB == BOX else 1)
    start_a = m
    for k in range(3 - own_a, 3):  # a box's three axes, a cylinder's or capsule's one (z)
        axes[m, 0], axes[m, 1], axes[m, 2] = XA[0, k], XA[1, k], XA[2, k]
        m += 1
    start_b = m
    for k in range(3 - own_b, 3):
        axes[m, 0], axes[m, 1], axes[m, 2] = XB[0, k], XB[1, k], XB[2, k]
        m += 1
    for i in range(start_a, start_b):
        for j in range(start_b, start_b + own_b):
            c0 = axes[i, 1] * axes[j, 2] - axes[i, 2] * axes[j, 1]
            c1 = axes[i, 2] * axes[j, 0] - axes[i, 0] * axes[j, 2]
            c2 = axes[i, 0] * axes[j, 1] - axes[i, 1] * axes[j, 0]
            norm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            if norm > 1e-6:
                axes[m, 0], axes[m, 1], axes[m, 2] = c0 / norm, c1 / norm, c2 / norm
                m += 1
    # the closest points of the cores, by alternating projections from A's centre
    pa, pb = np.empty(3), np.empty(3)
    for u in range(3):
        pa[u] = XA[u, 3]
    for _ in range(8):
        _project(kB, dB, XB, pa, pb)
        _project(kA, dA, XA, pb, pa)
    d0, d1, d2 = pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]
    norm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if norm > 1e-9:
        axes[m, 0], axes[m, 1], axes[m, 2] = d0 / norm, d1 / norm, d2 / norm
        m += 1
    # an upper bound on the signed distance: minus the depth of a point of one shape inside the
    # other (the core points, the centres), else the distance between the core points, each
    # moved within its shape towards the other
    if upper is not None:
        depth = max(_depth(kB, dB, XB, pa), _depth(kA, dA, XA, pb), _depth(kB, dB, XB, XA[:, 3]),
                    _depth(kA, dA, XA, XB[:, 3]))
        _towards(kA, dA, XA, pa, pb)
        _towards(kB, dB, XB, pb, pa)
        upper[0] = -depth if depth > 0.0 else np.sqrt((pa[0] - pb[0]) ** 2 + (pa[1] - pb[1]) ** 2 + (pa[2] - pb[2]) ** 2)
    best = -np.inf
    RA, RB = XA[:, :3], XB[:, :3]
    for i in range(m):
        n0, n1, n2 = axes[i, 0], axes[i, 1], axes[i, 2]
        apart = (XA[0, 3] - XB[0, 3]) * n0 + (XA[1, 3] - XB[1, 3]) * n1 + (XA[2, 3] - XB[2, 3]) * n2
        gap = abs(apart) - _extent(kA, dA, RA, n0, n1, n2) - _extent(kB, dB, RB, n0, n1, n2)
        if gap > best:
            best = gap
            sign = 1.0 if apart >= 0.0 else -1.0
            normal[0], normal[1], normal[2] = sign * n0, sign * n1, sign * n2
    if upper is not None and kA == BOX and kB == BOX and best < 0.0:  # face normals, edge crosses: exact for boxes
        upper[0] = min(upper[0], best)
    return best


@njit(cache=True, inline="always")
def _aabb_gap(lo_a, hi_a, lo_b, hi_b):
    gap = -np.inf
    for k in range(3):
        gap = max(gap, lo_b[k] - hi_a[k], lo_a[k] - hi_b[k])
    return gap


@njit(cache=True)
def _world_aabb(X, kind, dim, lo, hi):
    """The world-axis bounding box of a shape at ``X`` (3, 4) into ``lo``, ``hi`` (3,)."""
    for k in range(3):
        reach = _extent(kind, dim, X[:, :3], 1.0 if k == 0 else 0.0, 1.0 if k == 1 else 0.0, 1.0 if k == 2 else 0.0)
        lo[k], hi[k] = X[k, 3] - reach, X[k, 3] + reach


@njit(cache=True)
def world_boxes(X, kind, dim):
    """World-axis bounding boxes ``(lo (n, 3), hi (n, 3))`` of shapes at poses ``X`` (n, 3, 4)."""
    lo, hi = np.empty((X.shape[0], 3)), np.empty((X.shape[0], 3))
    for i in range(X.shape[0]):
        _world_aabb(X[i], kind[i], dim[i], lo[i], hi[i])
    return lo, hi


@njit(cache=True, inline="always")
def _arm_shapes(X_slots, r_slot, r_X, r_kind, r_dim, W, lo, hi):
    """World poses ``W`` (m, 3, 4) and bounding boxes ``lo``, ``hi`` (m, 3) of the arm shapes (pose
    ``r_X[i]`` in the frame of slot ``r_slot[i]``) at the slots' world poses ``X_slots`` (J, 3, 4)."""
    for i in range(r_slot.shape[0]):
        A = X_slots[r_slot[i]]
        for u in range(3):
            for v in range(4):
                W[i, u, v] = A[u, 0] * r_X[i, 0, v] + A[u, 1] * r_X[i, 1, v] + A[u, 2] * r_X[i, 2, v]
            W[i, u, 3] += A[u, 3]
        _world_aabb(W[i], r_kind[i], r_dim[i], lo[i], hi[i])


@njit(cache=True)
def arm_boxes(X_all, r_slot, r_X, r_kind, r_dim):
    """World-axis bounding boxes (n, m, 2, 3) (min, max corners) of the m arm shapes (as in
    :func:`clearance_bounds`) at each of n configurations' slot poses ``X_all`` (n, J, 3, 4)."""
    m = r_slot.shape[0]
    out = np.empty((X_all.shape[0], m, 2, 3))
    W = np.empty((m, 3, 4))
    for c in range(X_all.shape[0]):
        _arm_shapes(X_all[c], r_slot, r_X, r_kind, r_dim, W, out[c, :, 0], out[c, :, 1])
    return out


@njit(cache=True)
def clearance_bounds(X_slots, r_slot, r_X, r_kind, r_dim, e_X, e_kind, e_dim, e_lo, e_hi, env_role, self_role,
                     n_columns, cap, planes_slot, planes_m, contact_m):
    """Lower bounds on the distances at one configuration, arm body poses ``X_slots`` (J, 3, 4).

    Arm shapes i (slot ``r_slot[i]``, pose ``r_X[i]`` (3, 4) in its body frame) against world
    shapes j (pose ``e_X[j]``, world bounding box ``e_lo[j]``-``e_hi[j]``) bound the column
    ``env_role[i, j]`` (-2: a filtered pair), arm shapes i < k the column ``self_role[i, k]``.
    Returns ``(columns (n_columns,) over every pair, columns without the planes, smallest,
    planes (slot (m,), gap (m,), normal (m, 3)))``: each column the smallest lower bound of its
    pairs, capped at ``cap``; ``smallest`` the smallest over all pairs, less ``contact_m`` for world
    pairs; pairs of slot ``planes_slot`` with the world nearer than ``planes_m`` are also given as
    separating planes (normal from the world shape to the arm's) and left out of the second
    columns.
    """
    n_r, n_e = r_slot.shape[0], e_X.shape[0]
    W = np.empty((n_r, 3, 4))
    lo, hi = np.empty((n_r, 3)), np.empty((n_r, 3))
    _arm_shapes(X_slots, r_slot, r_X, r_kind, r_dim, W, lo, hi)
    every = np.full(n_columns, cap)
    off = np.full(n_columns, cap)
    smallest = cap
    p_slot = np.empty(n_r * n_e, np.int64)
    p_gap = np.empty(n_r * n_e)
    p_normal = np.empty((n_r * n_e, 3))
    m = 0
    normal = np.empty(3)
    for i in range(n_r):
        for j in range(n_e):
            role = env_role[i, j]
            if role < 0:
                continue
            gap = _aabb_gap(lo[i], hi[i], e_lo[j], e_hi[j])
            planar = planes_slot == role
            near = planar and gap < planes_m
            if gap >= off[role] and gap - contact_m >= smallest and not near:
                continue  # lowers nothing (every[role] <= off[role])
            gap = max(gap, pair_gap(W[i], r_kind[i], r_dim[i], e_X[j], e_kind[j], e_dim[j], normal))
            smallest = min(smallest, gap - contact_m)
            every[role] = min(every[role], gap)
            if planar and 0.0 < gap < planes_m:
                p_slot[m], p_gap[m] = role, gap
                p_normal[m, :] = normal
                m += 1
            else:
                off[role] = min(off[role], gap)
    for i in range(n_r):
        for k in range(i + 1, n_r):
            role = self_role[i, k]
            if role < 0:
                continue
            gap = _aabb_gap(lo[i], hi[i], lo[k], hi[k])
            if gap >= off[role] and gap >= smallest:
                continue
            gap = max(gap, pair_gap(W[i], r_kind[i], r_dim[i], W[k], r_kind[k], r_dim[k], normal))
            smallest = min(smallest, gap)
            every[role] = min(every[role], gap)
            off[role] = min(off[role], gap)
    return every, off, smallest, p_slot[:m].copy(), p_gap[:m].copy(), p_normal[:m].copy()


@njit(cache=True)
def configs_apart(X_all, r_slot, r_X, r_kind, r_dim, e_X, e_kind, e_dim, e_lo, e_hi, env_role, self_role, pad,
                  proof_m=1e-4):
    """Per configuration (arm body poses ``X_all`` (n, J, 3, 4)) whether the pairs the clearance
    columns hold (the shape arrays of :func:`clearance_bounds`) are apart by more than their
    padding, ``pad[i, j]`` (m) between arm shape i and world shape j and none between arm shapes:
    1 where every pair's lower bound shows it, 0 where a pair's upper bound is ``proof_m`` within
    its padding (in collision), -1 where neither shows (a collision check decides)."""
    n, n_r, n_e = X_all.shape[0], r_slot.shape[0], e_X.shape[0]
    W = np.empty((n_r, 3, 4))
    lo, hi = np.empty((n_r, 3)), np.empty((n_r, 3))
    normal, upper = np.empty(3), np.empty(1)
    out = np.ones(n, np.int8)
    for c in range(n):
        _arm_shapes(X_all[c], r_slot, r_X, r_kind, r_dim, W, lo, hi)
        status = 1
        for i in range(n_r):
            for j in range(n_e + n_r):
                if j < n_e:  # a world shape, then the arm shapes after i
                    if env_role[i, j] < 0 or _aabb_gap(lo[i], hi[i], e_lo[j], e_hi[j]) > pad[i, j]:
                        continue
                    gap = pair_gap(W[i], r_kind[i], r_dim[i], e_X[j], e_kind[j], e_dim[j], normal, upper)
                    padding = pad[i, j]
                else:
                    k = j - n_e
                    if k <= i or self_role[i, k] < 0 or _aabb_gap(lo[i], hi[i], lo[k], hi[k]) > 0.0:
                        continue
                    gap = pair_gap(W[i], r_kind[i], r_dim[i], W[k], r_kind[k], r_dim[k], normal, upper)
                    padding = 0.0
                if upper[0] < padding - proof_m:
                    status = 0
                    break
                if gap <= padding:
                    status = -1
            if status == 0:
                break
        out[c] = status
    return out
