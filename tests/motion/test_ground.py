import numpy as np
import pytest
import yaml
from pydrake.math import RigidTransform, RollPitchYaw

from tamp.motion.cell import load_cell
from tamp.motion.collision import BoxObstacle
from tamp.motion.ground import GroundingConfig, World, ground
from tamp.motion.kinematics import level_subspace
from tamp.motion.scenario import SCENARIOS_DIR
from tamp.motion.verify import verify_segment
from tamp.packing.spec import Item
from tamp.packing.state import BinState, Placement
from tamp.planning.operations import Pack, Repack, Unpack


@pytest.fixture(scope="module")
def packed(cell):
    """A bin with two boxes side by side on the floor."""
    state = BinState(cell.spec)
    state.place(Item(1, (30, 30, 24)), 0, 0, False)
    state.place(Item(2, (24, 18, 12)), 30, 0, False)
    return state


def test_pack_from_the_conveyor_is_grounded_and_verified(cell, checker, packed):
    item = Item(3, (18, 24, 18))
    mask, z = packed.validate(item, [0], [30], [True])
    assert mask[0]
    op = Pack(item, Placement(3, 0, 30, int(z[0]), True), "conveyor")
    res = ground(op, World(cell, packed, collision=checker))
    assert res.ok, (res.reason, res.detail)
    assert [s.name for s in res.segments] == ["lead_in", "approach", "carry", "retreat"]
    assert 0.5 < res.duration_s < 8.0
    # verified densely inside ground(), the carton carried level on one wrist branch
    assert res.check_spacing_mm <= 5.0 and res.configs_checked > 10  # most of it certified by clearance
    assert res.certified_skip_mm > 5.0 and 0 < res.clearance_queries <= res.configs_checked
    assert res.max_tilt_deg <= 2.0
    carry = res.segments[2].timed
    assert level_subspace(carry.waypoints[0]).offset(carry.waypoints) < 1e-9
    for seg in res.segments:
        verdict = verify_segment(seg.timed, seg.scene, checker, cell.limits, step_m=0.005)
        assert verdict.ok, (seg.name, verdict.reason)
        assert verdict.max_speed_ratio <= 1.02 and verdict.max_accel_ratio <= 1.02
    # the carried box ends where the placement says (centre of its footprint, on its support)
    X_tip = cell.fk_tip(res.segments[2].timed.q([res.segments[2].timed.duration])[0])
    centre = cell.X_WBin.inverse() @ X_tip.translation()
    np.testing.assert_allclose(centre, [0.12, 0.39, 0.18], atol=1e-6)  # top-face centre of the placed box
    # the robot does not move: the world's state is untouched
    assert set(packed.items) == {1, 2}


def test_unpack_and_repack(cell, checker, packed):
    world = World(cell, packed, collision=checker)
    res = ground(Unpack(Item(2, (24, 18, 12)), slot=1), world)
    assert res.ok, (res.reason, res.detail)
    after = packed.copy()
    after.remove(2)
    mask, z = after.validate(Item(2, (24, 18, 12)), [36], [42], [False])
    assert mask[0]
    res = ground(Repack(Item(2, (24, 18, 12)), Placement(2, 36, 42, int(z[0]), False)), world)
    assert res.ok, (res.reason, res.detail)


def test_unreachable_target_fails_with_its_reason(tmp_path):
    d = yaml.safe_load((SCENARIOS_DIR / "rs64.yaml").read_text())
    for f in d["fixtures"]:
        if f["name"] == "pallet":
            f["X_W"] = {"xyz": [2.5, -0.3, 0.05]}  # 2.5 m away: out of the arm's 1.3 m reach
    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(d))
    far = load_cell(path)
    item = Item(1, (12, 12, 12))
    res = ground(Pack(item, Placement(1, 0, 0, 0, False)), World(far, BinState(far.spec)))
    assert not res.ok and res.reason == "unreachable"
    assert "place" in res.detail
    assert res.segments == []


