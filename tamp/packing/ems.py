"""Placement candidates: Empty Maximal Spaces (EMS) of the heightmap, or every grid position.

An EMS here is a box ``(x0, y0, z0, x1, y1, z1)`` (cells, half-open in x and y) whose floor
rectangle holds no cell higher than ``z0``; ``z1`` is the bin height. EMSs are anchored at the
corners of the heightmap's plateaus (a cell whose neighbour towards the corner has another
height, or is a wall) and grown as the staircase of maximal rectangles from there. This is done
for all four corner directions (the heightmap flipped in x and/or y), so an item can be pushed
into any corner of an EMS: ``corner`` bit 0 = flush with the EMS's +x side, bit 1 = +y side.

A *slot* is one (EMS, corner) pair; its two actions place the item's window flush into that
corner, unrotated (``a = 2 * i``) or rotated (``a = 2 * i + 1``). Slot order is deterministic:
slots that hold the item in at least one orientation, de-duplicated by (corner point, z0,
corner) keeping the largest EMS, sorted by ``(z0, corner x, corner y, corner)``, first ``k`` kept.

Measured on 10 rs64 test sequences (DBL, LBCP mask): front-left corners of higher-walled
anchors only reached 0.48 utilisation, every grid position 0.57, these four-corner plateau EMSs
0.59 (HM 0.62) with about 15 fitting placements per item.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .lbcp import HEIGHT_Q, validate_kernel
from .spec import Item

DEFAULT_K = 80


class Candidates(NamedTuple):
    """Placement candidates of one item (``n = 2k`` actions in EMS mode).

    x, y:     (n,) int64 window origins (cells).
    rotated:  (n,) bool.
    fits:     (n,) bool, the item fits the EMS / bin in that orientation (padding = False).
    ems:      (k, 6) int64 EMS boxes ``x0 y0 z0 x1 y1 z1`` of the slots (zeros for padding), or
              ``None`` in exhaustive mode.
    corner:   (k,) int64 corner of each slot (bit 0: +x side, bit 1: +y side), or ``None``.
    """

    x: np.ndarray
    y: np.ndarray
    rotated: np.ndarray
    fits: np.ndarray
    ems: np.ndarray | None
    corner: np.ndarray | None = None


@njit(cache=True, inline="always")
def _at(hm, x, y, fx, fy):
    L, W = hm.shape
    return hm[L - 1 - x if fx else x, W - 1 - y if fy else y]


@njit(cache=True, inline="always")
def _emit(out, out_corner, n, corner, x, y, dx, dy, h, bin_h, L, W):
    """Write the rectangle ``[x, x+dx) x [y, y+dy)`` of the frame flipped towards ``corner``
    in bin coordinates; returns the new count (unchanged when ``out`` is full)."""
    if n >= out.shape[0]:
        return n
    out[n, 0] = L - x - dx if corner & 1 else x
    out[n, 1] = W - y - dy if corner & 2 else y
    out[n, 2] = h
    out[n, 3] = L - x if corner & 1 else x + dx
    out[n, 4] = W - y if corner & 2 else y + dy
    out[n, 5] = bin_h
    out_corner[n] = corner
    return n + 1


@njit(cache=True)
def _ems_kernel(hm, bin_h, out, out_corner):
    """EMSs anchored at all 4 corner kinds; writes rows ``x0 y0 z0 x1 y1 z1`` and returns the count.

    Works in the frame flipped towards each corner (so every anchor is a front-left one there)
    and writes the boxes back in the bin frame.
    """
    L, W = hm.shape
    n = 0
    for corner in range(4):
        fx = (corner & 1) != 0
        fy = (corner & 2) != 0
        for x in range(L):
            for y in range(W):
                h = _at(hm, x, y, fx, fy)
                if h >= bin_h:
                    continue
                if x > 0 and _at(hm, x - 1, y, fx, fy) == h:
                    continue
                if y > 0 and _at(hm, x, y - 1, fx, fy) == h:
                    continue
                cum = W - y
                dx = 0
                while dx < L - x and cum > 0:
                    r = 0
                    while y + r < W and r < cum and _at(hm, x + dx, y + r, fx, fy) <= h:
                        r += 1
                    if r < cum:
                        if dx > 0:  # the rectangle of the rows so far (none at dx = 0)
                            n = _emit(out, out_corner, n, corner, x, y, dx, cum, h, bin_h, L, W)
                        cum = r
                    dx += 1
                if cum > 0:
                    n = _emit(out, out_corner, n, corner, x, y, L - x, cum, h, bin_h, L, W)
    return n


@njit(cache=True)
def _slots_kernel(ems, corner, n, l, w, h, buffer, k, boxes, corners, x, y, fits):
    """Select, de-duplicate and order the slots of an item; fills the 2k action arrays, returns m."""
    keys = np.empty(n, np.int64)
    L = ems[:n, 3].max() if n else 0
    W = ems[:n, 4].max() if n else 0
    area = L * W + 1  # the size term: larger EMSs first among equal (corner point, z0, corner)
    m0 = 0
    idx = np.empty(n, np.int64)
    for e in range(n):
        ex = ems[e, 3] - ems[e, 0]
        ey = ems[e, 4] - ems[e, 1]
        if ems[e, 5] - ems[e, 2] < h:
            continue
        if not ((ex >= l + buffer and ey >= w + buffer) or (ex >= w + buffer and ey >= l + buffer)):
            continue
        c = corner[e]
        px = ems[e, 3] if c & 1 else ems[e, 0]
        py = ems[e, 4] if c & 2 else ems[e, 1]
        keys[m0] = (((ems[e, 2] * (L + 1) + px) * (W + 1) + py) * 4 + c) * area + (area - 1 - ex * ey)
        idx[m0] = e
        m0 += 1
    order = np.argsort(keys[:m0])
    m = 0
    last = -1
    for t in range(m0):
        if m >= k:
            break
        key = keys[order[t]] // area
        if key == last:
            continue
        last = key
        e = idx[order[t]]
        c = corner[e]
        for j in range(6):
            boxes[m, j] = ems[e, j]
        corners[m] = c
        ex = ems[e, 3] - ems[e, 0]
        ey = ems[e, 4] - ems[e, 1]
        for rot in range(2):
            a = 2 * m + rot
            wx = (w if rot else l) + buffer
            wy = (l if rot else w) + buffer
            if ex >= wx and ey >= wy:
                fits[a] = True
                x[a] = ems[e, 3] - wx if c & 1 else ems[e, 0]
                y[a] = ems[e, 4] - wy if c & 2 else ems[e, 1]
        m += 1
    return m


def empty_maximal_spaces(heightmap: np.ndarray, bin_h: int, cap: int = 8192) -> tuple[np.ndarray, np.ndarray]:
    """``(boxes (m, 6), corner (m,))`` EMSs of a heightmap anchored at each of the 4 corner kinds."""
    out = np.empty((cap, 6), np.int64)
    out_corner = np.empty(cap, np.int64)
    n = _ems_kernel(heightmap, bin_h, out, out_corner)
    return out[:n], out_corner[:n]


_ROT = {}


def ems_candidates(heightmap: np.ndarray, item: Item, bin_h: int, k: int = DEFAULT_K, buffer: int = 0) -> Candidates:
    """The ``2k`` EMS placement actions of ``item`` (see module docstring for the order)."""
    ems, corner = empty_maximal_spaces(heightmap, bin_h)
    return _slot_candidates(ems, corner, item, k, buffer)


def _slot_candidates(ems, corner, item: Item, k: int, buffer: int) -> Candidates:
    """The ``2k`` actions of ``item`` in the EMSs ``ems`` (with their ``corner`` codes)."""
    l, w, h = item.dims
    boxes = np.zeros((k, 6), np.int64)
    corners = np.zeros(k, np.int64)
    x = np.zeros(2 * k, np.int64)
    y = np.zeros(2 * k, np.int64)
    fits = np.zeros(2 * k, np.bool_)
    _slots_kernel(ems, corner, ems.shape[0], l, w, h, buffer, k, boxes, corners, x, y, fits)
    if k not in _ROT:
        _ROT[k] = np.tile(np.array([False, True]), k)
    return Candidates(x, y, _ROT[k], fits, boxes, corners)


def all_positions(spec, item: Item) -> Candidates:
    """Every grid position of the window in both orientations (exhaustive benchmark mode)."""
    L, W, _ = spec.size_cells
    b = spec.buffer_cells
    xs, ys, rs = [], [], []
    for rot in (False, True):
        fx, fy = item.footprint(rot)
        nx, ny = L - fx - b + 1, W - fy - b + 1
        if nx <= 0 or ny <= 0:
            continue
        gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
        xs.append(gx.ravel())
        ys.append(gy.ravel())
        rs.append(np.full(gx.size, rot))
    x = np.concatenate(xs).astype(np.int64)
    y = np.concatenate(ys).astype(np.int64)
    r = np.concatenate(rs)
    return Candidates(x, y, r, np.ones(x.shape[0], np.bool_), None)


def candidates(state, item: Item, k: int = DEFAULT_K, mode: str = "ems") -> Candidates:
    """Candidates of ``item`` in ``state``: ``mode`` is ``"ems"`` (2k actions) or ``"all"``."""
    if mode == "ems":
        return ems_candidates(state.heightmap, item, state.spec.size_cells[2], k, state.spec.buffer_cells)
    if mode == "all":
        return all_positions(state.spec, item)
    raise ValueError(f"unknown candidate mode {mode!r}; use 'ems' or 'all'")


def stable_mask(state, item: Item, cands: Candidates) -> np.ndarray:
    """LBCP action mask: fits and stable (only fitting windows are validated)."""
    idx = np.flatnonzero(cands.fits)
    mask = np.zeros(cands.fits.shape[0], np.bool_)
    ok, _ = state.validate(item, cands.x[idx], cands.y[idx], cands.rotated[idx])
    mask[idx] = ok
    return mask


def stable_rows(pairs, k: int = DEFAULT_K) -> tuple[list, list]:
    """For ``(key, state, item)`` pairs, ``(rows, keys)`` of the pairs whose item has a stable
    candidate in its state: ``rows[j] = (candidates, item, mask)`` belongs to ``keys[j]``."""
    rows, keys = [], []
    for key, state, item in pairs:
        c = candidates(state, item, k)
        m = stable_mask(state, item, c)
        if m.any():
            rows.append((c, item, m))
            keys.append(key)
    return rows, keys


def stable_rows_of(state, items, k: int = DEFAULT_K) -> tuple[list, list]:
    """``stable_rows`` of several items in one state: the state's EMSs are computed once and the
    slots and LBCP masks of all items in one compiled call (the same candidates, masks and order
    as ``stable_rows``). Returns ``(rows, indices into items)``."""
    items = list(items)
    if not items:
        return [], []
    ems, corner = empty_maximal_spaces(state.heightmap, state.spec.size_cells[2])
    m = len(items)
    dims = np.array([it.dims for it in items], np.int64).reshape(m, 3)
    geoms = np.stack([state.geometry(it) for it in items])
    boxes = np.zeros((m, k, 6), np.int64)
    corners = np.zeros((m, k), np.int64)
    x = np.zeros((m, 2 * k), np.int64)
    y = np.zeros((m, 2 * k), np.int64)
    fits = np.zeros((m, 2 * k), np.bool_)
    masks = np.zeros((m, 2 * k), np.bool_)
    _stable_rows_kernel(ems, corner, dims, state.spec.buffer_cells, k, state.height_q, state.feasible, geoms,
                        state.spec.size_cells[2] * HEIGHT_Q, state.spec.shrink_cells, state.cog_scale,
                        boxes, corners, x, y, fits, masks)
    if k not in _ROT:
        _ROT[k] = np.tile(np.array([False, True]), k)
    rot = _ROT[k]
    rows, keys = [], []
    for n in np.flatnonzero(masks.any(1)):
        rows.append((Candidates(x[n], y[n], rot, fits[n], boxes[n], corners[n]), items[n], masks[n]))
        keys.append(int(n))
    return rows, keys


@njit(cache=True)
def _stable_rows_kernel(ems, corner, dims, buffer, k, hq, fm, geoms, bin_hq, shrink, D,
                        boxes, corners, x, y, fits, masks):
    """Per item ``n`` (``dims[n]``, LBCP terms ``geoms[n]``): its slots (``_slots_kernel``) and
    the LBCP verdicts of its fitting actions (``validate_kernel``), written to row ``n``."""
    n_ems = ems.shape[0]
    a_n = 2 * k
    xs = np.empty(a_n, np.int64)
    ys = np.empty(a_n, np.int64)
    rs = np.empty(a_n, np.bool_)
    idx = np.empty(a_n, np.int64)
    ok = np.empty(a_n, np.bool_)
    z = np.empty(a_n, np.int64)
    for n in range(dims.shape[0]):
        _slots_kernel(ems, corner, n_ems, dims[n, 0], dims[n, 1], dims[n, 2], buffer, k,
                      boxes[n], corners[n], x[n], y[n], fits[n])
        c = 0
        for a in range(a_n):
            if fits[n, a]:
                xs[c] = x[n, a]
                ys[c] = y[n, a]
                rs[c] = (a & 1) == 1
                idx[c] = a
                c += 1
        if c == 0:
            continue
        validate_kernel(hq, fm, xs[:c], ys[:c], rs[:c], geoms[n], bin_hq, shrink, D, ok[:c], z[:c])
        for t in range(c):
            masks[n, idx[t]] = ok[t]
