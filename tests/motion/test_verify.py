import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from tamp.motion.collision import BoxObstacle, Scene
from tamp.motion.kinematics import level_subspace, tool_axis_tilt
from tamp.motion.timing import time_optimal
from tamp.motion.verify import _certified_checks, _fine_grid, sample_times, verify_segment

CARRIED = ((0.3, 0.24, 0.18), RigidTransform([0.0, 0.0, 0.09]))


def _sweep(cell):
    """A level sweep of the tool past the bin (q1 turns 0.6 rad), timed."""
    q_a = cell.q_home
    q_b = level_subspace(q_a).full([q_a[[0, 1, 2, 5]] + [0.6, 0.1, -0.1, 0.0]])[0]
    return time_optimal(np.stack([q_a, q_b]), cell.limits.velocity, cell.limits.acceleration)


def _cube_on_the_cup_path(cell, timed, t_a, t_b):
    """A 10 mm cube, one vertical edge towards the 40 mm suction cup's path between times t_a and
    t_b: inside the cup's sweep for half of that travel, around its middle."""
    tips = np.array([cell.fk_tip(q).translation() for q in timed.q([t_a, t_b])])
    gap = float(np.linalg.norm(tips[1] - tips[0]))
    tip = cell.fk_tip(timed.q([0.5 * (t_a + t_b)])[0]).translation()
    ahead = (tips[1] - tips[0]) / gap
    side = np.cross(ahead, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    offset = np.sqrt(0.040 ** 2 - (gap / 4) ** 2) + 0.005 * np.sqrt(2.0)
    yaw = np.arctan2(ahead[1], ahead[0]) + np.pi / 4
    return BoxObstacle((0.01, 0.01, 0.01), RigidTransform(RotationMatrix.MakeZRotation(yaw),
                                                          tip + side * offset + [0.0, 0.0, 0.02])), gap


def test_a_10mm_obstacle_between_two_old_sample_points_is_caught(cell, checker):
    timed = _sweep(cell)
    old = sample_times(timed, 0.045)  # the former 45 mm lever-arm spacing
    tips = np.array([cell.fk_tip(q).translation() for q in timed.q(old)])
    k = int(np.argmax(np.linalg.norm(np.diff(tips, axis=0), axis=1)))  # the widest gap
    cube, gap = _cube_on_the_cup_path(cell, timed, old[k], old[k + 1])
    assert gap > 0.012
    scene = Scene({"cube": cube})
    checker.set_scene(scene)
    with checker.zero_padding():
        assert checker.configs_free(timed.q(old)).all()  # the old checks miss it
    for clearance_m in (None, 0.08):  # a check every 5 mm; clearance skips
        verdict = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion,
                                 clearance_m=clearance_m)
        assert not verdict.ok and "suction_tool" in verdict.reason
    free = verify_segment(timed, Scene({}), checker, cell.limits, step_m=0.005, motion=checker.motion,
                          clearance_m=None)
    assert free.ok and 0.004 < free.spacing_m <= 0.005 and free.certified_m == 0.0
    checker.set_scene(Scene({}))


def test_clearance_skips_catch_an_obstacle_that_a_wrong_clearance_would_skip(cell, checker, monkeypatch):
    timed = _sweep(cell)
    checker.set_scene(Scene({}))
    with checker.zero_padding():
        done = _certified_checks(checker, timed, checker.motion, None, 0.005, 0.08, 0.001)
    dense = verify_segment(timed, Scene({}), checker, cell.limits, step_m=0.005, motion=checker.motion,
                           clearance_m=None)
    # open space: skips of several centimetres, a fifth of the dense checks or fewer
    assert done.hit is None and done.largest(True) > 0.03 and 5 * done.checks <= dense.checked
    # a cube in the middle of the longest skip: no check of the empty scene's lands on it
    t_a, t_b, _, _ = max((iv for iv in done.intervals if iv[3]), key=lambda iv: iv[2])
    cube, gap = _cube_on_the_cup_path(cell, timed, t_a, t_b)
    assert gap > 0.02
    scene = Scene({"cube": cube})
    checker.set_scene(scene)
    checked_at = np.unique([t for iv in done.intervals for t in iv[:2]])
    with checker.zero_padding():
        assert checker.configs_free(timed.q(checked_at)).all()
    verdict = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert not verdict.ok and "suction_tool" in verdict.reason
    # the same skips with a clearance that does not see the cube (measured in the empty scene) miss it
    true_clearance = checker.clearance

    def blind(q_, influence_m, planes_m=0.0, contact_m=0.0):
        checker.set_scene(Scene({}))
        try:
            return true_clearance(q_, influence_m, planes_m, contact_m)
        finally:
            checker.set_scene(scene)

    monkeypatch.setattr(checker, "clearance", blind)
    assert verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion).ok
    monkeypatch.undo()
    checker.set_scene(Scene({}))


