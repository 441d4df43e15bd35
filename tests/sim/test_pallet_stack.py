"""The pallet's stack density, measured on the world's true carton poses."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from tamp.sim.run_folder import stack_density

X_WBin = RigidTransform([-0.6, 0.4, 0.144])  # a bin frame away from the world origin
FOOTPRINT = (1.2, 0.8)


def _at(x, y, z, rpy=(0.0, 0.0, 0.0)):
    return X_WBin @ RigidTransform(RollPitchYaw(*rpy), [x, y, z])


def test_two_stacked_cartons_fill_their_column_and_outside_cartons_do_not_count():
    a = (np.array([0.4, 0.3, 0.2]), _at(0.2, 0.15, 0.1))
    b = (np.array([0.4, 0.3, 0.25]), _at(0.2, 0.15, 0.2 + 0.125))
    on_belt = (np.array([0.6, 0.6, 0.6]), _at(-0.5, 0.4, 0.3))       # beside the pallet
    below = (np.array([0.3, 0.3, 0.3]), _at(0.6, 0.4, -0.5))          # under the deck
    out = stack_density({0: a, 1: b, 2: on_belt, 3: below}, X_WBin, FOOTPRINT)
    volume = 0.4 * 0.3 * 0.2 + 0.4 * 0.3 * 0.25
    assert out["cartons"] == 2
    assert out["volume_m3"] == pytest.approx(volume, abs=1e-6)
    assert out["height_m"] == pytest.approx(0.45, abs=1e-4)
    assert out["density"] == pytest.approx(volume / (1.2 * 0.8 * 0.45), abs=1e-4)


def test_the_height_is_the_highest_true_corner_of_a_tilted_carton():
    size = np.array([0.4, 0.4, 0.2])
    tilt = np.radians(10.0)
    out = stack_density({5: (size, _at(0.6, 0.4, 0.3, (tilt, 0.0, 0.3)))}, X_WBin, FOOTPRINT)
    top = 0.3 + 0.2 * np.sin(tilt) + 0.1 * np.cos(tilt)
    assert out["height_m"] == pytest.approx(top, abs=1e-4)
    assert out["density"] == pytest.approx(np.prod(size) / (1.2 * 0.8 * top), abs=1e-4)


def test_an_empty_bin_has_no_density_and_a_bad_footprint_is_named():
    assert stack_density({}, X_WBin, FOOTPRINT) == {"cartons": 0, "volume_m3": 0.0, "height_m": 0.0, "density": 0.0}
    with pytest.raises(ValueError, match="footprint"):
        stack_density({}, X_WBin, (1.2, -0.8))
    with pytest.raises(ValueError, match="footprint"):
        stack_density({}, X_WBin, (float("nan"), 0.8))


def test_auto_policy_without_a_checkpoint_is_the_presets_best_heuristic(tmp_path, monkeypatch):
    import tamp.sim.run_folder as rf

    monkeypatch.setattr(rf, "REPO", tmp_path)  # no policies/ here
    assert rf.resolve_policy("auto", "pallet")[1] == "dbl (no learned checkpoint for pallet)"
    assert rf.resolve_policy("auto", "rs64")[1] == "hm (no learned checkpoint for rs64)"
    with pytest.raises(ValueError, match="no checkpoint"):
        rf.resolve_policy("learned", "pallet")
