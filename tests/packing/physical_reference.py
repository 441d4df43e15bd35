"""A slow, exact reference for LBCP on the physical boxes (no grid): fractions throughout.

Each box is its real rectangle centred in its window. A new box rests at the highest real top
among the boxes its real footprint overlaps (area > 0), or on the floor. Its load-bearing
polygon is the convex hull of, for every box at that height under it, the box's own polygon
clipped to the overlap of the two rectangles (the floor's polygon is the whole floor). The
placement is stable iff its CoG box (real sides) lies in that hull, boundary included.
"""
from __future__ import annotations

from fractions import Fraction

from tamp.packing import BinState, Item


def real_rect(state: BinState, item: Item, x: int, y: int, rotated: bool):
    """``(x0, y0, x1, y1)`` of the real footprint (cells, exact), centred in its window."""
    l, w, _ = item.extent
    px, py = (w, l) if rotated else (l, w)
    _, _, wx, wy = state.window_of(item, x, y, rotated)
    cx, cy = x + Fraction(wx, 2), y + Fraction(wy, 2)
    return cx - px / 2, cy - py / 2, cx + px / 2, cy + py / 2


def _clip(poly, rect):
    """Sutherland-Hodgman: the convex polygon ``poly`` (list of points) cut to ``rect``."""
    x0, y0, x1, y1 = rect
    for axis, bound, keep_above in ((0, x0, True), (0, x1, False), (1, y0, True), (1, y1, False)):
        out = []
        for k, p in enumerate(poly):
            q = poly[k - 1]
            pin = p[axis] >= bound if keep_above else p[axis] <= bound
            qin = q[axis] >= bound if keep_above else q[axis] <= bound
            if pin != qin:
                t = (bound - q[axis]) / (p[axis] - q[axis])
                out.append(tuple(q[i] + t * (p[i] - q[i]) for i in range(2)))
            if pin:
                out.append(p)
        poly = out
        if not poly:
            return []
    return poly


def _hull(points):
    pts = sorted(set(points))
    if len(pts) < 3:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def inside(hull, p) -> bool:
    """Closed containment of ``p`` in the CCW convex polygon ``hull`` (needs 3+ vertices)."""
    if len(hull) < 3:
        return False
    for k, a in enumerate(hull):
        b = hull[(k + 1) % len(hull)]
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) < 0:
            return False
    return True


class PhysicalReference:
    """The physical boxes of a loading and their reference polygons, kept beside a ``BinState``."""

    def __init__(self, state: BinState):
        L, W, _ = state.spec.size_cells
        self.state = state
        self.floor = [(Fraction(0), Fraction(0)), (Fraction(L), Fraction(0)), (Fraction(L), Fraction(W)),
                      (Fraction(0), Fraction(W))]
        self.boxes = {}  # id -> (rect, bottom, top, polygon)

    def support(self, item: Item, x: int, y: int, rotated: bool):
        """``(rest height, load-bearing hull, real rect)`` of ``item`` at that window."""
        rect = real_rect(self.state, item, x, y, rotated)
        under = [b for b in self.boxes.values()
                 if min(rect[2], b[0][2]) > max(rect[0], b[0][0]) and min(rect[3], b[0][3]) > max(rect[1], b[0][1])]
        z = max((b[2] for b in under), default=Fraction(0))
        if z == 0:
            return z, _clip(self.floor, rect), rect
        pts = []
        for r, _, top, poly in under:
            if top == z:
                overlap = (max(rect[0], r[0]), max(rect[1], r[1]), min(rect[2], r[2]), min(rect[3], r[3]))
                pts += _clip(poly, overlap)
        return z, _hull(pts), rect

    def stable(self, item: Item, x: int, y: int, rotated: bool) -> bool:
        spec = self.state.spec
        z, hull, rect = self.support(item, x, y, rotated)
        if z + item.extent[2] > spec.size_cells[2]:
            return False
        l, w, _ = item.extent
        px, py = (w, l) if rotated else (l, w)
        delta, margin = spec.delta_fraction(), spec.margin_fraction()
        cx, cy = (rect[0] + rect[2]) / 2, (rect[1] + rect[3]) / 2
        hx, hy = delta * px + margin, delta * py + margin
        return all(inside(hull, (cx + sx * hx, cy + sy * hy)) for sx in (-1, 1) for sy in (-1, 1))

    def add(self, item: Item, x: int, y: int, rotated: bool) -> None:
        z, hull, rect = self.support(item, x, y, rotated)
        self.boxes[item.id] = (rect, z, z + item.extent[2], hull)
