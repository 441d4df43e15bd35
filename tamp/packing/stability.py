"""Stability rules behind one interface: LBCP and the baselines it is compared with.

``rule_mask(name, state, item, xs, ys, rotated)`` returns, for each candidate window, whether
the placement fits in the bin (window inside the bin, top at most the bin height) and is
stable under rule ``name``:

* ``"lbcp"``: the paper's Load Bearable Convex Polygon rule (``BinState.validate``).
* ``"geometric"``: Zhao et al. (AAAI 2021): at the support height, the supported share of the
  window's area is > 60 % with all 4 bottom corner cells supported, > 80 % with 3, or > 95 %.
* ``"support_polygon"``: the plain support polygon on raw contacts (Ramos et al.): the convex
  hull of all contact cells at the support height, the feasibility map ignored; the CoG box of
  ``delta_cog`` must lie inside (same 4-corner cell convention, window and shrink offset as LBCP).
* ``"stacking_tree"``: the Adaptive Stacking Tree of Zhao et al. (2022, "Learning practically
  feasible policies for online 3D bin packing"): known masses (a carton's ``mass_kg``, else its real
  volume at ``ASSUMED_DENSITY_KG_M3``) with the CoG at
  the box centre (no ``delta_cog``: the masses are known); the new item's centre must lie in the
  hull of its raw contacts, its weight is propagated down its supporting subtree, and every
  affected item's resultant force must fall inside its own support polygon (see ``StackingTree``;
  pass the state's tree to ``rule_mask`` to avoid rebuilding it).
* ``"none"``: fits only.

All rules look at the item's window (footprint plus ``buffer_cells``; the box sits centred in it).
"""
from __future__ import annotations

import heapq
from functools import lru_cache

import numpy as np
from numba import njit

from .lbcp import HEIGHT_Q, validate_kernel
from .spec import Item

RULES = ("lbcp", "geometric", "support_polygon", "stacking_tree", "none")

_EPS = 1e-9
ASSUMED_DENSITY_KG_M3 = 150.0  # a carton of unknown mass: the cell's nominal carton density


def carton_mass_kg(item: Item, spec) -> float:
    """The carton's known mass, else its real volume at ``ASSUMED_DENSITY_KG_M3``."""
    if item.mass_kg is not None:
        return item.mass_kg
    return float(item.volume) * spec.cell_m ** 3 * ASSUMED_DENSITY_KG_M3


@njit(cache=True)
def _window_sizes(xs, ys, rot, l, w, b, L, W, fx, fy, ph_x, ph_y, inside):
    """Per candidate: window size (footprint + buffer), physical sides, window inside the bin."""
    for a in range(xs.shape[0]):
        px = w if rot[a] else l
        py = l if rot[a] else w
        ph_x[a] = px
        ph_y[a] = py
        fx[a] = px + b
        fy[a] = py + b
        inside[a] = xs[a] >= 0 and ys[a] >= 0 and xs[a] + px + b <= L and ys[a] + py + b <= W


def _windows(state, item: Item, xs, ys, rotated):
    """Candidate arrays as int64/bool plus window sizes, physical sides and the in-bin mask."""
    xs = np.ascontiguousarray(xs, np.int64)
    ys = np.ascontiguousarray(ys, np.int64)
    rot = np.ascontiguousarray(rotated, np.bool_)
    if not (xs.shape == ys.shape == rot.shape and xs.ndim == 1):
        raise ValueError(f"xs, ys, rotated must be 1-D arrays of one length, got shapes "
                         f"{xs.shape}, {ys.shape}, {rot.shape}")
    n = xs.shape[0]
    fx, fy, ph_x, ph_y = (np.empty(n, np.int64) for _ in range(4))
    inside = np.empty(n, np.bool_)
    l, w, _ = item.dims
    L, W, _ = state.spec.size_cells
    _window_sizes(xs, ys, rot, l, w, state.spec.buffer_cells, L, W, fx, fy, ph_x, ph_y, inside)
    return xs, ys, rot, fx, fy, ph_x, ph_y, inside