def test_a_tiny_budget_is_reported_not_raised(cell, checker):
    item = Item(1, (30, 30, 30))
    res = ground(Pack(item, Placement(1, 30, 30, 0, False)), World(cell, BinState(cell.spec), collision=checker),
                 GroundingConfig(budget_s=1e-4))
    assert not res.ok and res.reason == "budget_exceeded"


def test_malformed_op_raises(cell, checker, packed):
    with pytest.raises(ValueError, match="not in the bin"):
        ground(Unpack(Item(9, (12, 12, 12)), slot=0), World(cell, packed, collision=checker))
    with pytest.raises(ValueError, match="staging slot 7 does not exist"):
        ground(Unpack(Item(2, (24, 18, 12)), slot=7), World(cell, packed, collision=checker))


def test_a_yawed_conveyor_carton_is_carried_level(cell, checker, packed):
    item = Item(3, (18, 24, 18))
    mask, z = packed.validate(item, [0], [30], [True])
    size = np.asarray(item.dims, float) * cell.spec.cell_m
    X_seen = cell.X_WConveyorPick @ RigidTransform(RollPitchYaw(0.0, 0.0, np.radians(10.0)), [0.01, -0.005, size[2] / 2])
    world = World(cell, packed, collision=checker, observed={"conveyor": BoxObstacle(tuple(size), X_seen)})
    res = ground(Pack(item, Placement(3, 0, 30, int(z[0]), True), "conveyor"), world)
    assert res.ok, (res.reason, res.detail)
    assert res.max_tilt_deg <= 2.0 and res.check_spacing_mm <= 5.0
    # the grasp is on the carton where the camera sees it: tool yaw follows the 10 deg
    X_grasp = cell.fk_tip(res.segments[1].timed.q([res.segments[1].timed.duration])[0])
    yaw = np.degrees(np.arctan2(X_grasp.rotation().matrix()[1, 0], X_grasp.rotation().matrix()[0, 0]))
    assert min(abs((yaw - 10.0 + 45.0) % 90.0 - 45.0), 90.0) < 1e-6
    np.testing.assert_allclose(X_grasp.translation()[:2], X_seen.translation()[:2], atol=1e-6)


def _beside(cell, packed):
    """A carton to go on the floor right beside box 2 (cells x 30..54, y 0..18): its window is y 18..36."""
    item = Item(3, (24, 18, 12))
    mask, z = packed.validate(item, [30], [18], [False])
    assert mask[0]
    return Pack(item, Placement(3, 30, 18, int(z[0]), False), "conveyor")


def test_a_neighbour_seen_into_the_window_fails_at_once_and_names_it(cell, checker, packed):
    """Box 2 seen 3 mm into the new carton's window: the carried box (2 mm smaller on every face)
    cannot reach its place, whatever the grasp, so ground() says so before planning any motion."""
    size, X = cell.box_pose_in_world(packed, packed.items[2])
    seen = {"bin:2": BoxObstacle(tuple(size), RigidTransform(X.rotation(), X.translation() + [0.0, 0.003, 0.0]))}
    res = ground(_beside(cell, packed), World(cell, packed, collision=checker, observed=seen))
    assert not res.ok and res.reason == "in_collision"
    assert res.detail == "the carried box at its place pose meets bin:2"
    assert res.times["path"] == 0.0 and res.times["check"] == 0.0


def test_a_bin_carton_is_carried_with_its_cells_size_where_it_is_seen(cell, checker, packed):
    """Perception sees box 2 1.5 mm off its window's centre at its real size (2 mm shorter than its
    cells): the grasp follows the seen pose, the carried collision shape keeps the cells' size."""
    size, X = cell.box_pose_in_world(packed, packed.items[2])
    X_seen = RigidTransform(X.rotation(), X.translation() + [0.0015, 0.0, 0.0])
    seen = {"bin:2": BoxObstacle(tuple(np.asarray(size) - [0.002, 0.002, 0.0]), X_seen)}
    res = ground(Unpack(Item(2, (24, 18, 12)), slot=0), World(cell, packed, collision=checker, observed=seen))
    assert res.ok, (res.reason, res.detail)
    carry = next(s for s in res.segments if s.name == "carry")
    carried_size, X_TipBox = carry.scene.carried
    np.testing.assert_allclose(sorted(carried_size), sorted(size))
    X_WBox = cell.fk_tip(carry.timed.q([0.0])[0]) @ X_TipBox
    np.testing.assert_allclose(X_WBox.translation(), X_seen.translation(), atol=1e-6)


