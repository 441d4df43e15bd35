"""The carried-box overlap test of grounding: the batched separating-axis test."""
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from tamp.motion.collision import BoxObstacle
from tamp.motion.ground import boxes_overlap, overlapping


def _reference(a: BoxObstacle, b: BoxObstacle, tol_m: float = 1e-6) -> bool:
    """One pair, axis by axis (the 15 separating axes of two boxes)."""
    Ra, Rb = a.X_WB.rotation().matrix(), b.X_WB.rotation().matrix()
    ha, hb = np.asarray(a.size) / 2, np.asarray(b.size) / 2
    d = b.X_WB.translation() - a.X_WB.translation()
    for u in [*Ra.T, *Rb.T] + [np.cross(x, y) for x in Ra.T for y in Rb.T]:
        n = np.linalg.norm(u)
        if n < 1e-9:
            continue
        u = u / n
        if abs(d @ u) > np.abs(Ra.T @ u) @ ha + np.abs(Rb.T @ u) @ hb - tol_m:
            return False
    return True


def _box(rng, tilt: bool) -> BoxObstacle:
    rpy = rng.uniform(-np.pi, np.pi, 3) * (np.array([1, 1, 1]) if tilt else np.array([0, 0, 1]))
    return BoxObstacle(tuple(rng.uniform(0.05, 0.4, 3)), RigidTransform(RollPitchYaw(rpy), rng.uniform(-0.4, 0.4, 3)))


def test_batched_test_agrees_with_the_pairwise_one_on_random_boxes():
    rng = np.random.default_rng(3)
    for tilt in (False, True):
        a = _box(rng, tilt)
        others = [_box(rng, tilt) for _ in range(300)]
        got = overlapping(a, others)
        want = np.array([_reference(a, b) for b in others])
        assert 20 < want.sum() < 280  # both kinds occur
        np.testing.assert_array_equal(got, want)


def test_touching_boxes_do_not_overlap_and_nested_ones_do():
    a = BoxObstacle((0.2, 0.2, 0.2), RigidTransform())
    beside = BoxObstacle((0.2, 0.2, 0.2), RigidTransform([0.2, 0.0, 0.0]))
    inside = BoxObstacle((0.05, 0.05, 0.05), RigidTransform(RollPitchYaw(0.3, 0.2, 0.7), [0.01, 0.0, 0.0]))
    on_edge = BoxObstacle((0.2, 0.2, 0.2), RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 4), [0.1 + 0.1 * np.sqrt(2) - 1e-3, 0, 0]))
    assert not boxes_overlap(a, beside)
    assert boxes_overlap(a, inside)
    assert boxes_overlap(a, on_edge)
    assert overlapping(a, []).shape == (0,)