@njit(cache=True)
def _geometric_kernel(hm, xs, ys, fx, fy, h, bin_h, use_rule, out):
    """Fits (and, with ``use_rule``, Zhao 2021's supported-area rule) for each window, in place."""
    for a in range(xs.shape[0]):
        x = xs[a]
        y = ys[a]
        x1 = x + fx[a]
        y1 = y + fy[a]
        z = hm[x, y]
        for i in range(x, x1):
            for j in range(y, y1):
                if hm[i, j] > z:
                    z = hm[i, j]
        if z + h > bin_h:
            out[a] = False
            continue
        if not use_rule:
            out[a] = True
            continue
        n = 0
        for i in range(x, x1):
            for j in range(y, y1):
                if hm[i, j] == z:
                    n += 1
        area = fx[a] * fy[a]
        corners = ((hm[x, y] == z) + (hm[x1 - 1, y] == z) + (hm[x, y1 - 1] == z) + (hm[x1 - 1, y1 - 1] == z))
        # exact: n/area > 0.6 <=> 5n > 3 area, > 0.8 <=> 5n > 4 area, > 0.95 <=> 20n > 19 area
        out[a] = ((corners == 4 and 5 * n > 3 * area) or (corners >= 3 and 5 * n > 4 * area)
                  or 20 * n > 19 * area)


def _fits_or_geometric(state, item, xs, ys, rotated, use_rule: bool) -> np.ndarray:
    xs, ys, _, fx, fy, _, _, inside = _windows(state, item, xs, ys, rotated)
    out = np.zeros(xs.shape[0], np.bool_)
    idx = _inside_index(inside)
    res = out if idx is None else np.empty(idx.size, np.bool_)
    if idx is not None:
        xs, ys, fx, fy = xs[idx], ys[idx], fx[idx], fy[idx]
    _geometric_kernel(state.heightmap, xs, ys, fx, fy, item.dims[2], state.spec.size_cells[2], use_rule, res)
    if idx is not None:
        out[idx] = res
    return out


def _inside_index(inside: np.ndarray):
    """None when every window is inside the bin (the common case), else their indices."""
    return None if inside.all() else np.flatnonzero(inside)


def fits_mask(state, item: Item, xs, ys, rotated) -> np.ndarray:
    """(n,) bool: window inside the bin and ``support height + h <= H``."""
    return _fits_or_geometric(state, item, xs, ys, rotated, False)


def geometric_mask(state, item: Item, xs, ys, rotated) -> np.ndarray:
    """(n,) bool: fits and Zhao et al. 2021's supported-area / corner rule holds."""
    return _fits_or_geometric(state, item, xs, ys, rotated, True)


@lru_cache(maxsize=None)
def _all_feasible(shape: tuple[int, int]) -> np.ndarray:
    """A feasibility map with every cell set, so the LBCP kernel sees raw contacts only."""
    fm = np.ones(shape, np.bool_)
    fm.setflags(write=False)
    return fm


def _contact_kernel_mask(state, item, xs, ys, rotated, feasible) -> np.ndarray:
    """The LBCP kernel on ``state``'s fine heightmap with another feasibility map."""
    xs, ys, rot, _, _, _, _, inside = _windows(state, item, xs, ys, rotated)
    out = np.zeros(xs.shape[0], np.bool_)
    idx = _inside_index(inside)
    if idx is not None:
        xs, ys, rot = xs[idx], ys[idx], rot[idx]
    res = np.empty(xs.shape[0], np.bool_)
    z = np.empty(xs.shape[0], np.int64)
    validate_kernel(state.height_q, feasible, xs, ys, rot, state.geometry(item),
                    state.spec.size_cells[2] * HEIGHT_Q, state.spec.shrink_cells, state.cog_scale, res, z)
    if idx is None:
        return res
    out[idx] = res
    return out


def lbcp_mask(state, item: Item, xs, ys, rotated) -> np.ndarray:
    """(n,) bool: fits and LBCP-stable (``BinState.validate``); windows off the bin are False."""
    xs, ys, rot, _, _, _, _, inside = _windows(state, item, xs, ys, rotated)
    idx = _inside_index(inside)
    if idx is None:
        return state.validate(item, xs, ys, rot)[0]
    out = np.zeros(xs.shape[0], np.bool_)
    out[idx] = state.validate(item, xs[idx], ys[idx], rot[idx])[0]
    return out


