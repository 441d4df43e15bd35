"""The pallet cell's episode with real-sized cartons (millimetre sizes, known masses)."""
from fractions import Fraction

import numpy as np
import pytest

from tamp.packing.policies import heuristic
from tamp.packing.spec import Item


@pytest.fixture(scope="module")
def episode():
    from tamp.motion.cell import load_cell
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    return CellEpisode(load_cell("pallet"), heuristic("dbl", 0), EpisodeConfig(seed=0, record=False))


@pytest.mark.parametrize("carton_id, size_mm", list(enumerate([(335, 203, 208), (203, 335, 208), (598, 401, 150)])))
def test_an_arriving_real_sized_carton_is_believed_at_its_declared_size_and_mass(episode, carton_id, size_mm):
    """The conveyor camera rounds its measurement to cells (335 mm -> 33 cells); the belief must
    not be smaller than the carton, or the planner packs it into its neighbour's cells."""
    from tamp.sim.episode_result import EpisodeResult

    true = Item.of_size(carton_id, [Fraction(s, 10) for s in size_mm], mass_kg=6.3)
    item = episode._arrive(true, EpisodeResult("pallet", episode.state))
    l, w, h = (Fraction(s, 10) for s in size_mm)
    assert tuple(item.extent) == (max(l, w), min(l, w), h) and item.mass_kg == 6.3
    np.testing.assert_allclose(sorted(episode.on_belt.size[:2]), sorted(np.array(size_mm[:2]) / 1e3), atol=1e-12)
    # the estimated pose puts the believed box's l along the carton's longer side
    true_size, X_WC = episode.world.boxes()[true.id]
    R = X_WC.rotation().matrix() @ np.diag(true_size)
    longer_W = R[:, int(np.argmax(true_size[:2]))]
    seen_l_W = episode.on_belt.X_WB.rotation().matrix()[:, 0]
    assert abs(abs(float(longer_W[:2] @ seen_l_W[:2])) / np.linalg.norm(longer_W[:2]) - 1.0) < 0.01
    episode.world.pick(true.id)  # off the belt for the next arrival
