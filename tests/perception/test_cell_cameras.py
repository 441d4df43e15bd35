"""The cell's cameras (``tamp.sim.cell_perception.CellCameras``) in the rs64 cell's world frame."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from tamp.motion.cell import load_cell
from tamp.packing.spec import Item
from tamp.packing.state import BinState
from tamp.sim.cell_perception import CameraCheckConfig, CellCameras


@pytest.fixture(scope="module")
def cameras():
    return CellCameras(load_cell("rs64"), seed=3)


def test_carton_lying_l_across_is_believed_turned(cameras):
    # 120 x 240 x 180 mm, its l along the pick frame's x, turned 6 deg, 15 mm off the pick point
    cell_X = cameras.scene.X_WP
    size = np.array([0.12, 0.24, 0.18])
    X_true = cell_X @ RigidTransform(RotationMatrix.MakeZRotation(np.radians(6)), [0.015, -0.01, 0.09])
    item, X_est, record = cameras.perceive_carton(7, size, X_true)
    assert item == Item(7, (24, 12, 18)) and record["exact"]
    # the believed l (240 mm) lies along the true w axis
    assert abs(X_est.rotation().matrix()[:, 0] @ X_true.rotation().matrix()[:, 1]) > 0.999
    assert record["pose_error_mm"] < 2.0 and record["yaw_error_deg"] < 0.5
    assert abs(X_est.translation()[2] - X_true.translation()[2]) < 1e-6


def test_observe_and_correct_in_the_world_frame(cameras):
    state = BinState(cameras.spec)
    state.place(Item(0, (30, 24, 12)), 0, 0, False)
    state.place(Item(1, (18, 12, 24)), 36, 30, True)
    X_WB = cameras.scene.X_WB
    world = {}
    for i, rec in state.items.items():
        size, centre = state.box_pose_m(rec)
        R = RotationMatrix.MakeZRotation(np.pi / 2 if rec.placement.rotated else 0.0)
        world[i] = (np.asarray(rec.item.dims) * cameras.spec.cell_m, X_WB @ RigidTransform(R, np.asarray(centre)))
    believed = {i: X for i, (_, X) in world.items()}
    world[9] = (np.array([0.3, 0.3, 0.3]), cameras.scene.X_WP @ RigidTransform([0.0, 0.0, 0.15]))  # on the belt
    shifted = world[1][1]
    world[1] = (world[1][0], RigidTransform(shifted.rotation(), shifted.translation() + [0.0, -0.009, 0.0]))
    obs, check = cameras.observe_bin(world, state, believed)
    assert check.consistent and obs[0].status == "observed"
    assert np.linalg.norm(obs[1].pose.translation() - world[1][1].translation()) < 1.5e-3
    fix = cameras.corrections(state, obs, believed)
    assert [r["item"] for r in fix.records] == [1] and fix.stable
    assert fix.state.items[1].placement.y == 29
    assert np.linalg.norm(fix.poses[1].translation() - world[1][1].translation()) < 1.5e-3
    # the belt carton was left out of the bin render: the conveyor camera sees one carton
    item, _, record = cameras.perceive_carton(9, np.array([0.12, 0.18, 0.12]),
                                              cameras.scene.X_WP @ RigidTransform([0.0, 0.0, 0.06]))
    assert item.dims == (18, 12, 12) and record["pose_error_mm"] < 2.0


@pytest.fixture(scope="module")
def pallet_cameras():
    return CellCameras(load_cell("pallet"), CameraCheckConfig(noise=False), seed=1)


def test_pallet_cell_sees_its_largest_carton_and_not_the_pallet_beside_the_belt(pallet_cameras):
    # The pallet cell's belt ends 0.35 m from the pallet's 1.2 m (virtual) walls, within the
    # reach of a 600 mm carton: the walls must not count as the carton.
    cams = pallet_cameras
    for size in (np.array([0.6, 0.6, 0.6]), np.array([0.2, 0.3, 0.15])):
        X_true = cams.scene.carton_on_belt(size, np.radians(8), (0.02, -0.02))
        item, _, record = cams.perceive_carton(3, size, X_true)
        assert record["exact"] and record["pose_error_mm"] < 2.0, record


def test_ceiling_camera_sees_the_empty_pallet_and_not_the_belt_beside_it(pallet_cameras):
    # The belt is drawn as the cell's conveyor fixture is; drawn as wide as the conveyor
    # camera's view (1.7 m square for 600 mm cartons) it covered 2.4 % of the pallet's cells
    # at belt height in the ceiling camera's image.
    _, check = pallet_cameras.observe_bin({}, BinState(pallet_cameras.spec), {})
    assert check.max_abs_cells == 0 and check.consistent


def test_the_scene_draws_the_rim_the_cell_has():
    """The rs64 and lab pallets have a 50 mm rim; the EUR pallet has none (drawn 1.2 m high, its
    walls' tops fell into the border cells of every noisy frame)."""
    from tamp.sim.cell_perception import cell_scene, rim_height

    assert rim_height(load_cell("rs64")) == pytest.approx(0.05)
    assert rim_height(load_cell("pallet")) == 0.0
    scene = cell_scene(load_cell("pallet"))
    assert scene.camera_config.width >= 900  # 2.5 mm a pixel on the deck 2.9 m below


def test_an_observation_within_the_cameras_noise_barely_moves_a_placed_carton():
    from tamp.sim.cell_perception import POSE_GATE_SIGMAS, fuse_pose

    prior = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.4, 0.2, 0.1])
    sigma = 0.0025
    near = RigidTransform(RotationMatrix.MakeZRotation(0.3 + np.radians(0.5)), [0.4025, 0.2, 0.1])
    fused = fuse_pose(prior, near, sigma)
    step = fused.translation() - prior.translation()
    assert 0.0 < step[0] < 0.25 * 0.0025 and abs(step[1]) < 1e-12  # a Kalman step, not the observation
    # a carton that really moved (beyond the gate) is where it is seen
    far = RigidTransform(prior.rotation(), [0.4 + 1.01 * POSE_GATE_SIGMAS * np.hypot(sigma, 0.0005), 0.2, 0.1])
    assert np.allclose(fuse_pose(prior, far, sigma).translation(), far.translation())
    turned = RigidTransform(RotationMatrix.MakeZRotation(0.3 + np.radians(6)), prior.translation())
    R = fuse_pose(prior, turned, sigma).rotation().matrix()
    assert np.isclose(np.arctan2(R[1, 0], R[0, 0]), 0.3 + np.radians(6))