def test_clearance_verdicts_agree_with_a_check_at_every_millimetre(cell, checker):
    # random 10-40 mm boxes near the carried carton's path: the verification (clearance skips, 5 mm
    # checks where the clearance is small) finds a collision exactly when a check of every
    # fine-grid sample (<= 1.25 mm of motion apart) does
    timed = _sweep(cell)
    t, q, *_ = _fine_grid(timed, checker.motion, CARRIED[0:2], 0.005)
    rng = np.random.default_rng(3)
    hits = 0
    for _ in range(12):
        x = q[rng.integers(len(q))]
        X_WBox = cell.fk_tip(x) @ CARRIED[1]
        corner = np.asarray(CARRIED[0]) / 2 * rng.choice([-1.0, 1.0], 3)
        size = rng.uniform(0.01, 0.04, 3)
        p = X_WBox.multiply(corner) + rng.normal(0.0, 0.02, 3)
        scene = Scene({"box": BoxObstacle(tuple(size), RigidTransform(p))}, CARRIED)
        checker.set_scene(scene)
        with checker.zero_padding():
            brute = bool(checker.configs_free(q).all())
        verdict = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion)
        assert verdict.ok == brute
        hits += not brute
    assert 3 <= hits <= 9  # both outcomes occur
    checker.set_scene(Scene({}))


def test_dense_spacing_bounds_the_motion_of_every_point(cell, checker):
    # the point bound is not below the real motion of the carried box's corners and the tool tip
    timed = _sweep(cell)
    verdict = verify_segment(timed, Scene({}, CARRIED), checker, cell.limits, step_m=0.005, motion=checker.motion,
                             clearance_m=None)
    assert verdict.ok and verdict.spacing_m <= 0.005
    ts = np.linspace(0.0, timed.duration, 4001)
    q = timed.q(ts)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners = signs * np.asarray(CARRIED[0]) / 2
    X_TipBox = CARRIED[1]
    pts = np.array([[(cell.fk_tip(x) @ X_TipBox).multiply(c) for c in corners] for x in q[::40]])
    real = np.linalg.norm(np.diff(pts, axis=0), axis=2).max(axis=1)  # per 40 grid steps
    bound = checker.motion.step_motion(q, CARRIED)
    per_block = np.add.reduceat(bound, np.arange(0, len(bound), 40))[:len(real)]
    assert np.all(per_block >= real - 1e-9)
    assert per_block.sum() < 1.5 * real.sum()  # and it is tight (not a lever-arm bound)


