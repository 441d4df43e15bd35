import numpy as np
import pytest
from pydrake.math import RigidTransform

from tamp.motion.collision import BoxObstacle, Scene


def test_bin_boxes_are_obstacles_that_follow_the_scene(cell, checker):
    q = cell.q_home
    tip = cell.fk_tip(q).translation()
    checker.set_scene(Scene({}))
    assert checker.config_free(q)
    box = BoxObstacle((0.3, 0.3, 0.3), RigidTransform(tip - [0.0, 0.0, 0.1]))  # engulfs the cup
    checker.set_scene(Scene({"bin:1": box}))
    assert not checker.config_free(q)
    checker.set_scene(Scene({}))
    assert checker.config_free(q)


def test_attached_box_that_collides_is_detected(cell, checker):
    q = cell.q_home
    tip = cell.fk_tip(q).translation()
    # a 300 mm box hanging from the cup; an obstacle 0.2 m below the tip touches only the carried box
    below = BoxObstacle((0.3, 0.3, 0.1), RigidTransform(tip - [0.0, 0.0, 0.25]))
    carried = ((0.3, 0.3, 0.3), RigidTransform([0.0, 0.0, 0.15]))
    checker.set_scene(Scene({"bin:2": below}))
    assert checker.config_free(q)
    checker.set_scene(Scene({"bin:2": below}, carried))
    assert not checker.config_free(q)
    assert any(name.startswith("suction_tool") for name in checker.colliding_bodies(q))
    # a box short enough to clear the obstacle is fine
    checker.set_scene(Scene({"bin:2": below}, ((0.3, 0.3, 0.12), RigidTransform([0.0, 0.0, 0.06]))))
    assert checker.config_free(q)
    checker.set_scene(Scene({}))


def test_zero_padding_is_restored(cell, checker):
    pad = checker.planning_padding_m
    with checker.zero_padding():
        assert np.allclose(checker.checker.GetPaddingMatrix(), 0.0)
    assert checker.checker.GetLargestPadding() == pad


def test_invariant_pairs_keep_their_distance_and_stay_filtered(cell, checker):
    # measured at construction (64 configurations); checked here at 200 others
    pairs = checker.invariant_pairs
    assert 0 < len(pairs) < 40
    rng = np.random.default_rng(7)
    lower, upper = np.maximum(cell.limits.lower, -2 * np.pi), np.minimum(cell.limits.upper, 2 * np.pi)
    # a shape added after construction makes the checker re-apply its body filters to SceneGraph
    checker.set_scene(Scene({"bin:1": BoxObstacle((0.1, 0.1, 0.1), RigidTransform([3.0, 3.0, 0.05]))}))
    ids = {g.get_value(): g for g in checker._query().inspector().GetAllGeometryIds()}
    seen: dict = {}
    for q in rng.uniform(lower, upper, (200, 6)):
        reported = {key for *_, key, _ in checker._distance_pairs(q, np.inf)}
        assert not reported & pairs  # filtered out of every query
        query = checker._query()
        for a, b in pairs:
            seen.setdefault((a, b), []).append(query.ComputeSignedDistancePairClosestPoints(ids[a], ids[b]).distance)
    spread = max(np.ptp(d) for d in seen.values())
    assert spread < 5e-4  # Drake's cylinder-cylinder distances scatter by up to 0.15 mm
    # among them the base and upper-arm housings, 0.7 mm apart in every configuration: never touching
    assert 0.0 < min(min(d) for d in seen.values()) < 0.001
    checker.set_scene(Scene({}))


def test_clearance_is_a_lower_bound_and_flags_collisions(cell, checker):
    q = cell.q_home
    tip = cell.fk_tip(q).translation()
    box = BoxObstacle((0.1, 0.1, 0.1), RigidTransform(tip - [0.0, 0.0, 0.05 + 0.03]))  # 30 mm below the tip
    checker.set_scene(Scene({"bin:1": box}))
    with checker.zero_padding():
        env, own, smallest, _ = checker.clearance(q, 0.08)
        assert abs(env[checker.motion.tool_slot] - 0.03) < 0.004  # the cup ends 3 mm above the tip
        assert smallest > 0.0 and checker.config_free(q)
        assert np.all(env <= checker.bound_cap_m) and np.all(own <= checker.bound_cap_m)
        checker.set_scene(Scene({"bin:1": BoxObstacle((0.1, 0.1, 0.1), RigidTransform(tip))}))
        assert checker.clearance(q, 0.08)[2] <= 0.0 and not checker.config_free(q)
    checker.set_scene(Scene({}))