def support_polygon_mask(state, item: Item, xs, ys, rotated) -> np.ndarray:
    """(n,) bool: the CoG box lies in the hull of all contact cells (no load-bearing check)."""
    return _contact_kernel_mask(state, item, xs, ys, rotated, _all_feasible(state.heightmap.shape))


def rule_mask(name: str, state, item: Item, xs, ys, rotated, tree: "StackingTree | None" = None) -> np.ndarray:
    """(n,) bool: candidate ``a`` fits in the bin and is stable under rule ``name`` (see module doc).

    ``tree`` is the state's ``StackingTree`` for ``"stacking_tree"`` (built from ``state`` when
    omitted, which costs one replay of all placed items).
    """
    if name == "lbcp":
        return lbcp_mask(state, item, xs, ys, rotated)
    if name == "geometric":
        return geometric_mask(state, item, xs, ys, rotated)
    if name == "support_polygon":
        return support_polygon_mask(state, item, xs, ys, rotated)
    if name == "stacking_tree":
        return (tree if tree is not None else StackingTree.from_state(state)).validate(state, item, xs, ys, rotated)
    if name == "none":
        return fits_mask(state, item, xs, ys, rotated)
    raise ValueError(f"unknown stability rule {name!r}; known rules: {', '.join(RULES)}")


# -- the Adaptive Stacking Tree -------------------------------------------------------------

def _corner_points(contact: np.ndarray, x0: int, y0: int) -> np.ndarray:
    """(P, 2) float corners of the contact cells' row extremes (enough for their convex hull)."""
    rows = np.flatnonzero(contact.any(axis=1))
    sub = contact[rows]
    jmin = sub.argmax(axis=1)
    jmax = sub.shape[1] - 1 - sub[:, ::-1].argmax(axis=1)
    xs = np.concatenate([rows, rows + 1, rows, rows + 1]) + x0
    ys = np.concatenate([jmin, jmin, jmax + 1, jmax + 1]) + y0
    return np.stack([xs, ys], axis=1).astype(np.float64)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """(K, 2) counter-clockwise hull vertices (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, points.tolist())))
    if len(pts) <= 2:
        return np.asarray(pts, np.float64)

    def half(seq):
        chain = []
        for p in seq:
            while len(chain) >= 2 and ((chain[-1][0] - chain[-2][0]) * (p[1] - chain[-2][1])
                                       - (chain[-1][1] - chain[-2][1]) * (p[0] - chain[-2][0])) <= 0:
                chain.pop()
            chain.append(p)
        return chain

    lower = half(pts)
    upper = half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1], np.float64)


def _inside_hull(hull: np.ndarray, p: np.ndarray) -> bool:
    """Closed containment of point ``p`` in the CCW convex polygon ``hull``."""
    e = np.roll(hull, -1, axis=0) - hull
    d = p - hull
    return bool(np.all(e[:, 0] * d[:, 1] - e[:, 1] * d[:, 0] >= -_EPS))


def _inside_point_hull(points: np.ndarray, p: np.ndarray) -> bool:
    """Closed containment of ``p`` in conv(points), without building the hull: ``p`` is inside
    iff no angular gap between the directions to the points exceeds pi."""
    d = points - p
    if np.any(np.abs(d).sum(axis=1) < _EPS):
        return True
    ang = np.sort(np.arctan2(d[:, 1], d[:, 0]))
    gaps = np.diff(ang, append=ang[0] + 2 * np.pi)
    return bool(gaps.max() <= np.pi + _EPS)


class _Node:
    """One packed item in the tree: its geometry and the forces on and from it.

    mass: own weight (kg, ``carton_mass_kg``); centre: (2,) footprint centre (cells);
    supporters: ids of the items it rests on (empty on the floor); contacts: (S, 2) centroid of the
    contact region with each supporter; hull: (K, 2) support polygon of its raw contacts;
    load_f / load_m: total force from the items on it and its moment (force * point, (2,));
    passed_f (S,) / passed_m (S, 2): forces (and their moments) it passes to each supporter.
    """

    __slots__ = ("id", "mass", "centre", "top", "supporters", "contacts", "hull", "load_f", "load_m",
                 "passed_f", "passed_m")

    def __init__(self, item_id, mass, centre, top, supporters, contacts, hull):
        self.id = item_id
        self.mass = float(mass)
        self.centre = centre
        self.top = top
        self.supporters = supporters
        self.contacts = contacts
        self.hull = hull
        self.load_f = 0.0
        self.load_m = np.zeros(2)
        self.passed_f = np.zeros(len(supporters))
        self.passed_m = np.zeros((len(supporters), 2))


def _distribute(contacts: np.ndarray, total: float, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split the vertical force ``total`` acting at ``point`` over the supporters' contact
    centroids: one supporter takes all (at ``point``), two by the lever rule, more by the
    minimum-norm least-squares equilibrium (non-negative least squares if that pulls).

    contacts: (S, 2) points (cells); returns forces (S,) and their moments (S, 2).
    """
    s = contacts.shape[0]
    if s == 1:
        return np.array([total]), (total * point)[None, :]
    if s == 2:
        q0, q1 = contacts
        axis = q1 - q0
        t = float(np.clip(np.dot(point - q0, axis) / np.dot(axis, axis), 0.0, 1.0))
        f = np.array([total * (1.0 - t), total * t])
    else:
        A = np.vstack([np.ones(s), contacts[:, 0], contacts[:, 1]])
        b = total * np.array([1.0, point[0], point[1]])
        f = np.linalg.lstsq(A, b, rcond=None)[0]
        if f.min() < 0:
            from scipy.optimize import nnls  # rare branch; scipy.optimize takes a second to import

            # the point lies outside the centroids' hull: keep the force balance, fit the moments
            weight = np.array([1e4, 1.0, 1.0])[:, None]
            f = nnls(weight * A, weight[:, 0] * b)[0]
    return f, f[:, None] * contacts


