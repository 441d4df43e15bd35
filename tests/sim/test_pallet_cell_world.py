"""The EUR-pallet cell in the physical world: a homogeneous layer placed flush, cartons of real
height let go just above their support, the default generated pallet, and a ceiling camera that
sees the pallet (and a carton taken away behind the belief's back)."""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import Item
from tamp.packing.state import BinState

BUDGET_S = 10.0  # a wall-clock grounding budget that machine load cannot decide


@pytest.fixture(scope="module")
def cell():
    from tamp.motion.cell import load_cell

    return load_cell("pallet")


def _episode(cell, items, **config):
    """An episode of ``tamp demo``'s policy (``auto``) without the recording."""
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig
    from tamp.sim.run_folder import resolve_policy

    cfg = EpisodeConfig(record=False, grounding_budget_s=BUDGET_S, **config)
    episode = CellEpisode(cell, resolve_policy("auto", cell.spec.name, cfg.seed)[0], cfg)
    return episode, episode.run(items)


def test_a_homogeneous_layer_is_placed_flush(cell):
    """16 cartons of 300 x 200 x 200 mm fill the 1200 x 800 mm deck: each lowered beside and
    between its neighbours, nothing refused, nothing touched in the world."""
    items = [Item(i, (30, 20, 20), mass_kg=5.0) for i in range(16)]
    episode, result = _episode(cell, items)
    summary = result.summary()
    assert summary["items_packed"] == 16, result.stop_reason
    assert {rec.placement.z for rec in result.state.items.values()} == {0}  # one layer
    assert summary["grounding_failures"] == 0 and summary["world_collisions"] == 0
    assert summary["world_collapses"] == 0
    assert result.details()["heightmap_inconsistent_ops"] == 0


def test_a_carton_of_real_height_is_let_go_just_above_its_support(cell):
    """300 x 200 x 171 mm cartons (18 cells high, 171 mm real): those on the second layer land on a
    real top 9 mm below their support's cell height; each is let go the release height above what it
    lands on, so it falls that far (the planned pose on the cells' height dropped them 12 mm)."""
    from tamp.sim.world import WorldConfig

    items = [Item.of_size(i, (30, 20, Fraction(171, 10)), 5.0, cell.spec.gap_cells()) for i in range(12)]
    episode, result = _episode(cell, items)
    assert len(result.state.items) == 12, result.stop_reason
    on_top = [r for r in result.ops if result.state.items[r.item].placement.z > 0]
    assert on_top, "the second layer"
    release = 1e3 * WorldConfig().release_height_m
    drops = [r.release_drop_mm for r in result.ops]
    assert max(drops) <= release + 1.0 and min(drops) >= release - 1.0, drops
    assert result.summary()["world_collapses"] == 0


def test_the_default_pallet_demo_builds_a_pallet(cell):
    """The default generated order (seed 0): at least 25 packed in the world, nothing collided or
    collapsed, every carton let go at most 5 mm above what it lands on, and the ceiling camera's
    frames consistent with the belief (with the bin's walls rendered 1.2 m high and the check over
    every cell, every pallet frame was inconsistent)."""
    from tamp.sim.demo import DEFAULT_SEED, default_length

    spec = cell.spec
    items = generate_sequence(spec, default_length(spec), DEFAULT_SEED)
    episode, result = _episode(cell, items, seed=DEFAULT_SEED)
    summary = result.summary()
    assert summary["items_packed"] >= 25, result.stop_reason
    assert summary["world_collisions"] == 0 and summary["world_collapses"] == 0
    assert summary["release_drop_mm"]["max"] <= 5.0
    assert result.details()["heightmap_inconsistent_ops"] <= 0.05 * len(result.ops)


@pytest.fixture(scope="module")
def cameras(cell):
    from tamp.sim.cell_perception import CellCameras

    return CellCameras(cell, seed=4)  # with the depth noise model


def _stack(cell):
    state = BinState(cell.spec)
    for i, (x, y) in enumerate([(0, 0), (40, 0), (0, 30), (80, 40)]):
        state.place(Item.of_size(i, (Fraction(397, 10), Fraction(287, 10), Fraction(233, 10)), 8.0,
                                 cell.spec.gap_cells()), x, y, False)
    boxes = {i: cell.box_pose_in_world(state, rec) for i, rec in state.items.items()}
    return state, boxes


def test_the_ceiling_camera_sees_the_pallet_as_believed(cell, cameras):
    """Noisy depth of the pallet 2.9 m below the camera: no frame disagrees with a true belief."""
    state, boxes = _stack(cell)
    _, check = cameras.observe_bin(boxes, state)
    assert check.consistent and check.mismatch_fraction < 0.005, check


def test_a_carton_taken_away_behind_the_beliefs_back_is_flagged(cell, cameras):
    state, boxes = _stack(cell)
    del boxes[3]
    _, check = cameras.observe_bin(boxes, state)
    assert not check.consistent and check.max_abs_cells >= 20, check


def test_a_refused_place_is_remembered_while_nothing_near_it_changes(cell):
    """The refusal memory's key: the same for a carton of the same size while the belief within
    REFUSAL_REACH_M of the place is unchanged; another once a carton lands near it."""
    from tamp.packing.policies import heuristic
    from tamp.sim.cell_episode import REFUSAL_REACH_M, CellEpisode, EpisodeConfig

    episode = CellEpisode(cell, heuristic("dbl"), EpisodeConfig(record=False, cameras=False, simulate=False))
    state = BinState(cell.spec)
    item, twin = Item(1, (30, 20, 20)), Item(2, (30, 20, 20))
    key = episode._refusal_key(state, item, 40, 30, False)
    assert episode._refusal_key(state, twin, 40, 30, False) == key
    assert episode._refusal_key(state, Item(3, (30, 21, 20)), 40, 30, False) != key
    far = int(REFUSAL_REACH_M / cell.spec.cell_m) + 1
    state.place(Item(4, (10, 10, 10)), 40 + 30 + far, 30, False)  # beyond the reach
    assert episode._refusal_key(state, twin, 40, 30, False) == key
    state.place(Item(5, (10, 10, 10)), 40, 30 + 20 + 5, False)  # 5 cells beside it
    assert episode._refusal_key(state, twin, 40, 30, False) != key
