"""Collision checking of the cell: Drake's ``SceneGraphCollisionChecker``, and separating-axis
bounds that decide most queries without it.

The fixtures come from the scenario; the boxes are added as collision shapes: packed and
staged boxes (and a box waiting on the conveyor) are world-fixed obstacles, each its own shape
so that only boxes that changed are re-added; the carried box is attached to the suction tool.
Collision checks and clearances come first from :mod:`tamp.motion.separation`'s bounds on the
same shapes and pairs (the checker's filters, padding and edge sampling); Drake decides what
those bounds leave open, and its SceneGraph takes a scene's shapes only then
(:meth:`CellCollisionChecker._sync_drake`), registered in the checker's contexts directly with
the checker's filters for their body (:meth:`CellCollisionChecker._add_shape`). Edge checks
step by a lever-arm-weighted joint distance (about metres of motion of the farthest robot
point, an upper bound that is 2-4 times the real motion in most poses), so ``edge_step_m`` is
a conservative Cartesian resolution. :class:`PointMotion` bounds the real motion of the arm's
(and a carried box's) points from the body poses, and :meth:`CellCollisionChecker.clearance`
gives distances per body, for dense verification (:mod:`tamp.motion.verify`).
"""
from __future__ import annotations

import copy
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.geometry import (Box, Capsule, CollisionFilterDeclaration, Cylinder, GeometryInstance, GeometrySet,
                             ProximityProperties, Role, Sphere)
from pydrake.math import RigidTransform
from pydrake.multibody.tree import BodyIndex
from pydrake.common import Parallelism
from pydrake.planning import LinearDistanceAndInterpolationProvider, SceneGraphCollisionChecker

from .cell import Cell, build_robot_diagram
from .separation import BOX, CAPSULE, CYLINDER, arm_boxes, clearance_bounds, configs_apart, world_boxes

# Distance (m) from each joint axis to the farthest point of the chain beyond it, tool and
# a 300 mm carried box included: a joint step dq moves no robot point more than LEVER_M @ |dq|.
LEVER_M = np.array([1.6, 2.0, 1.5, 1.0, 0.95, 0.3])
# The carried box's collision shape is this much smaller on every face than the box, so a
# box released onto its support or beside a neighbour (both at zero gap in the symbolic
# grid) does not register as a collision; it is the placement tolerance of the gripper.
CARRIED_BOX_SHRINK_M = 0.002
TOOL_BODY = "suction_tool"


@dataclass(frozen=True)
class BoxObstacle:
    """A box: ``size`` (3,) metres along the axes of ``X_WB`` (its centre)."""

    size: tuple[float, float, float]
    X_WB: RigidTransform

    def key(self) -> tuple:
        cached = self.__dict__.get("_key")
        if cached is None:
            cached = (tuple(np.round(self.size, 6)), tuple(np.round(self.X_WB.GetAsMatrix34().ravel(), 6)))
            object.__setattr__(self, "_key", cached)
        return cached


@dataclass(frozen=True)
class Scene:
    """What the checker must hold for one trajectory segment.

    Fields:
        obstacles: name -> ``BoxObstacle`` world-fixed boxes.
        carried:   ``(size (3,), X_TipBox)`` of the box on the suction cup, or None.
    """

    obstacles: dict
    carried: tuple | None = None


