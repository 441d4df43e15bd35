"""The real-robot extensions: shrunk-window contact consistency and buffer space."""
import itertools

import numpy as np
import pytest

from packing_builders import hand_spec, preset, put, random_loading, reference_validate, with_
from tamp.packing import BinState, Item


def _as_spec(state: BinState, spec) -> BinState:
    """The same maps and items judged under another spec (e.g. with the shrink check on)."""
    other = BinState(spec)
    other.heightmap[:] = state.heightmap
    other.height_q[:] = state.height_q
    other.feasible[:] = state.feasible
    other.owner[:] = state.owner
    other.items = dict(state.items)
    return other


def _frame():
    """A 1-cell-wide ring of 5-high boxes around the window [0,10)^2, floor inside."""
    state = BinState(hand_spec())
    put(state, 0, (10, 1, 5), 0, 0)
    put(state, 1, (10, 1, 5), 0, 9)
    put(state, 2, (1, 8, 5), 0, 1)
    put(state, 3, (1, 8, 5), 9, 1)
    return state


def test_shrink_rejects_when_full_and_shrunk_window_heights_differ():
    plain = _frame()
    lid = Item(9, (10, 10, 2))
    # full window: max 5 on the ring, the ring's corners span the whole footprint -> stable
    assert plain.is_stable(lid, 0, 0, False)
    shrunk = _as_spec(plain, hand_spec(shrink_cells=1))
    # shrunk window [1, 9)^2: max 0 != 5, the contact set depends on a 1-cell size error -> rejected
    assert shrunk.heightmap[1:9, 1:9].max() == 0
    assert not shrunk.is_stable(lid, 0, 0, False)
    assert not reference_validate(shrunk, lid, 0, 0, False)


def test_shrink_takes_contacts_from_the_shrunk_window():
    plain = BinState(hand_spec())
    put(plain, 0, (1, 10, 5), 0, 0)   # a 1-cell strip under the window's edge column
    put(plain, 1, (5, 10, 5), 5, 0)   # and a wide support on the other side
    item = Item(9, (10, 10, 2))       # CoG box x in [4, 6]
    assert plain.is_stable(item, 0, 0, False)  # hull x in [0, 10]
    shrunk = _as_spec(plain, hand_spec(shrink_cells=1))
    # same maximum in both windows, but contacts from x in [1, 9) only: hull x in [5, 9]
    assert not shrunk.is_stable(item, 0, 0, False)
    assert not reference_validate(shrunk, item, 0, 0, False)
    # moved so that the wide support carries the box, it passes with the shrink check too
    assert shrunk.is_stable(Item(10, (6, 10, 2)), 4, 0, False)


def test_shrink_keeps_fully_supported_placements():
    state = BinState(hand_spec(shrink_cells=1))
    put(state, 0, (12, 12, 5), 0, 0)
    assert state.is_stable(Item(1, (8, 8, 3)), 2, 2, False)
    assert state.is_stable(Item(1, (12, 12, 3)), 0, 0, False)


@pytest.mark.parametrize("spec", [with_(preset("rs64"), buffer_cells=2), preset("lab")], ids=["rs64+buffer2", "lab"])
def test_buffer_keeps_clearance_between_boxes(spec):
    b = spec.buffer_cells * spec.cell_m
    boxes = []
    for seed in range(3):
        state = random_loading(spec, 120, seed)
        assert len(state.items) >= 8
        poses = [state.box_pose_m(rec) for rec in state.items.values()]
        boxes.append(len(poses))
        L, W, _ = (n * spec.cell_m for n in spec.size_cells)
        for size, centre in poses:
            lo = np.subtract(centre, np.divide(size, 2))
            hi = np.add(centre, np.divide(size, 2))
            assert lo[0] >= b / 2 - 1e-9 and lo[1] >= b / 2 - 1e-9
            assert hi[0] <= L - b / 2 + 1e-9 and hi[1] <= W - b / 2 + 1e-9
        for (s1, c1), (s2, c2) in itertools.combinations(poses, 2):
            z_overlap = min(c1[2] + s1[2] / 2, c2[2] + s2[2] / 2) - max(c1[2] - s1[2] / 2, c2[2] - s2[2] / 2)
            if z_overlap <= 1e-9:
                continue  # stacked, not side by side
            gap_x = abs(c1[0] - c2[0]) - (s1[0] + s2[0]) / 2
            gap_y = abs(c1[1] - c2[1]) - (s1[1] + s2[1]) / 2
            assert max(gap_x, gap_y) >= b - 1e-9
    assert sum(boxes) >= 30


def test_without_buffer_boxes_touch():
    state = random_loading(preset("rs64"), 120, 0)
    poses = [state.box_pose_m(rec) for rec in state.items.values()]
    gaps = []
    for (s1, c1), (s2, c2) in itertools.combinations(poses, 2):
        if abs(c1[2] - c2[2]) < 1e-9:
            gaps.append(max(abs(c1[0] - c2[0]) - (s1[0] + s2[0]) / 2, abs(c1[1] - c2[1]) - (s1[1] + s2[1]) / 2))
    assert min(gaps) == pytest.approx(0.0, abs=1e-9)