def test_separating_axis_bounds_are_lower_bounds_of_drakes_distances(cell, checker):
    # random boxes (some tilted), a carried box or none, random configurations (many in collision):
    # the compiled bounds never exceed Drake's distance of any pair, are near it where the shapes
    # face each other, and flag every configuration Drake finds in collision
    from pydrake.math import RollPitchYaw

    from tamp.motion.separation import clearance_bounds

    rng = np.random.default_rng(0)
    lower, upper = np.maximum(cell.limits.lower, -2 * np.pi), np.minimum(cell.limits.upper, 2 * np.pi)
    columns = len(checker.motion.chain) + len(checker.self_pairs)
    looseness, answered = [], 0
    for trial in range(12):
        tilt = rng.uniform(-0.3, 0.3, 3) if trial % 2 else np.zeros(3)
        boxes = {f"b{i}": BoxObstacle(tuple(rng.uniform(0.05, 0.4, 3)),
                                      RigidTransform(RollPitchYaw(*tilt), rng.uniform([-0.2, -1.0, 0.0], [1.4, 1.0, 1.4])))
                 for i in range(8)}
        carried = None if trial % 3 == 0 else ((0.3, 0.2, rng.uniform(0.1, 0.3)), RigidTransform([0.0, 0.0, -0.1]))
        checker.set_scene(Scene(boxes, carried))
        checker._bounds = checker._bound_arrays()
        for q in rng.uniform(lower, upper, (25, 6)):
            env, own, drake_smallest, _ = checker._signed_distances(q, 0.3, 0.0, 0.0)
            every, _, smallest, *_ = clearance_bounds(checker.motion.slot_poses(q)[0], *checker._bounds, columns, 0.3,
                                                      checker.motion.tool_slot, 0.0, 0.0)
            drake = np.concatenate([env, own])
            assert np.all(every <= drake + 1e-9)
            assert smallest <= drake_smallest + 1e-9
            looseness += list(drake[drake < 0.3] - every[drake < 0.3])
            answered += smallest > 0.0
    assert np.median(looseness) < 1e-3 and answered > 50
    checker.set_scene(Scene({}))


def test_collision_checks_agree_with_drakes_and_mostly_need_none_of_it(cell, checker):
    # boxes and a carried box; random configurations and edges, without padding and with the
    # planning padding on the tool: the separating-axis bounds decide most of them (free, or in
    # collision by a point of one shape inside another), and every verdict equals Drake's check
    rng = np.random.default_rng(1)
    boxes = {f"b{i}": BoxObstacle(tuple(rng.uniform(0.1, 0.3, 3)), RigidTransform(rng.uniform([0.3, -1.0, 0.1], [1.3, 1.0, 1.0])))
             for i in range(12)}
    checker.set_scene(Scene(boxes, ((0.3, 0.2, 0.2), RigidTransform([0.0, 0.0, -0.1]))))
    lower, upper = np.maximum(cell.limits.lower, -np.pi), np.minimum(cell.limits.upper, np.pi)
    for padding in (checker.zero_padding, checker.padded_tool):
        with padding():
            qs = rng.uniform(lower, upper, (400, 6))
            shown = checker._apart(qs)
            assert (shown == 1).mean() > 0.2 and (shown == 0).mean() > 0.4 and (shown < 0).mean() < 0.15
            checker._sync_drake()
            drake = np.asarray(checker.checker.CheckConfigsCollisionFree(qs, parallelize=False), bool)
            np.testing.assert_array_equal(checker.configs_free(qs), drake)
            for q1 in qs[:60]:
                q2 = q1 + rng.normal(0.0, 0.3, 6)
                assert checker.edge_free(q1, q2) == checker.checker.CheckEdgeCollisionFree(q1, q2)
    checker.set_scene(Scene({}))