class PointMotion:
    """How far the arm's (and a carried box's) points move between configurations.

    Built once per cell from the plant: every moving arm body with collision geometry becomes
    points (body frame, (k, 3) m) with radii (k,) m; body poses come from the arm's joint chain
    (revolute and weld joints), vectorised over configurations.
    """

    def __init__(self, cell):
        plant, inspector = cell.plant, cell.scene_graph.model_inspector()
        ctx = plant.CreateDefaultContext()
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(cell.arm)]
        bodies = {j.child_body().index() for j in joints}
        root = next(j.parent_body() for j in joints if j.parent_body().index() not in bodies)
        self.X_WRoot = plant.EvalBodyPoseInWorld(ctx, root).GetAsMatrix4()
        self.R_WBase = cell.X_WBase.rotation().matrix()
        order = {root.index(): -1}
        self.chain = []  # (parent slot, X_PF (4, 4), axis (3,) or None, q index, X_MC^-1 (4, 4))
        q_slot = {j.index(): k for k, j in enumerate(sorted((j for j in joints if j.num_positions() == 1),
                                                            key=lambda j: j.position_start()))}
        pending = list(joints)
        while pending:  # parents before children
            j = next(j for j in pending if j.parent_body().index() in order)
            pending.remove(j)
            revolute = j.num_positions() == 1
            X_FM = np.eye(4) if revolute else j.X_FM().GetAsMatrix4()
            self.chain.append((order[j.parent_body().index()],
                               j.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4() @ X_FM,
                               np.asarray(j.revolute_axis()) if revolute else None,
                               q_slot.get(j.index(), -1),
                               j.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix4()))
            order[j.child_body().index()] = len(self.chain) - 1
        self.points = {}  # chain slot -> (points (k, 3), radii (k,))
        shapes = []  # (slot, kind, dim, X (3, 4) in the body frame): see _convex
        for body_index, slot in order.items():
            if slot < 0:
                continue
            pts, radii = [], []
            for gid in plant.GetCollisionGeometriesForBody(plant.get_body(body_index)):
                p, r = _shape_points(inspector.GetShape(gid))
                X = inspector.GetPoseInFrame(gid).GetAsMatrix4()
                pts.append(p @ X[:3, :3].T + X[:3, 3])
                radii.append(r)
                shapes.append((slot, *_convex(inspector.GetShape(gid)), X[:3]))
            if pts:
                self.points[slot] = (np.vstack(pts), np.concatenate(radii))
        self.tool_slot = order[plant.GetBodyByName(TOOL_BODY, cell.arm).index()]
        self.slot_of_body = {int(b): slot for b, slot in order.items() if slot >= 0}  # plant body index -> slot
        self.X_ToolTip = cell.X_FlangeTip.GetAsMatrix4()  # tool body frame = flange frame
        M = np.zeros((len(self.chain), 3, 3, 4))
        for j, (_, X_PF, axis, _, X_MC_inv) in enumerate(self.chain):
            K = np.zeros((4, 4))
            if axis is not None:  # Rodrigues: R(q) = I + sin(q) K + (1 - cos(q)) K^2
                K[:3, :3] = [[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]]
            for k, part in enumerate((np.eye(4), K, K @ K)):
                M[j, k] = (X_PF @ part @ X_MC_inv)[:3]
        self._arrays = (np.array([c[0] for c in self.chain], np.int64), M, np.array([c[3] for c in self.chain], np.int64))
        self._slots = np.concatenate([np.full(len(p), slot, np.int64) for slot, (p, _) in self.points.items()])
        self._pts = np.vstack([p for p, _ in self.points.values()])
        self._radii = np.concatenate([r for _, r in self.points.values()])
        moving = set()  # slots that some joint moves
        for j, (parent, _, axis, _, _) in enumerate(self.chain):
            if axis is not None or parent in moving:
                moving.add(j)
        self.fixed_slots = frozenset(range(len(self.chain))) - moving
        rows = [e for e in shapes if e[0] in moving]  # the moving shapes, as separation's arm shapes
        self._shapes = (np.array([e[0] for e in rows], np.int64), np.array([e[3] for e in rows]).reshape(-1, 3, 4),
                        np.array([e[1] for e in rows], np.int64), np.array([e[2] for e in rows]).reshape(-1, 3))
        self._grouped, self._grouped_key, self._grouped_for = None, None, None

    def body_poses(self, q) -> list:
        """World poses (n, 4, 4) of every body of the chain (chain order) at configurations (n, 6)."""
        q = np.atleast_2d(np.asarray(q, float))
        out = []
        root = np.broadcast_to(self.X_WRoot, (len(q), 4, 4))
        for parent, X_PF, axis, k, X_MC_inv in self.chain:
            base = root if parent < 0 else out[parent]
            X = base @ X_PF if axis is None else base @ X_PF @ _rotation(axis, q[:, k])
            out.append(X @ X_MC_inv)
        return out

    def slot_poses(self, q) -> np.ndarray:
        """World poses (n, J, 3, 4) of the chain's slots (body frames) at configurations ``q`` (n, 6)."""
        return _slot_poses(np.ascontiguousarray(np.atleast_2d(q), dtype=float), self.X_WRoot[:3].copy(),
                                *self._arrays)

    def step_motion(self, q, carried=None) -> np.ndarray:
        """(n - 1,) m: bound on the largest motion of any point of the arm (and of the carried
        box ``(size (3,), X_TipBox)``) between consecutive configurations of ``q`` (n, 6)."""
        world, _, _ = self.motions(q, carried)
        return world.max(axis=1) if world.shape[1] else np.zeros(len(world))

    def motions(self, q, carried=None, pairs=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per interval of ``q`` (n, 6): ``(world (n - 1, J), relative (n - 1, P), tilt (n,))``.

        ``world[:, j]`` bounds the motion of chain slot j's points in the world (the carried box
        ``(size (3,), X_TipBox)`` is on the tool's slot); ``relative[:, p]`` bounds the motion of
        slot ``pairs[p, 1]``'s points in the frame of slot ``pairs[p, 0]`` (so a distance between
        those two bodies changes by at most that much); ``tilt`` (rad) is the tool axis's angle
        from world -z at each configuration.
        """
        ptr, pts, radii = self._grouped_points(carried)
        pairs = np.zeros((0, 2), np.int64) if pairs is None else np.asarray(pairs, np.int64).reshape(-1, 2)
        return _point_motion(np.ascontiguousarray(np.atleast_2d(q), dtype=float), self.X_WRoot[:3].copy(),
                             *self._arrays, ptr, pts, radii, pairs, self.tool_slot)

    def approach(self, q0, q, carried, slots, normals) -> np.ndarray:
        """(k, m) m: for configurations ``q`` (k, 6) after ``q0`` (6,), a bound on how far the points
        of slot ``slots[c]`` have moved against the world direction ``normals[c]`` (m, 3) since
        ``q0``: max over the slot's points of -n . (p - p0) + 2 sin(theta/2) r. A convex obstacle on
        the far side of a separating plane with normal n at distance d is not reached while this
        stays below d."""
        ptr, pts, radii = self._grouped_points(carried)
        return _approach(np.asarray(q0, float), np.ascontiguousarray(np.atleast_2d(q), dtype=float),
                         self.X_WRoot[:3].copy(), *self._arrays, ptr, pts, radii,
                         np.asarray(slots, np.int64), np.ascontiguousarray(normals, dtype=float))

    def keeps_apart(self, q, world, lo, hi, margin_m: float) -> bool:
        """Whether over every interval of configurations ``q`` (n, 6), with slot motion bounds
        ``world`` (n - 1, J) (:meth:`motions`), the arm's moving geometry (no carried box) stays
        ``margin_m`` from the world-axis box ``lo``-``hi`` (3,) along a world axis: each shape lies
        within its exact bounding box at both ends of an interval grown by its slot's motion bound,
        so within their intersection, which a separating axis keeps off the box."""
        boxes = arm_boxes(self.slot_poses(q), *self._shapes)  # (n, m, 2, 3)
        grow = (world[:, self._shapes[0]] + margin_m)[:, :, None]  # (n - 1, m, 1)
        low = np.maximum(boxes[:-1, :, 0], boxes[1:, :, 0]) - grow
        high = np.minimum(boxes[:-1, :, 1], boxes[1:, :, 1]) + grow
        return bool(np.all(np.any((low > np.asarray(hi)) | (high < np.asarray(lo)), axis=2)))

    def _grouped_points(self, carried):
        """``(ptr (J + 1,), points (k, 3), radii (k,))`` grouped by slot (slot j owns
        ``[ptr[j], ptr[j + 1])``), the carried box's corners on the tool's slot."""
        if self._grouped is not None and carried is self._grouped_for:  # the same object: the same points
            return self._grouped
        key = None if carried is None else (tuple(np.round(carried[0], 9)),
                                            tuple(np.round(carried[1].GetAsMatrix34().ravel(), 9)))
        self._grouped_for = carried
        if self._grouped_key != key or self._grouped is None:
            slots, pts, radii = self._slots, self._pts, self._radii
            if carried is not None:
                size, X_TipBox = carried
                signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                corners = signs * np.asarray(size) / 2
                X_ToolBox = self.X_ToolTip @ X_TipBox.GetAsMatrix4()
                slots = np.concatenate([slots, np.full(8, self.tool_slot)])
                pts = np.vstack([pts, corners @ X_ToolBox[:3, :3].T + X_ToolBox[:3, 3]])
                radii = np.concatenate([radii, np.zeros(8)])
            order = np.argsort(slots, kind="stable")
            ptr = np.searchsorted(slots[order], np.arange(len(self.chain) + 1))
            self._grouped, self._grouped_key = (ptr, np.ascontiguousarray(pts[order]), radii[order]), key
        return self._grouped


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(n, 4, 4) rotations by ``angle`` (n,) about the unit ``axis`` (3,) (Rodrigues)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    out = np.zeros((len(angle), 4, 4))
    out[:, :3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    out[:, 3, 3] = 1.0
    return out


@njit(cache=True, fastmath=True)
def _chain_poses(q, X_root, parents, M, q_index, L, X):
    """World poses ``X`` (J, 3, 4) of the chain at configuration ``q`` (6,) (``L`` (3, 4) scratch)."""
    for j in range(parents.shape[0]):
        if q_index[j] >= 0:
            s, c1 = np.sin(q[q_index[j]]), 1.0 - np.cos(q[q_index[j]])
            for u in range(3):
                for v in range(4):
                    L[u, v] = M[j, 0, u, v] + s * M[j, 1, u, v] + c1 * M[j, 2, u, v]
        else:
            L[:, :] = M[j, 0]
        A = X_root if parents[j] < 0 else X[parents[j]]
        for u in range(3):
            for v in range(4):
                X[j, u, v] = A[u, 0] * L[0, v] + A[u, 1] * L[1, v] + A[u, 2] * L[2, v]
            X[j, u, 3] += A[u, 3]


@njit(cache=True)
def _slot_poses(q, X_root, parents, M, q_index):
    X = np.empty((q.shape[0], parents.shape[0], 3, 4))
    L = np.empty((3, 4))
    for i in range(q.shape[0]):
        _chain_poses(q[i], X_root, parents, M, q_index, L, X[i])
    return X


@njit(cache=True, fastmath=True)
def _approach(q0, q, X_root, parents, M, q_index, ptr, pts, radii, slots, normals):
    """See :meth:`PointMotion.approach`."""
    J, m = parents.shape[0], slots.shape[0]
    X0 = np.empty((J, 3, 4))
    X = np.empty((J, 3, 4))
    L = np.empty((3, 4))
    _chain_poses(q0, X_root, parents, M, q_index, L, X0)
    out = np.zeros((q.shape[0], m))
    for i in range(q.shape[0]):
        _chain_poses(q[i], X_root, parents, M, q_index, L, X)
        for c in range(m):
            b = slots[c]
            turn2 = 3.0
            for u in range(3):
                for v in range(3):
                    turn2 -= X[b, u, v] * X0[b, u, v]
            turn = np.sqrt(max(turn2, 0.0))
            worst = -1e300
            for k in range(ptr[b], ptr[b + 1]):
                along = 0.0
                for u in range(3):
                    du = X[b, u, 3] - X0[b, u, 3]
                    for v in range(3):
                        du += (X[b, u, v] - X0[b, u, v]) * pts[k, v]
                    along -= normals[c, u] * du
                worst = max(worst, along + turn * radii[k])
            out[i, c] = worst
    return out


@njit(cache=True, fastmath=True)
def _point_motion(q, X_root, parents, M, q_index, ptr, pts, radii, pairs, tool_slot):
    """See :meth:`PointMotion.motions`: per interval of ``q`` (n, 6) and chain slot j the max over
    the slot's points ``pts[ptr[j]:ptr[j + 1]]`` of |dp| + 2 sin(theta/2) r (world frame), the same
    for slot ``pairs[p, 1]`` in the frame of slot ``pairs[p, 0]``, and the tool axis's tilt.

    ``M`` (J, 3, 3, 4): a chain entry's local pose is M0 + sin(q) M1 + (1 - cos(q)) M2 (affine 3 x 4).
    """
    n, J, P, NP = q.shape[0], parents.shape[0], pts.shape[0], pairs.shape[0]
    X = np.empty((J, 3, 4))
    Y = np.empty((3, 4))
    L = np.empty((3, 4))
    prev_R = np.empty((J, 3, 3))
    prev_YR = np.empty((NP, 3, 3))
    prev_p = np.empty((P, 3))
    prev_rel = np.empty((NP, P, 3))
    world = np.zeros((max(n - 1, 0), J))
    rel = np.zeros((max(n - 1, 0), NP))
    tilt = np.zeros(n)
    for i in range(n):
        _chain_poses(q[i], X_root, parents, M, q_index, L, X)
        tilt[i] = np.arctan2(np.hypot(X[tool_slot, 0, 2], X[tool_slot, 1, 2]), -X[tool_slot, 2, 2])
        for b in range(J):
            if ptr[b] == ptr[b + 1]:
                continue
            turn = 0.0
            if i > 0:
                turn2 = 3.0
                for u in range(3):
                    for v in range(3):
                        turn2 -= X[b, u, v] * prev_R[b, u, v]
                turn = np.sqrt(max(turn2, 0.0))
            worst = 0.0
            for k in range(ptr[b], ptr[b + 1]):
                d2 = 0.0
                for u in range(3):
                    pu = X[b, u, 3] + X[b, u, 0] * pts[k, 0] + X[b, u, 1] * pts[k, 1] + X[b, u, 2] * pts[k, 2]
                    d2 += (pu - prev_p[k, u]) ** 2
                    prev_p[k, u] = pu
                worst = max(worst, np.sqrt(d2) + turn * radii[k])
            if i > 0:
                world[i - 1, b] = worst
        for p in range(NP):  # Y = X_a^-1 X_b
            a, b = pairs[p, 0], pairs[p, 1]
            for u in range(3):
                for v in range(4):
                    acc = 0.0
                    for w in range(3):
                        acc += X[a, w, u] * (X[b, w, v] - (X[a, w, 3] if v == 3 else 0.0))
                    Y[u, v] = acc
            turn = 0.0
            if i > 0:
                turn2 = 3.0
                for u in range(3):
                    for v in range(3):
                        turn2 -= Y[u, v] * prev_YR[p, u, v]
                turn = np.sqrt(max(turn2, 0.0))
            worst = 0.0
            for k in range(ptr[b], ptr[b + 1]):
                d2 = 0.0
                for u in range(3):
                    pu = Y[u, 3] + Y[u, 0] * pts[k, 0] + Y[u, 1] * pts[k, 1] + Y[u, 2] * pts[k, 2]
                    d2 += (pu - prev_rel[p, k, u]) ** 2
                    prev_rel[p, k, u] = pu
                worst = max(worst, np.sqrt(d2) + turn * radii[k])
            if i > 0:
                rel[i - 1, p] = worst
            for u in range(3):
                for v in range(3):
                    prev_YR[p, u, v] = Y[u, v]
        for j in range(J):
            for u in range(3):
                for v in range(3):
                    prev_R[j, u, v] = X[j, u, v]
    return world, rel, tilt


def _shape_points(shape) -> tuple[np.ndarray, np.ndarray]:
    """Points (k, 3) in the geometry frame and radii (k,): the shape lies within the radii of
    the points' convex hull (segment ends of cylinders and capsules, box corners, sphere centre)."""
    if isinstance(shape, (Cylinder, Capsule)):
        h = shape.length() / 2
        return np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]), np.full(2, shape.radius())
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half, np.zeros(8)
    if isinstance(shape, Sphere):
        return np.zeros((1, 3)), np.array([shape.radius()])
    raise ValueError(f"robot collision geometry {type(shape).__name__} has no motion bound (cylinder, capsule, "
                     f"box or sphere expected)")


