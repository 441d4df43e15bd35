import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from tamp.motion.collision import BoxObstacle, Scene
from tamp.motion.kinematics import level_subspace
from tamp.motion.timing import time_optimal
from tamp.motion.verify import sample_times, verify_segment


def _sweep(cell):
    """A level sweep of the tool past the bin (q1 turns 0.6 rad), timed."""
    q_a = cell.q_home
    q_b = level_subspace(q_a).full([q_a[[0, 1, 2, 5]] + [0.6, 0.1, -0.1, 0.0]])[0]
    return time_optimal(np.stack([q_a, q_b]), cell.limits.velocity, cell.limits.acceleration)


def test_a_10mm_obstacle_between_two_old_sample_points_is_caught(cell, checker):
    timed = _sweep(cell)
    old = sample_times(timed, 0.045)  # the former 45 mm lever-arm spacing
    tips = np.array([cell.fk_tip(q).translation() for q in timed.q(old)])
    k = int(np.argmax(np.linalg.norm(np.diff(tips, axis=0), axis=1)))  # the widest gap
    gap = float(np.linalg.norm(tips[k + 1] - tips[k]))
    assert gap > 0.012
    t_mid = 0.5 * (old[k] + old[k + 1])
    tip = cell.fk_tip(timed.q([t_mid])[0]).translation()
    ahead = (tips[k + 1] - tips[k]) / gap
    side = np.cross(ahead, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    # a 10 mm cube, one vertical edge towards the 40 mm suction cup's path: inside the cup's
    # sweep for gap / 2 of its travel, around the middle of the gap
    offset = np.sqrt(0.040 ** 2 - (gap / 4) ** 2) + 0.005 * np.sqrt(2.0)
    yaw = np.arctan2(ahead[1], ahead[0]) + np.pi / 4
    cube = BoxObstacle((0.01, 0.01, 0.01), RigidTransform(RotationMatrix.MakeZRotation(yaw),
                                                          tip + side * offset + [0.0, 0.0, 0.02]))
    scene = Scene({"cube": cube})
    checker.set_scene(scene)
    with checker.zero_padding():
        assert checker.configs_free(timed.q(old)).all()  # the old checks miss it
    verdict = verify_segment(timed, scene, checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert not verdict.ok and "suction_tool" in verdict.reason
    free = verify_segment(timed, Scene({}), checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert free.ok and 0.004 < free.spacing_m <= 0.005
    checker.set_scene(Scene({}))


def test_dense_spacing_bounds_the_motion_of_every_point(cell, checker):
    # the point bound is not below the real motion of the carried box's corners and the tool tip
    timed = _sweep(cell)
    carried = ((0.3, 0.24, 0.18), RigidTransform([0.0, 0.0, 0.09]))
    verdict = verify_segment(timed, Scene({}, carried), checker, cell.limits, step_m=0.005, motion=checker.motion)
    assert verdict.ok and verdict.spacing_m <= 0.005
    ts = np.linspace(0.0, timed.duration, 4001)
    q = timed.q(ts)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.asarray(carried[0]) / 2
    X_TipBox = carried[1]
    pts = np.array([[(cell.fk_tip(x) @ X_TipBox).multiply(c) for c in corners] for x in q[::40]])
    real = np.linalg.norm(np.diff(pts, axis=0), axis=2).max(axis=1)  # per 40 grid steps
    bound = checker.motion.step_motion(q, carried)
    per_block = np.add.reduceat(bound, np.arange(0, len(bound), 40))[:len(real)]
    assert np.all(per_block >= real - 1e-9)
    assert per_block.sum() < 1.5 * real.sum()  # and it is tight (not a lever-arm bound)