def test_the_pruned_clearance_bounds_equal_every_pair_evaluated(cell, checker):
    # pairs skipped by their bounding boxes must change no column: the kernel's columns (with and
    # without the tool's separating planes), smallest distance and planes equal a plain loop over
    # every pair, on a carton beside neighbours (planes) and at random configurations
    rng = np.random.default_rng(2)
    tip = cell.fk_tip(cell.q_home).translation()
    carried = ((0.2, 0.23, 0.3), RigidTransform([0.0, 0.0, -0.15]))  # the carton's centre 0.15 m below the tip
    among = {f"n{i}": BoxObstacle((0.2, 0.2, 0.3), RigidTransform(tip + [dx, dy, -0.15]))
             for i, (dx, dy) in enumerate([(0.205, 0.0), (-0.205, 0.0), (0.0, 0.235), (0.0, -0.26), (0.3, 0.3)])}
    # a neighbour 5 mm away (a separating plane), then one 50 mm away (bounds the isotropic budget)
    beside = {"a": BoxObstacle((0.2, 0.2, 0.3), RigidTransform(tip + [0.205, 0.0, -0.15])),
              "b": BoxObstacle((0.2, 0.2, 0.3), RigidTransform(tip + [-0.25, 0.0, -0.15]))}
    lower, upper = np.maximum(cell.limits.lower, -np.pi), np.minimum(cell.limits.upper, np.pi)
    planes_seen = 0
    for boxes, qs in ((beside, cell.q_home[None]),
                      (among, np.vstack([cell.q_home, cell.q_home + rng.normal(0.0, 0.05, (20, 6)),
                                         rng.uniform(lower, upper, (20, 6))]))):
        checker.set_scene(Scene(boxes, carried))
        checker._bounds = checker._bound_arrays()
        planes_seen += _compare_with_every_pair(checker, qs)
    assert planes_seen > 0
    checker.set_scene(Scene({}))


def _compare_with_every_pair(checker, qs) -> int:
    from tamp.motion.separation import clearance_bounds, pair_gap

    slot, X, kind, dim, e_X, e_kind, e_dim, e_lo, e_hi, env_role, self_role = checker._bounds
    columns, tool = len(checker.motion.chain) + len(checker.self_pairs), checker.motion.tool_slot
    planes_seen = 0
    for q in qs:
        poses = checker.motion.slot_poses(q)[0]
        W = np.array([np.hstack([poses[s][:, :3] @ x[:, :3], (poses[s][:, :3] @ x[:, 3] + poses[s][:, 3])[:, None]])
                      for s, x in zip(slot, X)])
        every, off = np.full(columns, 0.15), np.full(columns, 0.15)
        smallest, planes, normal = 0.15, [], np.zeros(3)
        for i in range(len(slot)):
            for j in range(len(e_X)):
                if env_role[i, j] >= 0:
                    role = env_role[i, j]
                    g = pair_gap(W[i], kind[i], dim[i], e_X[j], e_kind[j], e_dim[j], normal)
                    smallest, every[role] = min(smallest, g - 2e-4), min(every[role], g)
                    if role == tool and 0.0 < g < 0.02:
                        planes.append(g)
                    else:
                        off[role] = min(off[role], g)
            for k in range(i + 1, len(slot)):
                if self_role[i, k] >= 0:
                    role = self_role[i, k]
                    g = pair_gap(W[i], kind[i], dim[i], W[k], kind[k], dim[k], normal)
                    smallest, every[role], off[role] = min(smallest, g), min(every[role], g), min(off[role], g)
        got = clearance_bounds(poses, *checker._bounds, columns, 0.15, tool, 0.02, 2e-4)
        # the kernel also takes the bounding boxes' gap where it is larger: never below the plain loop
        assert np.all(got[0] >= every - 1e-12) and np.all(got[1] >= off - 1e-12)
        np.testing.assert_allclose(got[0], every, atol=1e-9)
        np.testing.assert_allclose(got[1], off, atol=1e-9)
        assert abs(got[2] - smallest) < 1e-9 and sorted(got[4]) == pytest.approx(sorted(planes), abs=1e-9)
        planes_seen += len(planes)
    return planes_seen
