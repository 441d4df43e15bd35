"""The conveyor camera's carton estimate: size and pose on every rs64 footprint at random poses."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from tamp.packing.spec import preset
from tamp.perception.carton import pose_error
from tamp.perception.noise import DepthNoise
from tamp.perception.scene import PerceptionScene, conveyor_at

SPEC = preset("rs64")
SIDES = (12, 18, 24, 30)
X_WB = RigidTransform([0.4, -0.3, 0.05])
# A pick frame turned 90 deg against the bin, so that a frame mix-up shows.
X_WP = RigidTransform(RotationMatrix.MakeZRotation(np.pi / 2), [0.25, 0.68, 0.6])


@pytest.fixture(scope="module")
def scene():
    return PerceptionScene(SPEC, conveyor=conveyor_at(X_WB.inverse() @ X_WP), X_WB=X_WB)


def test_pose_and_size_on_every_footprint(scene):
    rng = np.random.default_rng(5)
    errors = []
    for l in SIDES:
        for w in SIDES:
            h = int(rng.choice(SIDES))
            size = np.array([l, w, h]) * SPEC.cell_m
            X_true = scene.carton_on_belt(size, np.radians(rng.uniform(-10, 10)), rng.uniform(-0.02, 0.02, 2))
            scene.set_carton(size, X_true)
            est = scene.estimate_carton(noise=DepthNoise(), rng=rng)
            X_est = scene.X_WP @ est.X_PC
            err_mm, err_deg, exact = pose_error(est.dims_cells, X_est, size, X_true, SPEC.cell_m)
            assert est.dims_cells == (max(l, w), min(l, w), h), (l, w, h)
            assert exact, (l, w, h)   # the believed l lies along the true longer side
            assert abs(X_est.translation()[2] - X_true.translation()[2]) < 1e-9
            errors.append((err_mm, err_deg))
    errors = np.array(errors)
    assert errors[:, 0].max() < 3.0 and errors[:, 1].max() < 1.0, errors.max(axis=0)


def test_yaw_stays_on_one_side_of_the_l_across_belt_turn(scene):
    # A carton whose l lies across the belt's x (l < w as it arrives) turned by -5 and +5 deg:
    # the estimate's yaw (pick frame) is near 90 deg both times, not -90 once.
    size = np.array([0.12, 0.3, 0.18])
    yaws = []
    for yaw in np.radians([-5.0, 5.0]):
        scene.set_carton(size, scene.carton_on_belt(size, yaw))
        yaws.append(np.degrees(scene.estimate_carton().yaw_rad))
    np.testing.assert_allclose(yaws, [85.0, 95.0], atol=0.5)


def test_pose_error_counts_a_turned_belief_as_wrong():
    X = RigidTransform([0.1, 0.2, 0.3])
    turned = RigidTransform(RotationMatrix.MakeZRotation(np.pi / 2), [0.1, 0.2, 0.3])
    size = np.array([0.3, 0.12, 0.18])
    assert pose_error((30, 12, 18), X, size, X, 0.01)[2]
    assert not pose_error((30, 12, 18), turned, size, X, 0.01)[2]
    assert pose_error((12, 30, 18), turned, size, X, 0.01)[2]
