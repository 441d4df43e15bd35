import numpy as np
from pydrake.math import RigidTransform

from tamp.motion.collision import BoxObstacle, Scene
from tamp.motion.ground import _candidates, onto_carry_subspace
from tamp.motion.grasps import grasp_pairs
from tamp.motion.kinematics import level_subspace, tool_axis_tilt
from tamp.motion.planner import plan_path
from tamp.motion.timing import time_optimal


def _tilt_deg(cell, q):
    return np.degrees(tool_axis_tilt(q, cell.X_WBase.rotation().matrix()))


def test_the_level_subspace_keeps_the_tool_down(cell):
    rng = np.random.default_rng(0)
    for q in cell.ik(cell.tool_pose([0.7, 0.1, 0.5], 0.3)):
        sub = level_subspace(q)
        x = sub.reduce(q) + rng.uniform(-1.5, 1.5, (200, 4))
        assert _tilt_deg(cell, sub.full(x)).max() < 1e-6
    # leaving it (q5 off by 0.1 rad) tilts the tool by that much
    q = cell.q_home.copy()
    q[4] += 0.1
    assert abs(_tilt_deg(cell, q[None])[0] - np.degrees(0.1)) < 1e-6


def test_a_carry_between_two_wrist_branches_is_refused_or_moved_onto_one(cell):
    lower, upper = cell.limits.lower, cell.limits.upper
    pick = cell.ik_branches(cell.tool_pose([0.25, 0.68, 0.75], 0.0))
    place = cell.ik_branches(cell.tool_pose([0.7, -0.1, 0.45], np.pi / 2))
    q_pick, q_other_wrist, q_same_wrist = pick[0], place[2], place[0]  # branch bit 1 is the wrist
    assert abs(q_pick[4] - q_other_wrist[4]) > 3.0 and abs(q_pick[4] - q_same_wrist[4]) < 1e-9
    # interpolating across wrist branches tips the carton over
    mid = 0.5 * (q_pick + q_other_wrist)
    assert _tilt_deg(cell, mid[None])[0] > 45.0
    assert np.isnan(onto_carry_subspace(q_pick, q_other_wrist, lower, upper)).all()
    # the same wrist branch is moved onto the pick's subspace, also from q4 a turn away
    q_place = onto_carry_subspace(q_pick, q_same_wrist, lower, upper)
    assert level_subspace(q_pick).offset(q_place[None]) < 1e-9
    turn = np.array([0.0, 0.0, 0.0, 2 * np.pi if q_place[3] < 0 else -2 * np.pi, 0.0, 0.0])
    np.testing.assert_allclose(onto_carry_subspace(q_pick, q_place + turn, lower, upper), q_place, atol=1e-9)
    assert _tilt_deg(cell, np.linspace(q_pick, q_place, 50)).max() < 1e-6
    assert _tilt_deg(cell, np.linspace(q_pick, q_place + turn, 50)).max() > 45.0


def test_grounding_pairs_only_configurations_of_one_level_subspace(cell):
    size = np.array([0.3, 0.24, 0.18])
    X_pick = RigidTransform(cell.X_WConveyorPick.translation() + [0.0, 0.0, size[2] / 2])
    X_place = cell.X_WBin @ RigidTransform([0.15, 0.12, size[2] / 2])
    pairs = grasp_pairs(size, X_pick, size, X_place)
    raw = cell.ik_branches(pairs[0].X_WTipPick)
    assert len({round(q[4], 6) for q in raw if not np.isnan(q[0])}) == 2  # both wrist branches reach it
    cands, reach = _candidates(cell, pairs, 0.9, 0.5, cell.q_home)
    assert reach["pick"] and reach["place"] and len(cands) > 0
    for _, _, _, _, q_above_pick, q_above_place in cands:
        sub = level_subspace(q_above_pick)
        assert sub.offset(q_above_place[None]) < 1e-9


def test_an_ompl_carry_stays_level(cell, checker):
    q_start = cell.q_home
    sub = level_subspace(q_start)
    q_goal = sub.full(sub.reduce(q_start) + [-1.3, 0.0, 0.0, 0.5])[0]
    wall = BoxObstacle((0.05, 0.7, 1.6), RigidTransform([0.62, -0.6, 1.0]))
    carried = ((0.3, 0.3, 0.24), RigidTransform([0.0, 0.0, 0.12]))
    checker.set_scene(Scene({"wall": wall}, carried))
    assert not checker.edge_free(q_start, q_goal)
    res = plan_path(checker, q_start, q_goal, cell.limits.lower, cell.limits.upper, time_limit_s=5.0, subspace=sub)
    checker.set_scene(Scene({}))
    assert res.status == "planned" and len(res.path) >= 3, res.status
    assert sub.offset(res.path) < 1e-9
    timed = time_optimal(res.path, cell.limits.velocity, cell.limits.acceleration)
    q = timed.q(np.linspace(0.0, timed.duration, 2001))
    assert _tilt_deg(cell, q).max() <= 2.0
