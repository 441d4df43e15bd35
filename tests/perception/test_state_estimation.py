"""Carton poses from the ceiling camera's depth of a rendered stack, and re-registration."""
import numpy as np
import pytest
from pydrake.math import RigidTransform

from tamp.packing.spec import Item, preset
from tamp.packing.state import BinState
from tamp.perception.noise import DepthNoise
from tamp.perception.scene import PerceptionScene, bin_camera, looking_down
from tamp.perception.state_estimation import CartonObservation, reregister, symbolic_poses

SPEC = preset("rs64")
X_WB = RigidTransform([0.4, -0.3, 0.05])


@pytest.fixture(scope="module")
def scene():
    # the cell's ceiling camera: 2.2 m over the floor above the bin centre
    return PerceptionScene(SPEC, camera=bin_camera(SPEC, looking_down([0.3, 0.3, 2.15])), X_WB=X_WB)


def stack() -> BinState:
    """Cartons on the floor, a stack of three, a bridge over two flush tall cartons, one turned."""
    s = BinState(SPEC)
    for i, (dims, x, y, rot) in enumerate([((30, 30, 12), 0, 0, False), ((24, 18, 18), 3, 6, False),
                                           ((12, 12, 12), 8, 9, False), ((12, 24, 30), 36, 0, False),
                                           ((12, 24, 30), 48, 0, False), ((24, 18, 12), 36, 3, False),
                                           ((18, 12, 24), 20, 36, True)]):
        s.place(Item(i, dims), x, y, rot)
    return s


def world_of(state: BinState, moved=None, clearance_m=0.0) -> dict:
    """``{id: (size_m, X_WC)}`` of the state's cartons, ``moved`` ({id: (dx, dy) m, world})
    shifted, ``clearance_m`` shorter in l and w than their cells."""
    boxes = {}
    for i, X_BC in symbolic_poses(state).items():
        d = np.asarray((moved or {}).get(i, (0.0, 0.0)) + (0.0,))
        size = np.array(state.items[i].item.dims) * SPEC.cell_m - [clearance_m, clearance_m, 0.0]
        boxes[i] = (size, X_WB @ RigidTransform(X_BC.rotation(), X_BC.translation() + d))
    return boxes


def observe(scene, state, world, seed=0, clearance_m=0.0):
    depth = DepthNoise().apply(scene.render_bin(world), np.random.default_rng(seed))
    return scene.observe_cartons(depth, state, clearance_m=clearance_m)


@pytest.mark.parametrize("seed,clearance_m", [(0, 0.0), (1, 0.002)])
def test_unmoved_stack_yields_no_correction(scene, seed, clearance_m):
    state = stack()
    obs = observe(scene, state, world_of(state, clearance_m=clearance_m), seed, clearance_m)
    assert sum(o.status != "hidden" for o in obs.values()) == 7
    for o in obs.values():
        assert np.abs(o.offset_m).max() < 2.5e-3 and abs(np.degrees(o.yaw_rad)) < 0.5, o.to_dict()
    out = reregister(state, obs)
    assert out.records == [] and out.stable
    np.testing.assert_array_equal(out.state.heightmap, state.heightmap)


def test_shifted_carton_is_reregistered_at_its_cells(scene):
    state = stack()
    obs = observe(scene, state, world_of(state, {6: (0.008, 0.0)}))
    assert obs[6].status == "observed"
    # carton 6 is turned: its own -y axis is the bin's +x
    assert abs(obs[6].offset_m[1] + 0.008) < 1.5e-3 and abs(obs[6].offset_m[0]) < 1.5e-3
    out = reregister(state, obs)
    assert [r["item"] for r in out.records] == [6]
    assert out.records[0]["from"] == [20, 36, 0, True] and out.records[0]["to"] == [21, 36, 0, True]
    p = out.state.items[6].placement
    assert (p.x, p.y, p.z, p.rotated) == (21, 36, 0, True)
    assert out.stable and out.moved_by_support == []
    assert np.linalg.norm(out.poses[6].translation()[:2] - (state.box_pose_m(state.items[6])[1][0] + 0.008,
                                                             state.box_pose_m(state.items[6])[1][1])) < 1.5e-3
    assert state.items[6].placement.x == 20   # the input belief is left as it was


def test_covered_carton_is_hidden_and_keeps_its_belief(scene):
    state = BinState(SPEC)
    state.place(Item(0, (24, 24, 12)), 10, 10, False)
    state.place(Item(1, (24, 24, 12)), 10, 10, False)
    obs = observe(scene, state, world_of(state, {0: (0.01, 0.0)}))
    assert obs[0].status == "hidden" and obs[1].status == "observed"
    assert reregister(state, obs).records == []


def test_reregistered_support_rejudges_what_rests_on_it():
    state = BinState(SPEC)
    state.place(Item(0, (12, 12, 12)), 0, 0, False)
    state.place(Item(1, (12, 12, 12)), 0, 0, False)
    believed = symbolic_poses(state)
    X0 = believed[0]
    seen = RigidTransform(X0.rotation(), X0.translation() + [0.07, 0.0, 0.0])
    obs = {0: CartonObservation(0, "observed", seen, (0.07, 0.0)), 1: CartonObservation(1, "observed", believed[1])}
    out = reregister(state, obs)
    assert out.state.items[0].placement.x == 7
    # carton 1 stays at its cells on carton 0's top, now over 5 of its 12 columns: its CoG is off the support
    assert out.state.items[1].placement.z == 12 and out.unstable == [1] and not out.stable


def test_a_belief_that_follows_the_camera_still_keeps_to_the_cells():
    state = BinState(SPEC)
    state.place(Item(0, (12, 12, 12)), 10, 10, False)
    X = symbolic_poses(state)[0]
    for shift, cells in ((0.0055, 10), (0.0065, 11)):
        # the belief is where the camera saw the carton last, and it is seen there again
        seen = RigidTransform(X.rotation(), X.translation() + [shift, 0.0, 0.0])
        out = reregister(state, {0: CartonObservation(0, "observed", seen)}, {0: seen})
        assert out.state.items[0].placement.x == cells, shift


def test_bad_tolerances_and_missing_beliefs_are_refused(scene):
    state = stack()
    with pytest.raises(ValueError, match="tol_m"):
        reregister(state, {}, tol_m=-0.001)
    with pytest.raises(ValueError, match=r"cartons \[1, 2"):
        reregister(state, {}, {0: symbolic_poses(state)[0]})
    with pytest.raises(ValueError, match="clearance_m"):
        scene.observe_cartons(scene.render_bin(world_of(state)), state, clearance_m=0.02)
    with pytest.raises(ValueError, match="carton 3"):
        partial_belief = {i: X for i, X in symbolic_poses(state).items() if i != 3}
        scene.observe_cartons(scene.render_bin(world_of(state)), state, partial_belief)
