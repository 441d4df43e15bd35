"""Load Bearable Convex Polygons: stability validation (paper Alg. 1) and update (Alg. 2).

Conventions (exact integer arithmetic throughout):

* A contact cell ``(i, j)`` stands for its whole unit square ``[i, i+1] x [j, j+1]``: it
  contributes its **4 corners** to the support polygon (not its centre). A heightmap cell is
  a patch of surface, and a box resting on it touches that whole patch.
* Heights are compared on the fine heightmap (int64, ``HEIGHT_Q`` units per cell): the real
  top of each box, so two tops that round to the same cell are still told apart.
* The box sits centred in its window (whole cells: its real footprint rounded up, plus the
  buffer). Only the cells its real bottom **fully covers** can support it: the contact region
  is the window inset by ``inset = ceil((window - real side) / 2)`` cells on each side (or by
  the shrink offset, whichever is larger).
* The support polygon is the convex hull of the corners of all cells in the contact region
  whose fine height equals the support height (the window maximum) **and** whose feasibility
  bit is set (the cell lies on an LBCP; the bin floor is the LBCP P0).
* The CoG uncertainty box is the rectangle centred on the footprint with half-extents
  ``delta_cog * real side + margin`` (rounded up to the scale); it must lie inside the support
  polygon, **touching its boundary allowed** (closed containment). About 2% of candidates touch
  it exactly, which is why no floating-point epsilon is used: coordinates are scaled by ``D``
  (an even multiple of the denominators of ``delta_cog`` and the margin, times ``COG_Q``) so that
  every test is on int64.
* The hull is never built as a polygon for validation: the contact cells' per-row extremes
  give the lower and upper chains (points sorted by x by construction, monotone chain), and
  the box is inside iff its two x-edges lie within both chains.
* Update (Alg. 2): the new item's top face becomes an LBCP equal to its support polygon;
  a cell of the footprint is feasible iff its whole square lies inside that polygon (so that
  the 4-corner contact rule stays sound for the next item). The polygon lies in the contact
  region, so only cells the real top fully covers become load-bearing.

Robustness extensions (paper Sec. V-D): ``buffer`` virtually enlarges each item's footprint
(the box sits centred in it, so the buffer ring is never a contact), ``shrink`` takes contact
points from the window shrunk by that offset and rejects a placement whose shrunk-window
maximum differs from the full window's.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

_BIG = np.int64(1 << 40)
HEIGHT_Q = 1000  # fine-heightmap units per cell (10 um at 10 mm cells); real heights round up to it
COG_Q = 100      # extra resolution of the CoG box for real sides (rounded up to 1/(COG_Q*D) cell)


def scale_for(spec) -> tuple[int, int, int]:
    """``(D, delta_num_scaled, margin_scaled)``: the integer scale and the CoG-box terms.

    A side of ``n`` whole cells gives a scaled half-extent ``n * delta_scaled + margin_scaled``.
    """
    d = spec.delta_fraction()
    m = spec.margin_fraction()
    D = 2 * math.lcm(d.denominator, m.denominator) * COG_Q
    return D, int(d * D), int(m * D)


def item_geometry(spec, item) -> np.ndarray:
    """(2, 7) int64 kernel terms of ``item`` unrotated (row 0) and rotated (row 1):
    window size ``wx, wy`` (cells, incl. buffer), contact inset ``ix, iy`` (cells, at least the
    shrink offset), scaled CoG half-extents ``hx, hy`` (units of 1/D cell, rounded up) and the
    real height in fine units (``HEIGHT_Q`` per cell, rounded up)."""
    D, _, _ = scale_for(spec)
    delta, margin = spec.delta_fraction(), spec.margin_fraction()
    b, s = spec.buffer_cells, spec.shrink_cells
    l, w, h = item.extent
    dl, dw, _ = item.dims
    geom = np.empty((2, 7), np.int64)
    for rot, (px, py, cx, cy) in enumerate(((l, w, dl, dw), (w, l, dw, dl))):
        wx, wy = cx + b, cy + b
        geom[rot] = (wx, wy, max(s, math.ceil((wx - px) / 2)), max(s, math.ceil((wy - py) / 2)),
                     math.ceil((delta * px + margin) * D), math.ceil((delta * py + margin) * D),
                     math.ceil(h * HEIGHT_Q))
    return geom


@njit(cache=True, inline="always")
def _cross(ox, oy, ax, ay, bx, by):
    return (ax - ox) * (by - oy) - (ay - oy) * (bx - ox)


@njit(cache=True)
def _chains(hm, fm, z, r0, r1, c0, c1, lo, hi, lx, ly, ux, uy):
    """Lower and upper hull chains of the support cells in rows [r0, r1), cols [c0, c1).

    Returns ``(n_lower, n_upper)``; chain points are written to lx/ly and ux/uy (cells).
    """
    for X in range(r0, r1 + 1):
        lo[X] = _BIG
        hi[X] = -_BIG
    any_contact = False
    for i in range(r0, r1):
        jmin = -1
        jmax = -1
        for j in range(c0, c1):
            if hm[i, j] == z and fm[i, j]:
                if jmin < 0:
                    jmin = j
                jmax = j
        if jmin >= 0:
            any_contact = True
            if jmin < lo[i]:
                lo[i] = jmin
            if jmin < lo[i + 1]:
                lo[i + 1] = jmin
            if jmax + 1 > hi[i]:
                hi[i] = jmax + 1
            if jmax + 1 > hi[i + 1]:
                hi[i + 1] = jmax + 1
    if not any_contact:
        return 0, 0
    nl = 0
    nu = 0
    for X in range(r0, r1 + 1):
        if lo[X] == _BIG:
            continue
        y = lo[X]
        while nl >= 2 and _cross(lx[nl - 2], ly[nl - 2], lx[nl - 1], ly[nl - 1], X, y) <= 0:
            nl -= 1
        lx[nl] = X
        ly[nl] = y
        nl += 1
        y = hi[X]
        while nu >= 2 and _cross(ux[nu - 2], uy[nu - 2], ux[nu - 1], uy[nu - 1], X, y) >= 0:
            nu -= 1
        ux[nu] = X
        uy[nu] = y
        nu += 1
    return nl, nu


@njit(cache=True, inline="always")
def _chain_at(cx, cy, n, xq, D):
    """Chain value at scaled abscissa ``xq`` as a fraction ``(num, den)`` in scaled units."""
    k = 0
    while k < n - 2 and cx[k + 1] * D < xq:
        k += 1
    xa = cx[k]
    xb = cx[k + 1]
    ya = cy[k]
    yb = cy[k + 1]
    # y(xq) = ya*D + (yb - ya) * (xq - xa*D) / (xb - xa)
    den = xb - xa
    num = ya * D * den + (yb - ya) * (xq - xa * D)
    return num, den


@njit(cache=True)
def _box_inside(lx, ly, nl, ux, uy, nu, bx0, bx1, by0, by1, D):
    if nl < 2 or nu < 2:
        return False
    if bx0 < lx[0] * D or bx1 > lx[nl - 1] * D:
        return False
    for xq in (bx0, bx1):
        num, den = _chain_at(lx, ly, nl, xq, D)
        if by0 * den < num:
            return False
        num, den = _chain_at(ux, uy, nu, xq, D)
        if by1 * den > num:
            return False
    return True


@njit(cache=True)
def _scratch(L):
    """Work arrays of the chain builder for a bin of ``L`` rows: per-x extremes and chain points."""
    return (np.empty(L + 1, np.int64), np.empty(L + 1, np.int64), np.empty(L + 2, np.int64),
            np.empty(L + 2, np.int64), np.empty(L + 2, np.int64), np.empty(L + 2, np.int64))


@njit(cache=True)
def _window_max(hm, r0, r1, c0, c1):
    z = hm[r0, c0]
    for i in range(r0, r1):
        for j in range(c0, c1):
            if hm[i, j] > z:
                z = hm[i, j]
    return z


@njit(cache=True)
def validate_kernel(hq, fm, xs, ys, rot, geom, bin_hq, shrink, D, out_mask, out_z):
    """LBCP validation of many candidates of one item (paper Alg. 1), in place.

    hq (L, W) int64 fine heights (``HEIGHT_Q`` per cell), fm (L, W) bool feasibility; per
    candidate ``a``: window origin ``xs[a], ys[a]`` and orientation ``rot[a]``; ``geom`` is
    ``item_geometry``'s (2, 7) table. Writes the verdict to
    ``out_mask[a]`` and the support height (cells, rounded up) to ``out_z[a]``.
    """
    lo, hi, lx, ly, ux, uy = _scratch(hq.shape[0])
    h_q = geom[0, 6]
    for a in range(xs.shape[0]):
        x = xs[a]
        y = ys[a]
        g = 1 if rot[a] else 0
        wx = geom[g, 0]
        wy = geom[g, 1]
        z = _window_max(hq, x, x + wx, y, y + wy)
        out_z[a] = -((-z) // HEIGHT_Q)
        out_mask[a] = False
        if z + h_q > bin_hq:
            continue
        if shrink > 0 and _window_max(hq, x + shrink, x + wx - shrink, y + shrink, y + wy - shrink) != z:
            continue
        ix = geom[g, 2]
        iy = geom[g, 3]
        if 2 * ix >= wx or 2 * iy >= wy:
            continue
        nl, nu = _chains(hq, fm, z, x + ix, x + wx - ix, y + iy, y + wy - iy, lo, hi, lx, ly, ux, uy)
        if nl == 0:
            continue
        # CoG box, scaled by D: centre of the window, half-extent delta*side + margin.
        cx = np.int64(x) * D + np.int64(wx) * (D // 2)
        cy = np.int64(y) * D + np.int64(wy) * (D // 2)
        hx = geom[g, 4]
        hy = geom[g, 5]
        out_mask[a] = _box_inside(lx, ly, nl, ux, uy, nu, cx - hx, cx + hx, cy - hy, cy + hy, D)


@njit(cache=True)
def _floor_div(a, b):
    return a // b


@njit(cache=True)
def polygon_kernel(hq, fm, x, y, wx, wy, ix, iy, out_cells):
    """Support polygon of a window's contact region (the window inset by ``ix, iy`` cells) and
    the cells fully inside it (paper Alg. 2); ``hq`` is the fine heightmap.

    Writes the footprint's new feasibility patch (wx, wy) to ``out_cells`` and returns the
    hull's vertices (K, 2) in cells, counter-clockwise, or an empty array if no support.
    """
    lo, hi, lx, ly, ux, uy = _scratch(hq.shape[0])
    out_cells[:, :] = False
    if 2 * ix >= wx or 2 * iy >= wy:
        return np.empty((0, 2), np.int64)
    z = _window_max(hq, x, x + wx, y, y + wy)
    nl, nu = _chains(hq, fm, z, x + ix, x + wx - ix, y + iy, y + wy - iy, lo, hi, lx, ly, ux, uy)
    if nl < 2:
        return np.empty((0, 2), np.int64)
    x_min = lx[0]
    x_max = lx[nl - 1]
    for i in range(max(x, x_min), min(x + wx, x_max)):
        # the cell column [i, i+1]: inside iff above both lower values and below both upper values
        jlo = -_BIG
        jhi = _BIG
        for X in (i, i + 1):
            num, den = _chain_at(lx, ly, nl, X, 1)
            c = -_floor_div(-num, den)  # ceil
            if c > jlo:
                jlo = c
            num, den = _chain_at(ux, uy, nu, X, 1)
            f = _floor_div(num, den)
            if f < jhi:
                jhi = f
        for j in range(max(jlo, y), min(jhi, y + wy)):
            out_cells[i - x, j - y] = True
    # polygon: lower chain, then upper chain reversed, without repeated end points
    poly = np.empty((nl + nu, 2), np.int64)
    k = 0
    for t in range(nl):
        poly[k, 0] = lx[t]
        poly[k, 1] = ly[t]
        k += 1
    for t in range(nu - 1, -1, -1):
        if (ux[t] == poly[k - 1, 0] and uy[t] == poly[k - 1, 1]) or (ux[t] == poly[0, 0] and uy[t] == poly[0, 1]):
            continue
        poly[k, 0] = ux[t]
        poly[k, 1] = uy[t]
        k += 1
    return poly[:k].copy()
