"""The dead-strip count behind the ``dbl-gap`` heuristic, on an rs64 bin (smallest side 12)."""
from __future__ import annotations

import numpy as np

from tamp.packing.ems import candidates, stable_mask
from tamp.packing.spec import Item, preset
from tamp.packing.state import BinState
from tamp.planning.heuristics import GapAwareDBL, dead_strips


def test_strips_against_walls_and_higher_neighbours():
    s = BinState(preset("rs64"))
    item = Item(1, (24, 30, 12))
    assert dead_strips(s, item, 0, 0, False, 0) == 0  # 36 free cells beside it, 30 along y
    assert dead_strips(s, item, 6, 0, False, 0) == 1  # 6 cells to the x = 0 wall
    s.place(Item(0, (30, 60, 24)), 30, 0, False)
    assert dead_strips(s, item, 0, 0, False, 0) == 1  # 6 cells to the higher neighbour at x = 30
    assert dead_strips(s, item, 6, 0, False, 0) == 1  # flush with the neighbour, 6 to the wall
    assert dead_strips(s, item, 0, 0, False, 24) == 0  # at z = 24 the neighbour is no higher: 36 free cells
    assert dead_strips(s, Item(2, (30, 30, 12)), 0, 0, False, 0) == 0


def test_dbl_gap_prefers_the_deepest_placement_without_a_dead_strip():
    s = BinState(preset("rs64"))
    s.place(Item(0, (30, 60, 24)), 30, 0, False)
    item = Item(1, (24, 30, 12))
    c = candidates(s, item)
    m = stable_mask(s, item, c)
    a = GapAwareDBL().select(s, item, c, m)
    x, y, rot = int(c.x[a]), int(c.y[a]), bool(c.rotated[a])
    _, z = s.validate(item, [x], [y], [rot])
    assert z[0] == 0
    assert dead_strips(s, item, x, y, rot, 0) == min(
        dead_strips(s, item, int(c.x[b]), int(c.y[b]), bool(c.rotated[b]), 0)
        for b in np.flatnonzero(m) if s.validate(item, [c.x[b]], [c.y[b]], [c.rotated[b]])[1][0] == 0)


def reference_dead_strips(state, item, x, y, rotated, z):
    """``dead_strips`` as numpy profiles (the definition, written out)."""
    L, W, _ = state.spec.size_cells
    smallest = state.spec.min_side()
    fx, fy = item.footprint(rotated)
    fx, fy = fx + state.spec.buffer_cells, fy + state.spec.buffer_cells
    hm = state.heightmap
    profiles = []
    if x > 0:
        profiles.append(hm[:x, y:y + fy].max(axis=1)[::-1])
    if x + fx < L:
        profiles.append(hm[x + fx:, y:y + fy].max(axis=1))
    if y > 0:
        profiles.append(hm[x:x + fx, :y].max(axis=0)[::-1])
    if y + fy < W:
        profiles.append(hm[x:x + fx, y + fy:].max(axis=0))
    count = 0
    for prof in profiles:
        higher = np.flatnonzero(prof > z)
        run = int(higher[0]) if higher.size else prof.size
        count += 0 < run < smallest
    return count


def test_dead_strips_equal_the_profile_definition_along_episodes():
    from tamp.packing import preset
    from tamp.packing.ems import candidates, stable_mask
    from tamp.packing.sequences import generate_sequence
    from tamp.planning.rollout import place_with_policy

    rs64 = preset("rs64")
    policy = GapAwareDBL()
    checked = counted = 0
    for seed in (0, 1):
        state = BinState(rs64)
        for item in generate_sequence(rs64, 150, seed):
            c = candidates(state, item)
            idx = np.flatnonzero(stable_mask(state, item, c))
            _, z = state.validate(item, c.x[idx], c.y[idx], c.rotated[idx])
            for a, zz in zip(idx, z):
                args = (state, item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]), int(zz))
                assert dead_strips(*args) == reference_dead_strips(*args)
                checked += 1
                counted += dead_strips(*args) > 0
            if place_with_policy(state, item, policy) is None:
                break
    assert checked > 500 and counted > 50