@pytest.mark.parametrize("into_mm, grounds", [(3.5, True), (8.0, False)])
def test_a_neighbour_seen_overlapping_the_picked_carton_is_pushed_out_of_it(cell, checker, packed, into_mm, grounds):
    """Both cartons seen at their real size (2 mm shorter than their cells), box 1 seen ``into_mm``
    towards box 2, so that they overlap by ``into_mm - 2`` mm, which two standing cartons cannot
    (the cameras' error): at 1.5 mm box 1 is taken just touching box 2, and box 2 is unpacked (as
    it was seen, box 1 reaches into the carried box's collision shape); 6 mm is more than the
    carried box's shrink, box 2 may be the one misread, and the op is refused."""
    seen = {}
    for i, shift in ((1, into_mm / 1e3), (2, 0.0)):
        size, X = cell.box_pose_in_world(packed, packed.items[i])
        seen[f"bin:{i}"] = BoxObstacle(tuple(np.asarray(size) - [0.002, 0.002, 0.0]),
                                       RigidTransform(X.rotation(), X.translation() + [shift, 0.0, 0.0]))
    res = ground(Unpack(Item(2, (24, 18, 12)), slot=0), World(cell, packed, collision=checker, observed=seen),
                 GroundingConfig(budget_s=10.0))
    if not grounds:
        assert not res.ok and res.detail == "the carried box at its pick pose meets bin:1"
        return
    assert res.ok, (res.reason, res.detail)
    approach = next(s for s in res.segments if s.name == "approach").scene.obstacles["bin:1"]
    overlap = (into_mm - 2.0) / 1e3
    assert approach.X_WB.translation()[0] == pytest.approx(seen["bin:1"].X_WB.translation()[0] - overlap, abs=1e-4)


def test_a_lead_in_rises_from_where_the_last_op_ended(cell, checker, packed):
    """The robot ends an op above the carton it released, tool down: the next lead-in rises on that
    configuration's own IK branch to the transit layer (no sampling-based search needed)."""
    first = ground(Pack(Item(3, (18, 24, 18)), Placement(3, 0, 30, 0, True), "conveyor"),
                   World(cell, packed, collision=checker), GroundingConfig(budget_s=10.0))
    assert first.ok, (first.reason, first.detail)
    after = packed.copy()
    after.place(Item(3, (18, 24, 18)), 0, 30, True)
    item = Item(4, (24, 24, 12))
    mask, z = after.validate(item, [0], [0], [False])
    assert mask[0]
    res = ground(Pack(item, Placement(4, 0, 0, int(z[0]), False), "conveyor"),
                 World(cell, after, q_robot=first.q_end, collision=checker), GroundingConfig(budget_s=10.0))
    assert res.ok, (res.reason, res.detail)
    assert res.path_methods["lead_in"] == "layer"


def test_a_trajectory_verified_past_the_budget_is_kept(cell, checker, packed, monkeypatch):
    """The first candidate's checks end (on this test's clock) 100 s after the 10 s budget: the
    verified trajectory is returned, not thrown away for a retry."""
    import time as real_time

    import tamp.motion.ground as grounding

    class Clock:
        offset = 0.0
        process_time = staticmethod(real_time.process_time)

        @staticmethod
        def perf_counter():
            return real_time.perf_counter() + Clock.offset

    def slow(**kw):
        out = try_candidate(**kw)
        Clock.offset += 100.0
        return out

    try_candidate = grounding._try_candidate
    monkeypatch.setattr(grounding, "time", Clock)
    monkeypatch.setattr(grounding, "_try_candidate", slow)
    res = ground(_beside(cell, packed), World(cell, packed, collision=checker), GroundingConfig(budget_s=10.0))
    assert res.ok, (res.reason, res.detail)
    assert res.plan_time_s > 100.0
