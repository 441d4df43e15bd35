"""Rendered heightmaps against the truth, the noise model, bad depth images, carton sizes."""
import numpy as np
import pytest
from pydrake.math import RigidTransform

from tamp.packing.spec import Item, preset
from tamp.packing.state import BinState
from tamp.perception.heightmap import PinholeCamera, check_depth, depth_to_heightmap, fill_holes
from tamp.perception.noise import DepthNoise
from tamp.perception.scene import PerceptionScene

SPEC = preset("rs64")


@pytest.fixture(scope="module")
def scene():
    return PerceptionScene(SPEC)


def known_state() -> BinState:
    """Boxes on the floor, a stack of three and a box bridging two supports."""
    s = BinState(SPEC)
    s.place(Item(0, (30, 30, 12)), 0, 0, False)
    s.place(Item(1, (24, 18, 18)), 3, 6, False)
    s.place(Item(2, (12, 12, 12)), 8, 9, False)
    s.place(Item(3, (12, 24, 30)), 36, 0, False)
    s.place(Item(4, (12, 24, 30)), 48, 0, False)
    s.place(Item(5, (24, 18, 12)), 36, 3, False)
    s.place(Item(6, (18, 12, 24)), 20, 36, True)
    return s


def test_rendered_known_scene_equals_truth(scene):
    state = known_state()
    hm = scene.heightmap(state)
    assert hm.shape == (60, 60) and hm.dtype == np.int32
    np.testing.assert_array_equal(hm, state.heightmap)


def test_noisy_heightmap_within_one_cell(scene):
    state = known_state()
    hm = scene.heightmap(state, DepthNoise(), np.random.default_rng(3))
    assert np.mean(np.abs(hm - state.heightmap) <= 1) >= 0.98


def test_scene_follows_state_changes(scene):
    state = known_state()
    scene.heightmap(state)
    state.remove(2)
    state.place(Item(7, (12, 12, 18)), 40, 40, False)
    np.testing.assert_array_equal(scene.heightmap(state), state.heightmap)
    np.testing.assert_array_equal(scene.heightmap(BinState(SPEC)), np.zeros((60, 60), np.int32))


def test_noise_is_seeded_and_bounded(scene):
    depth = scene.render_bin()
    a = DepthNoise().apply(depth, np.random.default_rng(7))
    b = DepthNoise().apply(depth, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    valid = np.isfinite(depth) & (depth > 0)
    dropped = valid & (a == 0)
    assert 0.005 < dropped.sum() / valid.sum() < 0.02
    kept = valid & (a > 0)
    sigma = 0.0015 * depth[kept] ** 2
    assert np.mean(np.abs(a[kept] - depth[kept]) <= 4 * sigma + 0.0005) > 0.999
    assert np.allclose(np.round(a[kept] * 1000), a[kept] * 1000, atol=1e-3)


def _camera(w=8, h=6) -> PinholeCamera:
    return PinholeCamera(w, h, 10.0, 10.0, (w - 1) / 2, (h - 1) / 2, np.eye(4))


def test_nan_depth_is_rejected():
    depth = np.ones((6, 8), np.float32)
    depth[2, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        check_depth(depth, _camera())


def test_wrongly_shaped_depth_is_rejected():
    with pytest.raises(ValueError, match=r"shape \(5, 8\)"):
        depth_to_heightmap(np.ones((5, 8), np.float32), _camera(), (4, 4), 0.01)
    with pytest.raises(ValueError, match="2-D"):
        check_depth(np.ones(48, np.float32), _camera())
    with pytest.raises(ValueError, match="negative"):
        check_depth(-np.ones((6, 8), np.float32), _camera())


def test_scene_rejects_bad_depth(scene):
    with pytest.raises(ValueError, match="NaN"):
        scene.depth_to_heightmap(np.full((480, 480), np.nan, np.float32))
    with pytest.raises(ValueError, match="shape"):
        scene.depth_to_heightmap(np.ones((480, 640), np.float32))


def test_shadow_is_filled_from_the_surface_beyond_it():
    # Nadir far off at -x: the occluder (50) at x = 2 casts its shadow over x = 3, 4; beyond it the floor.
    hm = np.zeros((8, 3))
    hm[2] = 50.0
    valid = np.ones((8, 3), bool)
    valid[3:5] = False
    hm[5:] = 12.0
    out = fill_holes(hm, valid, (-100.0, 1.5))
    np.testing.assert_array_equal(out[3:5], 12.0)
    np.testing.assert_array_equal(out[valid], hm[valid])


def test_carton_absent_is_an_error(scene):
    scene.set_carton((0.3, 0.3, 0.3), RigidTransform([5.0, 5.0, 0.15]))  # far off the belt and out of view
    with pytest.raises(ValueError, match="no carton"):
        scene.estimate_carton()


def test_carton_size_must_be_three_positive_lengths(scene):
    with pytest.raises(ValueError, match="carton size"):
        scene.set_carton((0.3, -0.1, 0.3), RigidTransform())