def _convex(shape) -> tuple[int, np.ndarray]:
    """``(kind, dim)`` of a shape for :mod:`~tamp.motion.separation`: a box's half extents, or a
    cylinder's or capsule's (radius, half length, 0) (a sphere: a capsule of no length)."""
    if isinstance(shape, Box):
        return BOX, np.array([shape.width(), shape.depth(), shape.height()]) / 2
    if isinstance(shape, Cylinder):
        return CYLINDER, np.array([shape.radius(), shape.length() / 2, 0.0])
    if isinstance(shape, Capsule):
        return CAPSULE, np.array([shape.radius(), shape.length() / 2, 0.0])
    if isinstance(shape, Sphere):
        return CAPSULE, np.array([shape.radius(), 0.0, 0.0])
    raise ValueError(f"collision geometry {type(shape).__name__} has no separating-axis bound (box, cylinder, "
                     f"capsule or sphere expected)")


class CellCollisionChecker:
    """A ``SceneGraphCollisionChecker`` over the cell's arm with box obstacles that follow the scene.

    ``planning_padding_m`` pads robot links against the environment while planning; the tool
    body, which carries the box, gets none on the vertical segments (a box is released 2 mm
    from its neighbours) and the same padding on transits (:meth:`padded_tool`);
    :meth:`zero_padding` switches all padding off for verification.
    """

    def __init__(self, cell: Cell, planning_padding_m: float = 0.01, edge_step_m: float = 0.10):
        diagram, arm, _ = build_robot_diagram(cell.scenario)
        self.cell = cell
        self.planning_padding_m = planning_padding_m
        self.checker = SceneGraphCollisionChecker(
            model=diagram, robot_model_instances=[arm], edge_step_size=edge_step_m,
            env_collision_padding=planning_padding_m, self_collision_padding=0.0,
            implicit_context_parallelism=Parallelism(1),  # one context: shape edits touch one copy
            distance_and_interpolation_provider=LinearDistanceAndInterpolationProvider(
                diagram.plant(), LEVER_M))
        self.plant = self.checker.plant()
        self.tool = self.plant.GetBodyByName(TOOL_BODY, arm)
        self._padding = (planning_padding_m, planning_padding_m)  # (robot-environment, tool-environment) m
        self._set_padding(tool_m=0.0)
        self.motion = PointMotion(cell)
        self._obstacles: dict[tuple, object] = {}  # box key -> its GeometryId (the same in every context)
        self._scene_names: dict[tuple, str] = {}    # box key -> its name in the scene last set
        self._carried, self._carried_id = None, (None, None)  # the carried box's key; (key, GeometryId) in Drake's
        self.scene_updates = 0  # collision shapes the scenes added
        self._drake_shapes = 0
        self._query_port = self.checker.model().scene_graph().get_query_output_port()
        self._filtered = (np.asarray(self.checker.GetFilteredCollisionMatrix()) != 0).tolist()
        self._sg_context = None
        self._fixed = set(self.motion.fixed_slots) | {-1}
        self._pair_roles: dict[tuple[int, int], int] = {}  # geometry id pair -> clearance role
        self._geometry_slot: dict[int, tuple[int, int]] = {}  # geometry id -> (body index, slot or -1)
        self.invariant_pairs = self._measure_invariant_pairs()
        ids = {g.get_value(): g for g in self._query().inspector().GetAllGeometryIds()}
        invariant = CollisionFilterDeclaration()
        for a, b in self.invariant_pairs:
            invariant.ExcludeBetween(GeometrySet(ids[a]), GeometrySet(ids[b]))
        self.checker.PerformOperationAgainstAllModelContexts(  # shapes added later keep it (see _add_shape)
            lambda model, ctx: model.scene_graph().collision_filter_manager(ctx.scene_graph_context()).Apply(invariant))
        slots = sorted(self.motion.points)  # slots with collision geometry
        # robot body pairs that can collide: not filtered (e.g. adjacent links); slots in chain order
        body_of = {s: b for b, s in self.motion.slot_of_body.items()}
        self.self_pairs = np.array([(a, b) for i, a in enumerate(slots) for b in slots[i + 1:]
                                    if not self._filtered[body_of[a]][body_of[b]] and a not in self.motion.fixed_slots],
                                   np.int64).reshape(-1, 2)
        self._pair_column = {(int(a), int(b)): k for k, (a, b) in enumerate(self.self_pairs)}
        self.bound_cap_m = 0.15  # the compiled clearance bounds no distance beyond this
        self._static_bounds = self._model_shapes()
        self._boxes: dict[tuple, BoxObstacle] = {}  # box key -> the box (world shapes of the bounds)
        self._carried_box = None  # (half extents (3,), X_ToolBox (3, 4)) of the carried box's shape
        self._bounds = None  # clearance_bounds' shape arrays for the scene held (None: to be built)
        self._pads = (None, None, None)  # (the bounds, the padding) they were built for, the arm-world paddings
        self.clearance(cell.q_home, 0.08)  # compile the bounds' kernels (or load them from numba's cache) here
        self.config_free(cell.q_home)

    # -- scene -------------------------------------------------------------------------
    def set_scene(self, scene: Scene) -> None:
        """Make the checker hold exactly ``scene``. World-fixed boxes are known by their size and
        pose, not their name, so a carton released at its placement and then listed as packed is
        the same box. The separating-axis bounds follow at once; Drake's SceneGraph only when a
        query needs it (:meth:`_sync_drake`): most queries never do."""
        wanted = {box.key(): box for box in scene.obstacles.values()}
        self._scene_names = {box.key(): name for name, box in scene.obstacles.items()}
        if wanted.keys() != self._boxes.keys():
            self.scene_updates += len(wanted.keys() - self._boxes.keys())
            self._boxes, self._bounds = wanted, None
        carried_key = None if scene.carried is None else BoxObstacle(*scene.carried).key()
        if carried_key != self._carried:
            self._carried, self._carried_box, self._bounds = carried_key, None, None
            if scene.carried is not None:
                size, X_TipBox = scene.carried
                shrunk = np.maximum(np.asarray(size) - 2 * CARRIED_BOX_SHRINK_M, 1e-3)
                X_ToolBox = self.cell.X_FlangeTip @ X_TipBox  # tool body frame = flange frame
                self._carried_box = (shrunk / 2, X_ToolBox.GetAsMatrix34())
                self.scene_updates += 1

    def _sync_drake(self) -> None:
        """Make Drake's SceneGraph hold the scene of :meth:`set_scene`: only boxes that are not
        there yet are added."""
        for key in [k for k in self._obstacles if k not in self._boxes]:
            self._remove_shape(self._obstacles.pop(key))
        for key, box in self._boxes.items():
            if key not in self._obstacles:
                self._obstacles[key] = self._add_shape(self.plant.world_body(), Box(*box.size), box.X_WB)
        if self._carried_id[0] != self._carried:
            self._remove_shape(self._carried_id[1])
            gid = None
            if self._carried_box is not None:
                half, X_ToolBox = self._carried_box
                gid = self._add_shape(self.tool, Box(*(2 * half)), RigidTransform(X_ToolBox))
            self._carried_id = (self._carried, gid)

    def _add_shape(self, body, shape, X_BG: RigidTransform):
        """Register ``shape`` at ``X_BG`` on ``body`` in every SceneGraph context of the checker,
        filtered against the body's own geometry and every body the checker filters against it
        (what the checker's ``AddCollisionShapeToBody`` does, without rebuilding the filters of
        every body pair: about 1 ms instead of 3 ms, both growing with the geometry held): its
        ``GeometryId``, the same in every context."""
        frame = self.plant.GetBodyFrameIdOrThrow(body.index())
        row = self._filtered[int(body.index())]
        against = GeometrySet([frame] + [self.plant.GetBodyFrameIdOrThrow(BodyIndex(j))
                                         for j in range(len(row)) if row[j] and j != int(body.index())])
        template = GeometryInstance(X_BG, shape, f"added shape {self._drake_shapes}")  # ~0.3 ms: its name is checked
        template.set_proximity_properties(ProximityProperties())
        exclude = CollisionFilterDeclaration().ExcludeBetween(GeometrySet(template.id()), against)

        def register(model, ctx):  # a copy keeps the id: one id in every context, as the checker's own
            sg_context = ctx.scene_graph_context()
            model.scene_graph().RegisterGeometry(sg_context, self.plant.get_source_id(), frame, copy.copy(template))
            model.scene_graph().collision_filter_manager(sg_context).Apply(exclude)

        self.checker.PerformOperationAgainstAllModelContexts(register)
        self._drake_shapes += 1
        return template.id()

    def _remove_shape(self, gid) -> None:
        """Remove a shape of :meth:`_add_shape` from every context (None: nothing)."""
        if gid is not None:
            self.checker.PerformOperationAgainstAllModelContexts(
                lambda model, ctx: model.scene_graph().RemoveGeometry(ctx.scene_graph_context(),
                                                                      self.plant.get_source_id(), gid))

    def _query(self):
        if self._sg_context is None:
            self._sg_context = self.checker.model_context().scene_graph_context()
        return self._query_port.Eval(self._sg_context)

    def _set_padding(self, env_m: float | None = None, tool_m: float | None = None) -> None:
        """Pad every robot-environment pair by ``env_m`` (then) the tool's by ``tool_m``, in Drake's
        checker and in the separating-axis checks (:meth:`configs_free`)."""
        if env_m is not None:
            self.checker.SetPaddingAllRobotEnvironmentPairs(env_m)
            self._padding = (env_m, env_m)
        if tool_m is not None:
            self.checker.SetPaddingOneRobotBodyAllEnvironmentPairs(self.tool.index(), tool_m)
            self._padding = (self._padding[0], tool_m)

    @contextmanager
    def padded_tool(self):
        """Pad the tool and carried box too (transits: they need no contact, so keep a margin)."""
        self._set_padding(tool_m=self.planning_padding_m)
        try:
            yield self
        finally:
            self._set_padding(tool_m=0.0)

    @contextmanager
    def edge_step(self, step_m: float):
        """Temporarily check edges at another step (coarse probes whose winner is re-checked)."""
        old = self.checker.edge_step_size()
        self.checker.set_edge_step_size(step_m)
        try:
            yield self
        finally:
            self.checker.set_edge_step_size(old)

    @contextmanager
    def zero_padding(self, env_m: float = 0.0):
        """Check with no padding (the final verification), or only ``env_m`` between the robot and
        the environment (a contact margin)."""
        self._set_padding(env_m=env_m)
        try:
            yield self
        finally:
            self._set_padding(env_m=self.planning_padding_m, tool_m=0.0)

    # -- queries -----------------------------------------------------------------------
    def _apart(self, qs: np.ndarray) -> np.ndarray:
        """(n,) int8 per configuration of ``qs`` (n, 6), with the padding held: 1 where the
        separating-axis bounds show it free, 0 in collision, -1 neither (a Drake check decides)."""
        if self._bounds is None:
            self._bounds = self._bound_arrays()
        if self._pads[0] is not self._bounds or self._pads[1] != self._padding:
            env_role, robot_world = self._bounds[9], self._static_bounds["world_robot"]
            tool = np.asarray(self._bounds[0]) == self.motion.tool_slot
            pads = np.where(tool, self._padding[1], self._padding[0])[:, None] * np.ones(env_role.shape[1])
            pads[:, :len(robot_world)][:, robot_world] = 0.0  # robot bodies that do not move: self padding
            self._pads = (self._bounds, self._padding, pads)
        return configs_apart(self.motion.slot_poses(qs), *self._bounds, self._pads[2])

    def config_free(self, q) -> bool:
        return bool(self.configs_free(np.asarray(q, float)[None])[0])

    def configs_free(self, qs) -> np.ndarray:
        """(n,) bool: configurations (n, 6) free of collision with the padding held: the separating-axis
        bounds first, Drake's check for those they show neither free nor in collision."""
        qs = np.atleast_2d(np.asarray(qs, float))
        shown = self._apart(qs)
        free, unknown = shown == 1, shown < 0
        if unknown.any():
            self._sync_drake()
            free[unknown] = np.asarray(self.checker.CheckConfigsCollisionFree(qs[unknown], parallelize=False), bool)
        return free

    def edge_free(self, q1, q2) -> bool:
        """Drake's edge check: the configurations every edge step of its configuration distance
        from ``q1`` to ``q2`` (6,), both included, free; Drake checks those the separating-axis
        bounds show neither free nor in collision, up to the first collision."""
        q1, q2 = np.asarray(q1, float), np.asarray(q2, float)
        n = max(1, int(np.ceil(self.checker.ComputeConfigurationDistance(q1, q2) / self.checker.edge_step_size())))
        samples = q1 + (q2 - q1) * (np.arange(n + 1) / n)[:, None]
        shown = self._apart(samples)
        if (shown == 0).any():
            return False
        unknown = samples[shown < 0]
        if len(unknown):
            self._sync_drake()
        return all(self.checker.CheckConfigCollisionFree(q) for q in unknown)  # to the first collision

    def path_free(self, configs) -> bool:
        """A polyline (n, 6) is free: its vertices and edge interiors at the edge step, in one batch."""
        configs = np.asarray(configs, float)
        if len(configs) < 2:
            return bool(len(configs) == 0 or self.config_free(configs[0]))
        step = self.checker.edge_step_size()
        samples = [configs[:1]]
        for a, b in zip(configs[:-1], configs[1:]):
            n = max(1, int(np.ceil(float(LEVER_M @ np.abs(b - a)) / step)))
            samples.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
        return bool(self.configs_free(np.vstack(samples)).all())

    # -- clearance (dense verification skips ahead where it is large) -------------------
    def _distance_pairs(self, q, max_distance_m: float) -> list:
        """``(slot A, slot B, geometry pair key, distance m)`` of every pair the checker does not
        filter within ``max_distance_m`` at ``q`` (raw distances: no padding); a slot is a
        PointMotion chain slot, -1 for the environment."""
        self.checker.UpdatePositions(np.asarray(q, float))
        query = self._query()
        out = []
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance_m):
            (body_a, slot_a), (body_b, slot_b) = (self._body_slot(pair.id_A, query.inspector()),
                                                  self._body_slot(pair.id_B, query.inspector()))
            if not self._filtered[body_a][body_b]:
                a, b = pair.id_A.get_value(), pair.id_B.get_value()
                out.append((slot_a, slot_b, (a, b) if a < b else (b, a), pair.distance))
        return out

    def _body_slot(self, gid, inspector) -> tuple[int, int]:
        """``(plant body index, PointMotion slot or -1)`` of a geometry."""
        known = self._geometry_slot.get(gid.get_value())
        if known is None:
            body = int(self.plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).index())
            known = self._geometry_slot[gid.get_value()] = (body, self.motion.slot_of_body.get(body, -1))
        return known

    def _role(self, body_a: int, slot_a: int, body_b: int, slot_b: int) -> int:
        """What a pair of geometries on bodies ``body_a``, ``body_b`` (slots ``slot_a``, ``slot_b``)
        bounds in :meth:`clearance`: the index of its env or self-pair column, -1 (counted as a
        collision only: neither moves) or -2 (filtered by the checker)."""
        if self._filtered[body_a][body_b]:
            return -2
        fixed_a, fixed_b = slot_a in self._fixed, slot_b in self._fixed
        if fixed_a and fixed_b:
            return -1
        if fixed_a or fixed_b:  # the environment, or a robot body that does not move
            return slot_b if fixed_a else slot_a
        return len(self.motion.chain) + self._pair_column[(min(slot_a, slot_b), max(slot_a, slot_b))]

    def _measure_invariant_pairs(self, samples: int = 64, seed: int = 0, spread_m: float = 5e-4) -> frozenset:
        """Geometry pairs (of the model, no added shapes) apart by more than ``spread_m`` and by
        the same distance, within ``spread_m``, at ``samples`` random configurations within the
        joint limits: housings about one joint axis (the base and upper-arm cylinders 0.7 mm
        apart in every configuration), and the base link against the fixtures. They can never
        touch, so they are filtered out of SceneGraph (no collision check or clearance query
        computes them). The tolerance is the scatter of Drake's cylinder-cylinder distances (up
        to 0.15 mm); other pairs vary by centimetres."""
        lower = np.maximum(self.cell.limits.lower, -2 * np.pi)
        upper = np.minimum(self.cell.limits.upper, 2 * np.pi)
        distances: dict = {}
        for q in np.random.default_rng(seed).uniform(lower, upper, (samples, len(lower))):
            for *_, key, d in self._distance_pairs(q, np.inf):
                distances.setdefault(key, []).append(d)
        return frozenset(key for key, d in distances.items()
                         if len(d) == samples and np.ptp(d) <= spread_m and min(d) > spread_m)

    def _model_shapes(self) -> dict:
        """The model's collision shapes as arrays for :func:`~tamp.motion.separation.clearance_bounds`:
        the arm's on its moving slots (``slot``, ``X`` in the body frame, ``kind``, ``dim``),
        the world's (fixtures and the arm's fixed bodies: ``world_*``, poses in the world), the env
        and self roles of their pairs (a clearance column, -2 for a pair that the checker or the
        invariant-pair filter leaves out), and the roles of a world-fixed box (on the world body)
        and of a carried box (on the tool, filtered as the checker filters its shape) against them."""
        query = self._query()
        inspector = query.inspector()
        arm, world = [], []  # (body, slot, geometry id, kind, dim, X (3, 4))
        for gid in inspector.GetAllGeometryIds(Role.kProximity):
            body, slot = self._body_slot(gid, inspector)
            kind, dim = _convex(inspector.GetShape(gid))
            if slot in self._fixed:
                world.append((body, slot, gid.get_value(), kind, dim, query.GetPoseInWorld(gid).GetAsMatrix34()))
            else:
                arm.append((body, slot, gid.get_value(), kind, dim, inspector.GetPoseInFrame(gid).GetAsMatrix34()))
        tool = (int(self.tool.index()), self.motion.tool_slot)
        world_box = (int(self.plant.world_body().index()), -1)  # a box added on the world body

        def role(a, b):  # the invariant pairs are filtered out of SceneGraph
            return -2 if (min(a[2], b[2]), max(a[2], b[2])) in self.invariant_pairs else self._role(*a[:2], *b[:2])

        self_role = np.full((len(arm), len(arm)), -2, np.int64)
        for i, a in enumerate(arm):
            for k in range(i + 1, len(arm)):
                self_role[i, k] = role(a, arm[k])
        X = np.array([w[5] for w in world]).reshape(-1, 3, 4)
        kinds, dims = np.array([w[3] for w in world], np.int64), np.array([w[4] for w in world]).reshape(-1, 3)
        lo, hi = world_boxes(X, kinds, dims)
        return dict(
            slot=np.array([a[1] for a in arm], np.int64), X=np.array([a[5] for a in arm]).reshape(-1, 3, 4),
            kind=np.array([a[3] for a in arm], np.int64), dim=np.array([a[4] for a in arm]).reshape(-1, 3),
            world_X=X, world_kind=kinds, world_dim=dims, world_lo=lo, world_hi=hi,
            world_robot=np.array([w[1] >= 0 for w in world], bool),  # the arm's bodies that do not move
            env_role=np.array([[role(a, w) for w in world] for a in arm], np.int64).reshape(len(arm), len(world)),
            self_role=self_role,
            box_role=np.array([self._role(*a[:2], *world_box) for a in arm], np.int64),
            carried_env_role=np.array([self._role(*tool, *w[:2]) for w in world], np.int64),
            carried_box_role=self._role(*tool, *world_box),
            carried_self_role=np.array([self._role(*tool, *a[:2]) for a in arm], np.int64))

    def _bound_arrays(self) -> tuple:
        """The arguments of :func:`~tamp.motion.separation.clearance_bounds` for the scene held: the
        model's shapes (:meth:`_model_shapes`), the world-fixed boxes and the carried box."""
        m = self._static_bounds
        boxes = list(self._boxes.values())
        X_box = np.array([b.X_WB.GetAsMatrix34() for b in boxes]).reshape(-1, 3, 4)
        half = np.array([b.size for b in boxes], float).reshape(-1, 3) / 2
        box_lo, box_hi = world_boxes(X_box, np.full(len(boxes), BOX, np.int64), half)
        e_X = np.concatenate([m["world_X"], X_box])
        e_kind = np.concatenate([m["world_kind"], np.full(len(boxes), BOX, np.int64)])
        e_dim = np.concatenate([m["world_dim"], half])
        e_lo, e_hi = np.concatenate([m["world_lo"], box_lo]), np.concatenate([m["world_hi"], box_hi])
        env_role = np.hstack([m["env_role"], np.repeat(m["box_role"][:, None], len(boxes), axis=1)])
        slot, X, kind, dim, self_role = m["slot"], m["X"], m["kind"], m["dim"], m["self_role"]
        if self._carried_box is not None:
            half_carried, X_ToolBox = self._carried_box
            n = len(slot)
            slot = np.append(slot, self.motion.tool_slot)
            X = np.concatenate([X, X_ToolBox[None]])
            kind, dim = np.append(kind, BOX), np.vstack([dim, half_carried])
            env_role = np.vstack([env_role, np.concatenate([m["carried_env_role"],
                                                            np.full(len(boxes), m["carried_box_role"], np.int64)])])
            self_role = np.full((n + 1, n + 1), -2, np.int64)
            self_role[:n, :n], self_role[:n, n] = m["self_role"], m["carried_self_role"]
        return slot, X, kind, dim, e_X, e_kind, e_dim, e_lo, e_hi, env_role, self_role

    def clearance(self, q, influence_m: float, planes_m: float = 0.0, contact_m: float = 0.0):
        """Lower bounds (m) on distances at ``q`` (6,), padding ignored (invariant pairs are filtered):
        ``(env (J,), self (P,), smallest, planes)``: ``env[j]`` from PointMotion slot j's geometry
        (the carried box on the tool's) to the environment and to robot bodies that do not move
        (the base link), ``self[p]`` between the two (moving) slots of :attr:`self_pairs` row p,
        each capped at ``influence_m`` (pairs farther apart are not computed); ``smallest`` is the
        smallest distance of any pair, less ``contact_m`` for robot-environment pairs (<= 0: in
        collision, or nearer the environment than that contact margin). Environment
        pairs of the tool's slot (suction cup, carried box) nearer than ``planes_m`` are left out
        of ``env`` and returned as separating planes ``(slots (m,), distances (m,), normals (m,
        3))``: each normal points from the obstacle to the tool's geometry (both convex), see
        :meth:`PointMotion.approach`. Only the tool's: its shapes are boxes and a short cylinder,
        whose witness points (hence normals) Drake computes accurately.

        The compiled separating-axis bounds (:func:`~tamp.motion.separation.clearance_bounds`, up
        to :attr:`bound_cap_m`, their planes the separating slabs) answer alone where they show
        every pair apart (and the environment beyond ``contact_m``); elsewhere Drake's distances
        answer, and the compiled bounds raise the columns that no pair within ``influence_m``
        bounds."""
        q = np.asarray(q, float)
        if self._bounds is None:
            self._bounds = self._bound_arrays()
        n_env = len(self.motion.chain)
        every, off, smallest, *planes = clearance_bounds(
            self.motion.slot_poses(q)[0], *self._bounds, n_env + len(self.self_pairs), self.bound_cap_m,
            self.motion.tool_slot, planes_m, contact_m)
        if smallest > 0.0:
            return off[:n_env], off[n_env:], float(smallest), tuple(planes)
        env, own, smallest, planes = self._signed_distances(q, influence_m, planes_m, contact_m)
        return np.maximum(env, every[:n_env]), np.maximum(own, every[n_env:]), smallest, planes

    def _signed_distances(self, q, influence_m: float, planes_m: float, contact_m: float):
        """:meth:`clearance` from Drake's signed distances within ``influence_m`` alone."""
        self._sync_drake()
        self.checker.UpdatePositions(np.asarray(q, float))
        query = self._query()
        n_env = len(self.motion.chain)
        bounds = [influence_m] * (n_env + len(self.self_pairs))  # env columns, then self pairs
        smallest = influence_m
        roles = self._pair_roles
        plane_slots, plane_d, plane_n = [], [], []
        tool = self.motion.tool_slot
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(influence_m):
            a, b = pair.id_A.get_value(), pair.id_B.get_value()
            role = roles.get((a, b))
            if role is None:
                role = roles[(a, b)] = self._pair_role(pair.id_A, pair.id_B, query.inspector())
            if role == -2:  # filtered
                continue
            d = pair.distance
            smallest = min(smallest, d if role >= n_env else d - contact_m)
            if role < 0:
                continue
            if role == tool and 0.0 < d < planes_m:
                robot_is_a = self._geometry_slot[a][1] == role
                plane_slots.append(role)
                plane_d.append(d)
                plane_n.append(pair.nhat_BA_W if robot_is_a else -pair.nhat_BA_W)
            elif d < bounds[role]:
                bounds[role] = d
        bounds = np.array(bounds)
        planes = (np.array(plane_slots, np.int64), np.array(plane_d), np.array(plane_n).reshape(-1, 3))
        return bounds[:n_env], bounds[n_env:], float(smallest), planes

    def _pair_role(self, id_a, id_b, inspector) -> int:
        """:meth:`_role` of a geometry pair (``GeometryId``s)."""
        return self._role(*self._body_slot(id_a, inspector), *self._body_slot(id_b, inspector))

    def contacts(self, q, within_m: float = 0.0) -> list[str]:
        """``"robot body~what it meets"`` for each robot geometry nearer than ``within_m`` to another
        at ``q``, what it meets named as the scene names it (``bin:3``, ``conveyor``), a fixture's
        geometry (``conveyor::end_stop``), the tool's carried box or another robot body (failure messages:
        which body met which, and whether it is a real overlap or the margin)."""
        self._sync_drake()
        self.checker.UpdatePositions(np.asarray(q, float))
        query = self._query()
        inspector = query.inspector()
        names = {gid.get_value(): self._scene_names.get(key, "box") for key, gid in self._obstacles.items()}
        if self._carried_id[1] is not None:
            names[self._carried_id[1].get_value()] = f"{self.tool.name()}:carried box"
        arm = {int(b) for b in self.plant.GetBodyIndices(self.cell.arm)}
        out = []
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(max(within_m, 0.0) + 1e-9):
            if self._pair_role(pair.id_A, pair.id_B, inspector) == -2:  # a filtered pair
                continue
            ends = []
            for gid in (pair.id_A, pair.id_B):
                body = int(self.plant.GetBodyFromFrameId(inspector.GetFrameId(gid)).index())
                name = names.get(gid.get_value())
                if name is None:
                    name = self.plant.get_body(BodyIndex(body)).name() if body in arm else inspector.GetName(gid)
                ends.append((body in arm, name))
            ends.sort(key=lambda e: not e[0])  # the robot's end (the carried box is on it) first
            if ends[0][0]:
                out.append(f"{ends[0][1]}~{ends[1][1]} ({pair.distance * 1e3:+.1f} mm)")
        return out

    def colliding_bodies(self, q) -> list[str]:
        """Names of robot bodies in collision at ``q`` (for failure messages)."""
        self._sync_drake()
        kinds = self.checker.ClassifyBodyCollisions(np.asarray(q, float))  # indexed by body index
        out = []
        for body_index in self.plant.GetBodyIndices(self.cell.arm):
            kind = str(kinds[int(body_index)])
            if not kind.endswith("kNoCollision"):
                out.append(f"{self.plant.get_body(body_index).name()}({kind.split('.k')[-1]})")
        return out