class StackingTree:
    """Per-state bookkeeping of the Adaptive Stacking Tree (Zhao et al. 2022).

    Keyed by item id; ``update(state, placed_id)`` after each placement (``remove`` after each
    removal) keeps it in step with ``state``. ``validate`` only reads it.
    """

    def __init__(self):
        self.nodes: dict[int, _Node] = {}

    @classmethod
    def from_state(cls, state) -> "StackingTree":
        tree = cls()
        for item_id in state.items:
            tree.update(state, item_id)
        return tree

    # -- geometry of a resting item ---------------------------------------------------------
    @staticmethod
    def _geometry(win_h: np.ndarray, win_o: np.ndarray, x: int, y: int):
        """Support height, supporter ids, contact centroids (S, 2) and contact corner points."""
        z = int(win_h.max())
        contact = win_h == z
        corners = _corner_points(contact, x, y)
        if z == 0:
            return z, (), np.zeros((0, 2)), corners
        ii, jj = np.nonzero(contact)
        owners = win_o[ii, jj]
        ids, inv = np.unique(owners, return_inverse=True)
        cnt = np.bincount(inv).astype(np.float64)
        cx = np.bincount(inv, weights=ii + 0.5) / cnt + x
        cy = np.bincount(inv, weights=jj + 0.5) / cnt + y
        return z, tuple(int(i) for i in ids), np.stack([cx, cy], axis=1), corners

    # -- propagation ----------------------------------------------------------------------
    def _propagate(self, pending: dict[int, np.ndarray], commit: bool) -> bool:
        """Push load changes ``pending[id] = [dF, dMx, dMy]`` down, highest items first.

        Returns False at the first item whose resultant leaves its support polygon (when not
        committing); committing applies every change and returns whether all stayed inside.
        """
        heap = [(-self.nodes[i].top, i) for i in pending]
        heapq.heapify(heap)
        stable = True
        while heap:
            _, i = heapq.heappop(heap)
            node = self.nodes[i]
            delta = pending.pop(i)
            load_f = node.load_f + delta[0]
            load_m = node.load_m + delta[1:]
            if commit:
                node.load_f, node.load_m = load_f, load_m
            if not node.supporters:
                continue  # on the floor: the whole footprint bears any load on the top face
            total = node.mass + load_f
            point = (node.mass * node.centre + load_m) / total
            if not _inside_hull(node.hull, point):
                if not commit:
                    return False
                stable = False
            f, m = _distribute(node.contacts, total, point)
            df = f - node.passed_f
            dm = m - node.passed_m
            if commit:
                node.passed_f, node.passed_m = f, m
            for k, s in enumerate(node.supporters):
                if s in pending:
                    pending[s] += (df[k], dm[k, 0], dm[k, 1])
                else:
                    pending[s] = np.array([df[k], dm[k, 0], dm[k, 1]])
                    heapq.heappush(heap, (-self.nodes[s].top, s))
        return stable

    def _new_item_loads(self, mass: float, centre: np.ndarray, contacts: np.ndarray,
                        supporters: tuple) -> dict[int, np.ndarray]:
        f, m = _distribute(contacts, mass, centre)
        return {s: np.array([f[k], m[k, 0], m[k, 1]]) for k, s in enumerate(supporters)}

    def _check_sync(self, state) -> None:
        if self.nodes.keys() != state.items.keys():
            raise ValueError(f"stacking tree holds items {sorted(self.nodes)[:8]}... but the state holds "
                             f"{sorted(state.items)[:8]}...; update() it after every placement")

    # -- the interface ----------------------------------------------------------------------
    def validate(self, state, item: Item, xs, ys, rotated) -> np.ndarray:
        """(n,) bool: fits, the new item's CoG lies in its support polygon, and no item of its
        supporting subtree gets a resultant outside its own support polygon."""
        self._check_sync(state)
        xs, ys, rot, fx, fy, ph_x, ph_y, inside = _windows(state, item, xs, ys, rotated)
        h = item.dims[2]
        mass = carton_mass_kg(item, state.spec)
        bin_h = state.spec.size_cells[2]
        hm, own = state.heightmap, state.owner
        out = np.zeros(xs.shape[0], np.bool_)
        for a in np.flatnonzero(inside):
            x, y, wx, wy = int(xs[a]), int(ys[a]), int(fx[a]), int(fy[a])
            win_h = hm[x:x + wx, y:y + wy]
            z = int(win_h.max())
            if z + h > bin_h:
                continue
            if z == 0:
                out[a] = True
                continue
            z, supporters, contacts, corners = self._geometry(win_h, own[x:x + wx, y:y + wy], x, y)
            centre = np.array([x + wx / 2, y + wy / 2])
            if not _inside_point_hull(corners, centre):
                continue
            out[a] = self._propagate(self._new_item_loads(mass, centre, contacts, supporters), commit=False)
        return out

    def update(self, state, placed_id: int) -> bool:
        """Add the just-placed item ``placed_id`` of ``state`` and push its weight down.

        Returns whether every item of the subtree still holds its resultant (always true for a
        placement this tree validated)."""
        if placed_id in self.nodes:
            raise ValueError(f"item {placed_id} is already in the stacking tree")
        rec = state.items[placed_id]
        x, y, wx, wy = rec.window
        z, supporters, contacts, corners = self._geometry(rec.below_h, rec.below_o, x, y)
        centre = np.array([x + wx / 2, y + wy / 2])
        node = _Node(placed_id, carton_mass_kg(rec.item, state.spec), centre, rec.top, supporters, contacts,
                     _convex_hull(corners))
        self.nodes[placed_id] = node
        if not supporters:
            return True
        pending = self._new_item_loads(node.mass, centre, contacts, supporters)
        node.passed_f = np.array([pending[s][0] for s in supporters])
        node.passed_m = np.array([pending[s][1:] for s in supporters])
        return self._propagate(pending, commit=True)

    def remove(self, item_id: int) -> None:
        """Drop an item that nothing rests on (after ``BinState.remove``) and unload its supporters."""
        node = self.nodes.get(item_id)
        if node is None:
            raise ValueError(f"item {item_id} is not in the stacking tree")
        if node.load_f > 1e-6 * node.mass:
            raise ValueError(f"item {item_id} still carries a load of {node.load_f:.3g} kg; "
                             f"remove the items on it first")
        del self.nodes[item_id]
        pending = {s: -np.array([node.passed_f[k], *node.passed_m[k]]) for k, s in enumerate(node.supporters)}
        self._propagate(pending, commit=True)

    def resultant(self, item_id: int) -> tuple[float, np.ndarray]:
        """``(total force, (2,) point)`` of the item's weight plus the loads on it (cells)."""
        node = self.nodes[item_id]
        total = node.mass + node.load_f
        return total, (node.mass * node.centre + node.load_m) / total
