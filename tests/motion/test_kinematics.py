import numpy as np
import pytest

from tamp.motion.kinematics import A2, A3, D1, D4, D5, D6, forward, inverse, inverse_branches_many


def test_zero_configuration_is_the_known_ur_pose():
    # the arm stretched along -x: flange at (a2 + a3, -(d4 + d6), d1 - d5), flange z along -y
    T = forward(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [A2 + A3, -(D4 + D6), D1 - D5], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [-1.18425, -0.2907, 0.06085], atol=1e-12)


def test_drake_forward_kinematics_equals_the_dh_chain(cell):
    plant = cell.plant
    ctx = plant.CreateDefaultContext()
    base, flange = plant.GetFrameByName("base_link"), plant.GetFrameByName("flange")
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(ctx, q)
        X = plant.CalcRelativeTransform(ctx, base, flange).GetAsMatrix4()
        np.testing.assert_allclose(X, forward(q), atol=1e-12)


@pytest.mark.parametrize("q", [np.radians([180, -90, 90, -90, -90, 0]), np.radians([30, -60, 100, -130, -90, 45]),
                               np.radians([-120, -110, -70, 20, 80, -160])])
def test_inverse_round_trip_on_known_poses(q):
    T = forward(q)
    sols = inverse(T)
    assert len(sols) == 8
    for s in sols:
        np.testing.assert_allclose(forward(s), T, atol=1e-9)
    # the original configuration is one of the branches (modulo 2 pi)
    diff = np.abs(np.angle(np.exp(1j * (sols - q)))).max(axis=1)
    assert diff.min() < 1e-9


def test_batch_inverse_matches_single_and_marks_unreachable():
    rng = np.random.default_rng(1)
    Ts = np.array([forward(rng.uniform(-np.pi, np.pi, 6)) for _ in range(40)])
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]  # 3 m away: beyond the 1.3 m reach
    batch = inverse_branches_many(np.concatenate([Ts, far[None]]))
    assert np.isnan(batch[-1]).all()
    for T, sols in zip(Ts, batch[:-1]):
        ok = sols[~np.isnan(sols[:, 0])]
        np.testing.assert_allclose(ok, inverse(T), atol=1e-12)
        assert len(ok) >= 2


def test_ik_at_positions_of_one_orientation_matches_pose_by_pose(cell):
    from pydrake.math import RigidTransform

    X = cell.tool_pose([0.7, 0.1, 0.6], 0.4)
    positions = X.translation() + np.outer(np.linspace(0.0, 1.0, 7), [0.0, 0.0, 0.3])
    batch = cell.ik_branches_at(X.rotation(), positions)
    one_by_one = np.array([cell.ik_branches(RigidTransform(X.rotation(), p)) for p in positions])
    np.testing.assert_allclose(batch, one_by_one, atol=1e-12)
    np.testing.assert_allclose(cell.ik_branches_many([RigidTransform(X.rotation(), p) for p in positions]), batch,
                               atol=1e-12)
    assert np.isfinite(batch).any()
