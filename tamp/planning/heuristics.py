"""A placement heuristic for rearrangement planning: deepest-bottom-left that avoids dead strips.

Measured on rs64, most SRP failures leave a strip between an item and a wall or a higher
neighbour that is narrower than the smallest item side (e.g. 24 + 30 = 54 of 60 cells): no
later item can use it, and no unpack set of depth 6 reopens it. ``GapAwareDBL`` ranks
LBCP-stable candidates by support height, then by the number of such strips the item would
leave, then by x and y. Its ``value`` is the utilisation (the heuristic critic), as for the other heuristics.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from tamp.packing.ems import Candidates
from tamp.packing.policies import HEURISTICS, heuristic
from tamp.packing.spec import Item
from tamp.packing.state import BinState


def _smallest_side(state: BinState, item: Item) -> int:
    smallest = state.spec.min_side()
    if smallest >= 10**9:  # a spec without an item set: the item itself is the yardstick
        smallest = min(item.dims[:2])
    return smallest


def dead_strips(state: BinState, item: Item, x: int, y: int, rotated: bool, z: int) -> int:
    """Sides (0-4) of the item at ``(x, y, z)`` that leave a dead strip: a free run at or below
    ``z`` between the item and a wall or a higher neighbour, narrower than the smallest item side."""
    fx, fy = item.footprint(rotated)
    b = state.spec.buffer_cells
    one = np.array([x], np.int64)
    return int(_dead_strips_kernel(state.heightmap, one, np.array([y], np.int64), np.array([fx + b], np.int64),
                                   np.array([fy + b], np.int64), np.array([z], np.int64),
                                   _smallest_side(state, item))[0])


@njit(cache=True)
def _run_ok(run, smallest):
    return 1 if 0 < run < smallest else 0


@njit(cache=True)
def _dead_strips_kernel(hm, xs, ys, wxs, wys, zs, smallest):
    """``dead_strips`` of windows ``(xs[n], ys[n])`` of size ``wxs[n] x wys[n]`` at ``zs[n]``: per
    side, the run of rows / columns outward from the edge whose highest cell is at most z."""
    L, W = hm.shape
    out = np.zeros(xs.shape[0], np.int64)
    for n in range(xs.shape[0]):
        x, y, fx, fy, z = xs[n], ys[n], wxs[n], wys[n], zs[n]
        count = 0
        for side in range(4):
            if side == 0:  # towards x = 0
                start, stop, step, along_x = x - 1, -1, -1, True
            elif side == 1:  # towards x = L
                start, stop, step, along_x = x + fx, L, 1, True
            elif side == 2:  # towards y = 0
                start, stop, step, along_x = y - 1, -1, -1, False
            else:  # towards y = W
                start, stop, step, along_x = y + fy, W, 1, False
            if start == stop:
                continue  # flush with the wall: no strip
            run = 0
            for i in range(start, stop, step):
                top = -1
                if along_x:
                    for j in range(y, y + fy):
                        if hm[i, j] > top:
                            top = hm[i, j]
                else:
                    for j in range(x, x + fx):
                        if hm[j, i] > top:
                            top = hm[j, i]
                if top > z:
                    break
                run += 1
            count += _run_ok(run, smallest)
        out[n] = count
    return out


class GapAwareDBL:
    """Lowest support height, then fewest dead strips (``dead_strips``), then smallest x, y."""

    name = "dbl-gap"

    def value(self, state: BinState, item: Item | None) -> float:
        return state.utilization

    def select(self, state: BinState, item: Item, candidates: Candidates, mask: np.ndarray) -> int:
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            raise ValueError(f"no stable candidate for item {item.id}; nothing to select")
        _, z = state.validate(item, candidates.x[idx], candidates.y[idx], candidates.rotated[idx])
        lowest = z == z.min()  # only the deepest candidates compete on strips
        idx, z = idx[lowest], z[lowest]
        b = state.spec.buffer_cells
        rot = candidates.rotated[idx]
        l, w = item.footprint(False)
        strips = _dead_strips_kernel(state.heightmap, candidates.x[idx].astype(np.int64),
                                     candidates.y[idx].astype(np.int64), np.where(rot, w, l).astype(np.int64) + b,
                                     np.where(rot, l, w).astype(np.int64) + b, z.astype(np.int64),
                                     _smallest_side(state, item))
        keys = (strips, candidates.x[idx], candidates.y[idx])
        return int(idx[np.lexsort(keys[::-1])[0]])


PLANNING_HEURISTICS = {"dbl-gap": GapAwareDBL}
POLICY_NAMES = sorted(HEURISTICS) + sorted(PLANNING_HEURISTICS)


def heuristic_policy(name: str, seed: int = 0):
    """A heuristic of ``tamp.packing.policies`` or of this module, by name."""
    if name in PLANNING_HEURISTICS:
        return PLANNING_HEURISTICS[name]()
    if name not in HEURISTICS:
        raise ValueError(f"unknown heuristic policy {name!r}; known: {', '.join(POLICY_NAMES)}")
    return heuristic(name, seed)
