"""Suction handling in the world: a carton rides the tool from grasp to release.

At the grasp the cup seals on the carton's top face wherever the carton really lies, so the
carton's pose in the tool-tip frame (``X_TipC``) is its *true* pose at that moment, not the
planned one: a pose-estimation error is carried into the placement. While carried the
carton follows the executed tool; at release it is let go ``release_height_m`` above where
the executed motion brought it, level (the cup's compliance absorbs the tool's tilt), and
settles in the world.

``executed_collisions`` checks the executed motion against the world's true boxes: the arm
(no padding) and the carried carton at its true pose (its shape shrunk by
``CARRIED_BOX_SHRINK_M`` on every face: the contact threshold) against fixtures and every
carton it should not touch. The picked carton's top is lowered by ``CUP_TRAVEL_M`` (the cup
compresses onto it), as is the released carton's on the retreat.
"""
from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from tamp.motion.collision import BoxObstacle, Scene

CUP_TRAVEL_M = 0.004     # the suction cup's compliant travel: pressing this far into a top is contact, not collision
DENSE_STEP_M = 0.005     # executed motion is checked every 5 mm of the lever-arm bound


def level(X: RigidTransform) -> RigidTransform:
    """``X`` with its tilt removed (same position, same yaw of its x axis)."""
    R = X.rotation().matrix()
    return RigidTransform(RotationMatrix.MakeZRotation(float(np.arctan2(R[1, 0], R[0, 0]))), X.translation())


def grasp_offset(X_WTip: RigidTransform, X_WC: RigidTransform, height_m: float) -> RigidTransform:
    """``X_TipC``: the carton (centre ``X_WC``, height ``height_m``) in the tip frame once the cup
    seals on its top: its true yaw and horizontal offset, its top face at the cup."""
    X_TipC = X_WTip.inverse() @ level(X_WC)
    p = X_TipC.translation().copy()
    p[2] = height_m / 2  # the tip frame's z points down, into the carton
    return RigidTransform(X_TipC.rotation(), p)


def release_pose(X_WTip: RigidTransform, X_TipC: RigidTransform, release_height_m: float) -> RigidTransform:
    """Where the carton is let go: the executed tool pose carries it there; level, raised."""
    X = level(X_WTip @ X_TipC)
    return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, release_height_m])


def lowered_top(size, X_WC: RigidTransform, by_m: float = CUP_TRAVEL_M) -> BoxObstacle:
    """The box with its top face lowered by ``by_m`` (what the cup may press into)."""
    s = np.asarray(size, float)
    h = max(s[2] - by_m, 1e-3)
    return BoxObstacle((float(s[0]), float(s[1]), h), X_WC @ RigidTransform([0.0, 0.0, -(s[2] - h) / 2]))


def world_scene(boxes: dict, touched: int | None = None, exclude: int | None = None, carried=None) -> Scene:
    """A collision scene of the world's true boxes (``{id: (size, X_WC)}``): ``touched`` has its top
    lowered by the cup's travel, ``exclude`` is left out (it is the carried carton)."""
    obstacles = {}
    for i, (size, X) in boxes.items():
        if i == exclude:
            continue
        obstacles[f"carton:{i}"] = lowered_top(size, X) if i == touched else BoxObstacle(tuple(np.asarray(size, float)), X)
    return Scene(obstacles, carried)


def executed_collisions(checker, q_by_segment: dict, scenes: dict) -> list[str]:
    """Names of the segments whose executed configurations (``{name: (n, 6)}``, checked as a polyline
    every ``DENSE_STEP_M``) collide in their scene (``{name: Scene}``), with no padding."""
    hits = []
    for name, qs in q_by_segment.items():
        if len(qs) == 0:
            continue
        checker.set_scene(scenes[name])
        with checker.zero_padding(), checker.edge_step(DENSE_STEP_M):
            if not checker.path_free(qs):
                hits.append(name)
    return hits

