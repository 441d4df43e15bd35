"""The pallet cell: a UR20-class arm whose model matches its DH chain and reaches the whole pallet."""
import itertools

import numpy as np
import pytest
from pydrake.math import RigidTransform

from tamp.motion.grasps import QUARTER_TURNS, top_grasp
from tamp.motion.kinematics import UR10E, UR20, forward, inverse


@pytest.fixture(scope="module")
def pallet_cell():
    from tamp.motion.cell import load_cell

    return load_cell("pallet")


def test_the_cell_uses_the_ur20_chain_and_its_urdf_equals_it(pallet_cell):
    c = pallet_cell
    assert c.dh == UR20 and c.spec.name == "pallet"
    ctx = c.plant.CreateDefaultContext()
    base, flange = c.plant.GetFrameByName("base_link"), c.plant.GetFrameByName("flange")
    rng = np.random.default_rng(1)
    for _ in range(30):
        q = rng.uniform(-np.pi, np.pi, 6)
        c.plant.SetPositions(ctx, q)
        X = c.plant.CalcRelativeTransform(ctx, base, flange).GetAsMatrix4()
        np.testing.assert_allclose(X, forward(q, UR20), atol=1e-12)
        assert np.abs(forward(q, UR10E) - X).max() > 0.05  # the UR10e chain is another arm
        for s in inverse(X, UR20):
            np.testing.assert_allclose(forward(s, UR20), X, atol=1e-9)


def test_every_pallet_position_is_reachable_tool_down(pallet_cell):
    """The largest and smallest cartons at the pallet's corners, edge middles and centre, on the
    deck and with their top at 1.2 m: the top-face grasp and 0.65 m above it (a carried 600 mm
    carton's clearance) have IK solutions within the joint limits, for some tool yaw."""
    c = pallet_cell
    L, W, H = c.spec.size_cells
    poses = []
    for side, h in ((60, 60), (15, 15), (60, 15)):
        xs, ys = (0, (L - side) // 2, L - side), (0, (W - side) // 2, W - side)
        for x, y, z in itertools.product(xs, ys, (0, H - h)):
            size = np.array([side, side, h]) * c.spec.cell_m
            X_WB = c.X_WBin @ RigidTransform((np.array([x, y, z]) + np.array([side, side, h]) / 2) * c.spec.cell_m)
            grasps = [top_grasp(size, X_WB, yaw) for yaw in QUARTER_TURNS]
            poses.append(grasps + [RigidTransform(g.rotation(), g.translation() + [0, 0, 0.65]) for g in grasps])
    sols = c.ik_branches_many([X for group in poses for X in group]).reshape(len(poses), 2, 4, 8, 6)
    lo, hi = c.limits.lower, c.limits.upper
    inside = ~np.isnan(sols[..., 0]) & np.all((sols >= lo - 1e-9) & (sols <= hi + 1e-9), axis=-1)
    reachable = (inside[:, 0] & inside[:, 1]).any(axis=(1, 2))
    assert reachable.all(), f"{(~reachable).sum()} of {len(poses)} pallet positions unreachable"


def test_conveyor_and_staging_hold_the_largest_carton_within_reach(pallet_cell):
    c = pallet_cell
    size = np.array([0.6, 0.6, 0.6])
    for X_W in [c.X_WConveyorPick, *c.X_WStagingSlots]:
        X_WB = X_W @ RigidTransform([0, 0, size[2] / 2])
        assert any(len(c.ik(top_grasp(size, X_WB, yaw))) for yaw in QUARTER_TURNS), X_W.translation()
    # neighbouring staging slots are at least a 600 mm carton apart
    slots = np.array([X.translation() for X in c.X_WStagingSlots])
    gaps = [np.abs(a - b)[:2].max() for a, b in itertools.combinations(slots, 2)]
    assert min(gaps) >= 0.6


def test_the_pallet_is_filled_from_its_far_corner_towards_the_arm(pallet_cell):
    """The bin frame's origin (where the policies start filling) is the pallet corner farthest
    from the base axis and bin y points at the arm: new cartons go in front of the stacks, where
    the wrist (above and towards the base from the tool tip) has free space. Near edge 0.4 m."""
    c = pallet_cell
    L, W, _ = np.array(c.spec.size_cells) * c.spec.cell_m
    corners = np.array([(c.X_WBin @ RigidTransform([x, y, 0.0])).translation()[:2] for x in (0, L) for y in (0, W)])
    radial = np.linalg.norm(corners, axis=1)
    assert np.argmax(radial) == 0  # the origin
    y_W = c.X_WBin.rotation().matrix()[:2, 1]
    assert y_W[1] < -0.999 and corners[:, 1].min() > 0  # the pallet at +y, bin y along -y
    assert np.abs(corners[:, 1]).min() == pytest.approx(0.4)