def test_relative_motion_bounds_the_carton_corners_in_the_forearm_frame(cell, checker):
    # a 6-joint motion: the carton's corners seen from the forearm move no more than the bound
    rng = np.random.default_rng(1)
    q = cell.q_home + np.cumsum(rng.normal(0.0, 0.003, (400, 6)), axis=0)
    motion = checker.motion
    forearm = motion.slot_of_body[int(checker.plant.GetBodyByName("forearm_link").index())]
    pair = np.array([[forearm, motion.tool_slot]])
    world, rel, tilt = motion.motions(q, CARRIED, pair)
    X_W_forearm = motion.body_poses(q)[forearm]
    X_W_tool = motion.body_poses(q)[motion.tool_slot]
    corners = np.array([[sx, sy, sz, 1.0] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners[:, :3] *= np.asarray(CARRIED[0]) / 2
    X_ToolBox = motion.X_ToolTip @ CARRIED[1].GetAsMatrix4()
    seen = np.einsum("nij,njk,kl,ml->nmi", np.linalg.inv(X_W_forearm), X_W_tool, X_ToolBox, corners)[..., :3]
    real = np.linalg.norm(np.diff(seen, axis=0), axis=2).max(axis=1)
    assert np.all(rel[:, 0] >= real - 1e-12) and rel[:, 0].sum() < 1.5 * real.sum()
    # the world bound of the tool's slot covers the corners in the world, and tilt is the tool axis's
    in_world = np.einsum("nij,jk,mk->nmi", X_W_tool, X_ToolBox, corners)[..., :3]
    assert np.all(world[:, motion.tool_slot] >= np.linalg.norm(np.diff(in_world, axis=0), axis=2).max(axis=1) - 1e-12)
    np.testing.assert_allclose(tilt, tool_axis_tilt(q, motion.R_WBase), atol=1e-12)


def _lowered_between_neighbours(cell):
    """A carton lowered 0.25 m straight down (IK every 5 cm, timed through the waypoints) to a
    place between two tall neighbours at zero gap from its faces (2 mm from its collision shape),
    and the carton's final pose."""
    X_top = cell.tool_pose([0.75, 0.05, 0.75], 0.3)
    q_top = min(cell.ik(X_top), key=lambda q: float(np.abs(q - cell.q_home).sum()))
    qs = [q_top]
    for dz in np.linspace(0.05, 0.25, 5):
        X = cell.tool_pose(X_top.translation() - [0.0, 0.0, dz], 0.3)
        qs.append(min(cell.ik(X), key=lambda q: float(np.abs(q - qs[-1]).sum())))
    timed = time_optimal(np.array(qs), cell.limits.velocity, cell.limits.acceleration)
    return timed, cell.fk_tip(qs[-1]) @ CARRIED[1]


def test_a_carton_lowered_between_close_neighbours_is_certified_by_separating_planes(cell, checker):
    timed, X_WBox = _lowered_between_neighbours(cell)
    size = np.asarray(CARRIED[0])
    R = X_WBox.rotation()
    neighbours = {f"bin:{k}": BoxObstacle((0.2, float(size[1]), 0.5), RigidTransform(
        R, X_WBox.translation() + R.multiply([side * (size[0] / 2 + 0.1), 0.0, 0.0]))) for k, side in ((1, -1), (2, 1))}
    scene = Scene(neighbours, CARRIED)
    dense = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion, clearance_m=None)
    verdict = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert dense.ok and verdict.ok
    # 2 mm beside the carton all the way down: no step of 5 mm needed, a fraction of the checks
    assert verdict.spacing_m == 0.0 and 4 * verdict.checked <= dense.checked
    # a 10 mm cube reaching 1 mm into the carton's path halfway down (between two dense checks
    # would be 5 mm of descent; a plane certificate must stop at it)
    X_mid = cell.fk_tip(timed.q([0.5 * timed.duration])[0]) @ CARRIED[1]
    inside = size[0] / 2 - 0.002 - 0.001 + 0.005  # the cube's centre: its face 1 mm inside the shrunk carton
    cube = BoxObstacle((0.01, 0.01, 0.01), RigidTransform(R, X_mid.translation() + R.multiply([inside, 0.0, 0.0])))
    with_cube = Scene(dict(neighbours, cube=cube), CARRIED)
    caught = verify_segment(timed, with_cube, checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert not caught.ok and "suction_tool" in caught.reason
    checker.set_scene(Scene({}))


def test_the_arms_bounding_boxes_are_tight_against_drakes_geometry(cell, checker):
    # a static configuration: the shapes' boxes at both ends, no motion
    q = np.array([cell.q_home, cell.q_home])
    still = np.zeros((1, len(checker.motion.chain)))
    cup_bottom = cell.fk_tip(cell.q_home).translation()[2] + 0.003  # the cup stops 3 mm above the tip
    for gap, apart in ((0.0005, True), (-0.0005, False)):
        top = cup_bottom - gap
        box = BoxObstacle((0.3, 0.3, 0.1), RigidTransform(cell.fk_tip(cell.q_home).translation() * [1, 1, 0]
                                                          + [0.0, 0.0, top - 0.05]))
        lo, hi = box.X_WB.translation() - 0.15 * np.array([1, 1, 1 / 3]), box.X_WB.translation() + 0.15 * np.array([1, 1, 1 / 3])
        assert checker.motion.keeps_apart(q, still, lo, hi, 0.0004) is apart
        checker.set_scene(Scene({"box": box}))
        with checker.zero_padding():
            assert checker.config_free(cell.q_home) is apart
            if apart:
                assert abs(checker.clearance(cell.q_home, 0.08)[2] - gap) < 2e-4
    checker.set_scene(Scene({}))


def test_a_released_box_is_kept_apart_by_an_axis_or_checked_as_a_shape(cell, checker):
    lowered, X_WBox = _lowered_between_neighbours(cell)
    retreat = time_optimal(lowered.waypoints[::-1], cell.limits.velocity, cell.limits.acceleration)
    placed = BoxObstacle(CARRIED[0], X_WBox)
    added = checker.scene_updates
    verdict = verify_segment(retreat, Scene({"placed": placed}), checker, cell.limits, motion=checker.motion,
                             apart=("placed",))
    assert verdict.ok and checker.scene_updates == added  # kept apart: no collision shape added
    # a "released" box standing in the arm's way halfway up: the axis test fails, the shape catches it
    tip = cell.fk_tip(retreat.q([0.5 * retreat.duration])[0]).translation()
    in_the_way = BoxObstacle((0.05, 0.05, 0.05), RigidTransform(tip + [0.0, 0.0, 0.01]))
    caught = verify_segment(retreat, Scene({"placed": in_the_way}), checker, cell.limits, motion=checker.motion,
                            apart=("placed",))
    assert not caught.ok and "collision" in caught.reason and checker.scene_updates > added
    checker.set_scene(Scene({}))


def test_grounds_checks_keep_a_contact_margin(cell, checker):
    # the sweep starts at home with the cup 0.1 mm (then 0.4 mm) above a box: ground's own
    # verification counts the first as a collision (a graze between two checks 5 mm apart could
    # be deeper than the checks see), the zero-padding check of the bench does not
    timed = _sweep(cell)
    cup_bottom = cell.fk_tip(cell.q_home).translation() + [0.0, 0.0, 0.003]
    for gap, ok in ((0.0001, False), (0.0004, True)):
        box = BoxObstacle((0.1, 0.1, 0.1), RigidTransform(cup_bottom - [0.0, 0.0, 0.05 + gap]))
        ground_check = verify_segment(timed, Scene({"box": box}), checker, cell.limits, motion=checker.motion)
        bench_check = verify_segment(timed, Scene({"box": box}), checker, cell.limits)
        assert ground_check.ok is ok and bench_check.ok
        if not ok:
            assert "within 0.2 mm" in ground_check.reason
    checker.set_scene(Scene({}))
