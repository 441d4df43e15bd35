"""LBCP on the grid is sound on the physical boxes: every placement it accepts is stable in the
exact reference computed on the real rectangles (buffers, shrink and real-sized cartons)."""
import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from packing_builders import hand_spec, preset
from physical_reference import PhysicalReference, inside
from tamp.packing import BinState, Item, candidates
from tamp.packing.lbcp import HEIGHT_Q

# sides in mm on 10 mm cells: whole cells and 1 mm either side of them
REAL_SIDES_MM = (80, 81, 89, 90, 99, 100, 101, 119, 120, 121, 155, 160)


def _items(kind: str, rng, n: int):
    for k in range(n):
        if kind == "cells":
            yield Item(k, tuple(int(v) for v in rng.choice((8, 9, 10, 12, 16), 3)))
        else:
            yield Item.of_size(k, [Fraction(int(v), 10) for v in rng.choice(REAL_SIDES_MM, 3)])


def _soundness_run(spec, kind: str, seed: int):
    """Random stable loading; every candidate's verdict compared with the reference."""
    rng = np.random.default_rng(seed)
    state = BinState(spec)
    ref = PhysicalReference(state)
    accepted = tight = 0
    for item in _items(kind, rng, 40):
        c = candidates(state, item, mode="all")
        sub = rng.choice(c.x.size, min(40, c.x.size), replace=False)
        ce = candidates(state, item)
        xs = np.concatenate([c.x[sub], ce.x[ce.fits]])
        ys = np.concatenate([c.y[sub], ce.y[ce.fits]])
        rot = np.concatenate([c.rotated[sub], ce.rotated[ce.fits]])
        ok, _ = state.validate(item, xs, ys, rot)
        for a in np.flatnonzero(ok):
            args = (item, int(xs[a]), int(ys[a]), bool(rot[a]))
            assert ref.stable(*args), (spec.buffer_cells, spec.shrink_cells, kind, args)
        accepted += int(ok.sum())
        if ok.any():
            a = rng.choice(np.flatnonzero(ok))
            args = (item, int(xs[a]), int(ys[a]), bool(rot[a]))
            z_ref, hull, _ = ref.support(*args)
            rec = state.place(*args)
            ref.add(*args)
            # the grid rests the box where the boxes do, and its load-bearing polygon is physical
            assert Fraction(rec.z_q, HEIGHT_Q) == z_ref
            assert all(inside(hull, (Fraction(int(px)), Fraction(int(py)))) for px, py in rec.lbcp)
            tight += z_ref > 0
    return accepted, tight, len(state.items)


@pytest.mark.parametrize("buffer, shrink", [(0, 0), (1, 0), (2, 0), (3, 0), (1, 1), (0, 1), (3, 1)])
@pytest.mark.parametrize("kind", ["cells", "real"])
def test_accepted_placements_are_stable_on_the_physical_boxes(buffer, shrink, kind):
    spec = hand_spec((36, 36, 40), buffer_cells=buffer, shrink_cells=shrink)
    accepted = stacked = placed = 0
    for seed in range(2):
        a, t, p = _soundness_run(spec, kind, seed)
        accepted, stacked, placed = accepted + a, stacked + t, placed + p
    assert placed >= 16 and stacked >= 4  # boxes were stacked, not only set on the floor
    assert accepted >= 100


def test_buffer_without_shrink_rejects_the_overhanging_cog():
    # rs64 with a 1-cell buffer and no shrink: A's real edge is at x = 24.5 (centred in 25 cells)
    spec = dataclasses.replace(preset("rs64"), buffer_cells=1, shrink_cells=0)
    state = BinState(spec)
    ref = PhysicalReference(state)
    a = Item(0, (24, 24, 12))
    state.place(a, 0, 0, False)
    ref.add(a, 0, 0, False)
    b = Item(1, (12, 12, 12))
    # at x = 17 B's CoG box reaches x = 24.7 (0.2 cells past A's edge); at x = 16 it reaches 23.7
    assert not ref.stable(b, 17, 0, False) and not state.is_stable(b, 17, 0, False)
    assert ref.stable(b, 16, 0, False) and state.is_stable(b, 16, 0, False)
