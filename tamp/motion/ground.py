"""Grounding of symbolic operations into verified, timed joint trajectories.

``ground(op, world) -> GroundedOp`` for ``Pack`` (from the conveyor or a staging slot),
``Unpack`` (bin -> staging slot) and ``Repack`` (bin -> bin). Pipeline, each step a
separate module: grasp pairs (:mod:`grasps`) -> closed-form IK branches nearest the current
configuration (:mod:`kinematics`) with straight vertical approach/lift/descent/retreat
lines -> OMPL transits (:mod:`planner`) -> toppra timing (:mod:`timing`) -> a check of the
timed segments (:mod:`verify`). An infeasible op returns ``ok=False`` with ``reason`` in
``REASONS``; it never raises (malformed ops, e.g. an item that is not where the op says,
raise ``ValueError``).

Carries are level: the pick and the place configuration share one wrist branch and one
:class:`~tamp.motion.kinematics.LevelSubspace` (q5 and q2 + q3 + q4 equal, 2 pi shifts
included; a pair that does not is refused), and every carry waypoint (vertical lines,
transit layer, OMPL in the subspace's 4 coordinates) lies in it, so the straight edges and
toppra's spline through them keep the tool pointing down. Empty-tool lead-ins use all six joints.

Every timed segment is verified densely inside ``ground``: carried box attached, nearer the
environment than a 0.2 mm contact margin counts as a collision, a check wherever any point of
the arm or carton has moved ``check_step_m`` (5 mm; :class:`~tamp.motion.collision.PointMotion`'s
bound) or a clearance certificate instead, limits on a 2 ms grid. A straight lead-in is
verified at once, with the transits' 10 mm planning padding as its contact margin; only if it
fails is a path searched. The retreat keeps the box it released apart by a separating axis.

Segments of a grounded op, each rest to rest and each in its own collision scene:
``lead_in`` (current configuration -> above the pick; only if the robot is elsewhere),
``approach`` (down onto the box top), ``carry`` (lift, transit, descend, box attached),
``retreat`` (up from the released box). ``duration_s`` is approach + carry + retreat.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform

from tamp.packing.lbcp import HEIGHT_Q
from tamp.packing.spec import BinSpec, Item
from tamp.packing.state import BinState, Placement
from tamp.planning.operations import Pack, Repack, Unpack

from .cell import Cell
from .collision import CARRIED_BOX_SHRINK_M, LEVER_M, BoxObstacle, CellCollisionChecker, Scene
from .grasps import grasp_pairs
from .kinematics import LevelSubspace, level_subspace, nearest_equivalent_many
from .planner import plan_path
from .timing import TimedPath, densify, time_optimal
from .verify import CONTACT_MARGIN_M, compile_kernels, verify_segment

REASONS = ("unreachable", "in_collision", "timing_failed", "budget_exceeded")
PROBE_STEPS = 3  # the transit layer's probes check edges at this many times the edge step


@dataclass
class GroundingConfig:
    """Knobs of grounding.

    Fields:
        clearance_m:        height above the highest obstacle near a pick/place at which the
                            vertical segments start and end.
        footprint_margin_m: how far around a footprint obstacles count for that height.
        vertical_step_m:    spacing of IK samples along vertical segments.
        budget_s:           planning-time budget per op (wall clock): no grasp candidate and no
                            path search starts after it (a trajectory found and verified is kept).
        path_time_s:        time limit of one OMPL query (within the budget).
        planner:            OMPL planner name (``rrtconnect``, ``rrt``, ``rrtstar``).
        max_candidates:     grasp/IK-branch combinations tried, best first.
        check_step_m:       dense verification of every timed segment: the largest motion of
                            any arm or carton point between two collision checks (zero padding);
                            a failed check re-times the raw path, stopping at its corners.
    """

    clearance_m: float = 0.05
    footprint_margin_m: float = 0.02
    vertical_step_m: float = 0.05
    budget_s: float = 2.0
    path_time_s: float = 1.0
    planner: str = "rrtconnect"
    max_candidates: int = 12
    check_step_m: float = 0.005
    seed: int = 0


@dataclass
class World:
    """The cell plus what is in it.

    Fields:
        cell:      the built cell.
        state:     the bin state (packed boxes are obstacles).
        staging:   slot -> ``Item`` parked there; None = ``state.staging`` in slot order.
        q_robot:   (6,) rad, current configuration; None = ``cell.q_home``.
        collision: a checker to reuse across ops (made on first use when None).
        observed:  obstacle name (``"bin:<id>"``, ``"slot:<s>"``, ``"conveyor"``) -> ``BoxObstacle``:
                   where perception sees a carton (its observed size in metres along the
                   box frame's axes, the observed yaw-only pose of its centre); it overrides the
                   box the symbolic cells give, and a picked carton's grasp is planned on it
                   (a carton picked from the bin is carried with its cells' size).
                   None = every carton at its symbolic pose.
    """

    cell: Cell
    state: BinState
    staging: dict | None = None
    q_robot: np.ndarray | None = None
    collision: CellCollisionChecker | None = None
    observed: dict | None = None

    def slots(self) -> dict:
        return dict(self.staging) if self.staging is not None else dict(enumerate(self.state.staging))

    def checker(self) -> CellCollisionChecker:
        if self.collision is None:
            self.collision = CellCollisionChecker(self.cell)
        return self.collision


@dataclass
class Segment:
    name: str
    timed: TimedPath
    scene: Scene


@dataclass
class GroundedOp:
    """The result of grounding one op.

    Fields:
        op:           the operation.
        ok:           a trajectory was found; else ``reason`` (one of ``REASONS``) and ``detail``.
        segments:     the timed segments (see the module docstring).
        duration_s:   approach + carry + retreat seconds (``lead_in_s`` apart).
        plan_time_s:  wall-clock planning time; ``times`` splits it (scene, ik, path, timing, check);
                      ``plan_cpu_s`` is the process CPU time (less sensitive to a shared machine).
        q_end:        (6,) final configuration (above the released box).
        path_methods: transit name -> "direct", "layer" (via the transit layer) or "ompl".
        check_spacing_mm: the largest motion (bound) of any arm or carton point between two
                      consecutive collision checks of the verified segments (<= check_step_m).
        max_tilt_deg: the carried carton's worst tilt from level along the timed carry.
        configs_checked: collision checks of the dense verification.
        certified_skip_mm: the largest motion (bound) between two consecutive checks that a
                      check's clearance certifies collision-free (0 without such skips).
        clearance_queries: how many of ``configs_checked`` were clearance queries.
    """

    op: object
    ok: bool
    reason: str | None = None
    detail: str = ""
    segments: list = field(default_factory=list)
    duration_s: float = 0.0
    lead_in_s: float = 0.0
    plan_time_s: float = 0.0
    plan_cpu_s: float = 0.0
    times: dict = field(default_factory=dict)
    q_end: np.ndarray | None = None
    path_methods: dict = field(default_factory=dict)
    check_spacing_mm: float = 0.0
    max_tilt_deg: float = 0.0
    configs_checked: int = 0
    certified_skip_mm: float = 0.0
    clearance_queries: int = 0

    def sample(self, dt: float = 0.02):
        """``(t (n,), q (n, 6), segment index (n,))`` over all segments back to back."""
        ts, qs, idx, t0 = [], [], [], 0.0
        for k, seg in enumerate(self.segments):
            local = np.arange(0.0, seg.timed.duration, dt)
            ts.append(t0 + local)
            qs.append(seg.timed.q(local))
            idx.append(np.full(len(local), k))
            t0 += seg.timed.duration
        if self.segments:
            last = self.segments[-1].timed
            ts.append([t0])
            qs.append(last.q([last.duration]))
            idx.append([len(self.segments) - 1])
        return np.concatenate(ts), np.concatenate(qs), np.concatenate(idx)


# -- geometry of the op ------------------------------------------------------------------
def placement_box(spec: BinSpec, item: Item, placement: Placement, bottom_cells=None) -> tuple[np.ndarray, np.ndarray]:
    """``(size_m (3,), centre_m (3,))`` in the bin frame of ``item`` at ``placement`` (as ``box_pose_m``:
    the real box centred in its window) with its bottom at ``bottom_cells`` (the real support height,
    e.g. :func:`support_height_cells`; default ``placement.z``, up to a cell above a real support)."""
    c = spec.cell_m
    fx, fy = item.footprint(placement.rotated)
    b = spec.buffer_cells
    l, w, h = np.array(item.extent, float)
    size = np.array([w, l, h] if placement.rotated else [l, w, h]) * c
    z = placement.z if bottom_cells is None else float(bottom_cells)
    return (size,
            np.array([(placement.x + (fx + b) / 2) * c, (placement.y + (fy + b) / 2) * c, (z + h / 2) * c]))


def support_height_cells(state: BinState, item: Item, placement: Placement) -> float:
    """The real top (cells, fine heightmap) of what ``item`` at ``placement`` rests on in ``state``,
    ``item`` itself left out where ``state`` still holds it (a repack)."""
    if item.id in state.items:
        state = state.copy()
        state.remove(item.id)
    x, y, wx, wy = state.window_of(item, placement.x, placement.y, placement.rotated)
    return float(state.height_q[x:x + wx, y:y + wy].max()) / HEIGHT_Q


def _slot_box(cell: Cell, slot: int, item: Item) -> BoxObstacle:
    c = cell.spec.cell_m
    size = np.array(item.extent, float) * c  # staged boxes lie with l along the slot's x
    return BoxObstacle(tuple(size), cell.X_WStagingSlots[slot] @ RigidTransform([0.0, 0.0, size[2] / 2]))


def _bin_box(cell: Cell, state: BinState, item: Item, placement: Placement) -> BoxObstacle:
    """The box where ``placement`` leaves ``item``: on the real top of its support, so that it is let
    go the release height above what it lands on, not up to a cell higher."""
    size, centre = placement_box(state.spec, item, placement, support_height_cells(state, item, placement))
    return BoxObstacle(tuple(size), cell.X_WBin @ RigidTransform(centre))


def _op_geometry(op, world: World):
    """``(pick box, place box, obstacles before, name of the moved box)``; ValueError if the op is malformed."""
    cell, state = world.cell, world.state
    slots = world.slots()
    obstacles = {f"bin:{i}": BoxObstacle(*_box_from_state(cell, state, rec)) for i, rec in state.items.items()}
    for slot, item in slots.items():
        if not 0 <= slot < len(cell.X_WStagingSlots):
            raise ValueError(f"staging slot {slot} does not exist (the cell has {len(cell.X_WStagingSlots)})")
        obstacles[f"slot:{slot}"] = _slot_box(cell, slot, item)
    item = op.item
    if isinstance(op, Pack) and op.source == "conveyor":
        size = np.array(item.extent, float) * cell.spec.cell_m
        obstacles["conveyor"] = BoxObstacle(tuple(size), cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, size[2] / 2]))
    cells = dict(obstacles)  # the boxes as their cells have them
    for name, box in (world.observed or {}).items():
        if name in obstacles or name == "conveyor":  # a carton waiting on the belt is in the way of every op
            obstacles[name] = box
    if isinstance(op, Pack):
        if op.source == "conveyor":
            moved = "conveyor"
            pick = obstacles[moved]
        elif op.source == "staging":
            hits = [s for s, it in slots.items() if it.id == item.id]
            if not hits:
                raise ValueError(f"Pack from staging: item {item.id} is in no staging slot")
            moved = f"slot:{hits[0]}"
            pick = obstacles[moved]
        else:
            raise ValueError(f"Pack source must be 'conveyor' or 'staging', got {op.source!r}")
        if item.id in state.items:
            raise ValueError(f"Pack: item {item.id} is already in the bin")
        place = _bin_box(cell, state, item, op.placement)
    elif isinstance(op, (Unpack, Repack)):
        if item.id not in state.items:
            raise ValueError(f"{type(op).__name__}: item {item.id} is not in the bin")
        moved = f"bin:{item.id}"
        # grasped where it is seen; carried with its cells' size, as a carton from the belt is
        pick = BoxObstacle(cells[moved].size, obstacles[moved].X_WB)
        if isinstance(op, Unpack):
            if not 0 <= op.slot < len(cell.X_WStagingSlots):
                raise ValueError(f"Unpack: staging slot {op.slot} does not exist "
                                 f"(the cell has {len(cell.X_WStagingSlots)})")
            if op.slot in slots:
                raise ValueError(f"Unpack: staging slot {op.slot} already holds item {slots[op.slot].id}")
            place = _slot_box(cell, op.slot, item)
        else:
            place = _bin_box(cell, state, item, op.placement)
    else:
        raise ValueError(f"not an operation: {op!r}")
    if moved in (world.observed or {}) and moved.startswith("bin:"):
        obstacles = _apart_from(obstacles, moved, set(world.observed), CARRIED_BOX_SHRINK_M)
    return pick, place, obstacles, moved


def _apart_from(obstacles: dict, moved: str, seen: set, max_push_m: float) -> dict:
    """``obstacles`` with every seen carton that the seen ``moved`` one interpenetrates by at most
    ``max_push_m`` pushed horizontally out of it, along the moved box's axis that needs the least
    push. Two cartons that stand in the bin do not overlap: such an overlap is the cameras' error
    (a millimetre or two on a carton seen from one side), and the cup seals on the picked carton
    where it really is and lifts it straight up from there. A deeper overlap is kept (and
    refuses the op): the picked carton may be the one misread, and its grasp would carry that
    error into the placement."""
    box = obstacles[moved]
    R, half = box.X_WB.rotation().matrix(), np.asarray(box.size) / 2
    out = dict(obstacles)
    for name in seen & set(obstacles) - {moved}:
        ob = obstacles[name]
        if not boxes_overlap(box, ob):
            continue
        d = ob.X_WB.translation() - box.X_WB.translation()
        R_ob, half_ob = ob.X_WB.rotation().matrix(), np.asarray(ob.size) / 2
        depth = [half[k] + np.abs(R_ob.T @ R[:, k]) @ half_ob - abs(d @ R[:, k]) for k in range(2)]
        k = int(np.argmin(depth))
        if depth[k] > max_push_m:
            continue
        shift = R[:, k] * np.sign(d @ R[:, k]) * (depth[k] + 1e-5)
        out[name] = BoxObstacle(ob.size, RigidTransform(ob.X_WB.rotation(), ob.X_WB.translation() + shift))
    return out


def boxes_overlap(a: BoxObstacle, b: BoxObstacle, tol_m: float = 1e-6) -> bool:
    """Two oriented boxes interpenetrate by more than ``tol_m`` (separating-axis test over the
    15 axes: the 3 face normals of each and their 9 cross products)."""
    return bool(overlapping(a, [b], tol_m)[0])


def overlapping(a: BoxObstacle, boxes: list, tol_m: float = 1e-6) -> np.ndarray:
    """(n,) bool: which of ``boxes`` the oriented box ``a`` interpenetrates by more than ``tol_m``.

    World-axis bounding boxes first (a pair apart by more than ``-tol_m`` along a world axis is
    apart on some separating axis too: a box pair's least penetration lies along one of the 15
    axes), then the separating-axis test over the 15 axes for the rest, all pairs at once."""
    out = np.zeros(len(boxes), bool)
    if not boxes:
        return out
    Ra = a.X_WB.rotation().matrix()
    ha = np.asarray(a.size, float) / 2
    Rb = np.array([b.X_WB.rotation().matrix() for b in boxes])
    hb = np.array([b.size for b in boxes], float) / 2
    d = np.array([b.X_WB.translation() for b in boxes]) - a.X_WB.translation()
    reach = np.abs(Ra) @ ha + np.einsum("nij,nj->ni", np.abs(Rb), hb)
    near = np.nonzero(np.all(np.abs(d) <= reach - tol_m, axis=1))[0]
    if not len(near):
        return out
    A = Ra.T  # rows: a's axes in the world
    B = np.transpose(Rb[near], (0, 2, 1))  # (m, 3, 3), rows: each b's axes
    m = len(near)
    cross = np.cross(A[None, :, None, :], B[:, None, :, :]).reshape(m, 9, 3)
    axes = np.concatenate([np.broadcast_to(A, (m, 3, 3)), B, cross], axis=1)  # (m, 15, 3)
    norm = np.linalg.norm(axes, axis=2)
    valid = norm > 1e-9  # parallel edges: their cross product is no axis
    u = axes / np.where(valid, norm, 1.0)[..., None]
    r_a = np.abs(u @ A.T) @ ha
    r_b = np.einsum("mkj,mj->mk", np.abs(np.einsum("mki,mji->mkj", u, B)), hb[near])
    apart = valid & (np.abs(np.einsum("mki,mi->mk", u, d[near])) > r_a + r_b - tol_m)
    out[near] = ~apart.any(axis=1)
    return out


def _carried_box_meets(box: BoxObstacle, obstacles: dict) -> str | None:
    """The name of an obstacle that the carried box's collision shape (``box`` shrunk by
    ``CARRIED_BOX_SHRINK_M`` on every face) at ``box``'s pose interpenetrates, or None."""
    shape = BoxObstacle(tuple(np.maximum(np.asarray(box.size) - 2 * CARRIED_BOX_SHRINK_M, 1e-3)), box.X_WB)
    names = list(obstacles)
    hits = np.nonzero(overlapping(shape, [obstacles[n] for n in names]))[0]
    return names[hits[0]] if len(hits) else None


def _box_from_state(cell, state, rec):
    size, X = cell.box_pose_in_world(state, rec)
    return tuple(size), X


def _clear_height(cell: Cell, obstacles: dict, exclude: str, box: BoxObstacle, margin: float) -> float:
    """Highest top (m) of fixtures and boxes whose footprint comes within ``margin`` of ``box``'s."""
    c = box.X_WB.translation()
    half = np.abs(box.X_WB.rotation().matrix()[:2, :2]) @ (np.asarray(box.size[:2]) / 2) + margin
    lo, hi = c[:2] - half, c[:2] + half
    boxes = [ob for name, ob in obstacles.items() if name != exclude]
    aabbs = cell.fixture_aabbs
    if boxes:
        centres = np.array([ob.X_WB.translation() for ob in boxes])
        reach = np.array([np.abs(ob.X_WB.rotation().matrix()) @ (np.asarray(ob.size) / 2) for ob in boxes])
        aabbs = np.concatenate([aabbs, np.stack([centres - reach, centres + reach], axis=1)])
    # things far above the wrist (ceiling camera) are no obstacle to a vertical move
    near = ((aabbs[:, 0, 2] <= c[2] + box.size[2] / 2 + 1.0) & (aabbs[:, 0, 0] < hi[0]) & (lo[0] < aabbs[:, 1, 0])
            & (aabbs[:, 0, 1] < hi[1]) & (lo[1] < aabbs[:, 1, 1]))
    return float(max(c[2] - box.size[2] / 2, aabbs[near, 1, 2].max(initial=-np.inf)))


# -- IK along vertical lines -------------------------------------------------------------
def _line_configs(cell: Cell, X_WTop: RigidTransform, X_WBottom: RigidTransform, branch: int, q_top,
                  step_m: float, q_bottom=None) -> np.ndarray | None:
    """Configurations (n, 6) from the top pose straight down to the bottom pose on one IK branch.

    Anchored at ``q_top`` (walking down), or at ``q_bottom`` (walking up, returned top first).
    None where the branch leaves the reachable set, the joint limits or jumps (a flip).
    """
    p_top, p_bot = X_WTop.translation(), X_WBottom.translation()
    if q_bottom is not None:
        up = _line_configs(cell, RigidTransform(X_WTop.rotation(), p_bot), RigidTransform(X_WTop.rotation(), p_top),
                           branch, q_bottom, step_m)
        return None if up is None else up[::-1]
    n = max(1, int(np.ceil(np.linalg.norm(p_top - p_bot) / step_m)))
    fractions = np.arange(1, n + 1) / n
    sols = cell.ik_branches_at(X_WTop.rotation(), p_top + np.outer(fractions, p_bot - p_top))[:, branch]
    if np.isnan(sols).any():
        return None
    q = np.unwrap(np.vstack([np.asarray(q_top, float), sols]), axis=0)
    if np.abs(np.diff(q, axis=0)).max() > 0.5 or np.any(q < cell.limits.lower) or np.any(q > cell.limits.upper):
        return None
    return q


def _raised(X: RigidTransform, z: float) -> RigidTransform:
    p = X.translation().copy()
    p[2] = z
    return RigidTransform(X.rotation(), p)


def _cost(a, b) -> float:
    return float(LEVER_M @ np.abs(np.asarray(b) - np.asarray(a)))


def onto_carry_subspace(q_pick, q_place, lower, upper) -> np.ndarray:
    """``q_place`` (..., 6) moved onto the level subspace of ``q_pick`` (..., 6) (both tool down) by a
    2 pi shift of q4, so that a carry between them stays level; NaN rows (refused) where the two lie
    on different wrist branches (q5 differs) or the shifted q4 leaves its limits."""
    q_pick, q = np.asarray(q_pick, float), np.array(q_place, float)
    q[..., 3] += 2 * np.pi * np.round((q_pick[..., 1:4].sum(-1) - q[..., 1:4].sum(-1)) / (2 * np.pi))
    bad = ((np.abs(q[..., 4] - q_pick[..., 4]) > 1e-6) | (q[..., 3] < lower[3]) | (q[..., 3] > upper[3])
           | (np.abs(q[..., 1:4].sum(-1) - q_pick[..., 1:4].sum(-1)) > 1e-6))
    q[bad] = np.nan
    return q


def _candidates(cell: Cell, pairs, z_pick_above: float, z_place_above: float, q_robot, limit: int | None = None):
    """All (score, pair, pick branch, place branch, q above pick, q above place), best first (the
    first ``limit`` of them when given);
    only pairs that :func:`onto_carry_subspace` accepts (pick and place on one level subspace).

    IK runs once per distinct tool pose (4 pick yaws, at most 4 place yaws), in one batch.
    """
    lower, upper = cell.limits.lower, cell.limits.upper
    if not pairs:
        return [], {"pick": False, "place": False}
    # per pair: above pick, pick, above place, place (3 x 4 tool-tip poses)
    poses = np.repeat(np.array([[pr.X_WTipPick.GetAsMatrix34(), pr.X_WTipPlace.GetAsMatrix34()] for pr in pairs]),
                      2, axis=1)
    poses[:, 0, 2, 3], poses[:, 2, 2, 3] = z_pick_above, z_place_above
    _, first, inverse = np.unique(np.round(poses.reshape(-1, 12), 9), axis=0, return_index=True, return_inverse=True)
    rows = np.asarray(inverse, np.int64).reshape(-1, 4)
    sols = cell.ik_branches_at_poses(poses.reshape(-1, 3, 4)[first])  # each distinct pose once: (poses, 8, 6)
    valid = ~np.isnan(sols[:, :, 0])
    ia, ip, la, lp = rows.T
    reach = {"pick": bool((valid[ia].any(axis=1) & valid[ip].any(axis=1)).any()),
             "place": bool((valid[la].any(axis=1) & valid[lp].any(axis=1)).any())}
    # all pairs at once: (pairs, pick branch, place branch)
    qp = nearest_equivalent_many(sols[ia], q_robot, lower, upper)  # (P, 8, 6)
    qp[~(valid[ia] & valid[ip])] = np.nan
    ql = nearest_equivalent_many(sols[la][:, None, :, :], qp[:, :, None, :], lower, upper)  # (P, 8, 8, 6)
    ql[np.broadcast_to(~(valid[la] & valid[lp])[:, None, :], ql.shape[:3])] = np.nan
    with np.errstate(invalid="ignore"):
        ql = onto_carry_subspace(np.broadcast_to(qp[:, :, None, :], ql.shape), ql, lower, upper)
    score = (np.abs(qp - q_robot) @ LEVER_M)[:, :, None] + np.abs(ql - qp[:, :, None, :]) @ LEVER_M
    finite = np.isfinite(score)
    where = np.argwhere(finite)  # in (pair, pick branch, place branch) order
    order = np.argsort(score[finite], kind="stable")  # ties keep that order
    out = [(float(score[k, bp, bl]), pairs[k], int(bp), int(bl), qp[k, bp], ql[k, bp, bl])
           for k, bp, bl in where[order[:limit]]]
    return out, reach


# -- the entry point ---------------------------------------------------------------------
def ground(op, world: World, config: GroundingConfig | None = None) -> GroundedOp:
    """Ground one operation in ``world`` (which is not changed). See the module docstring.

    Work is ordered by collision scene (approach, then carry, then retreat) so that the
    checker's box shapes change as few times as possible.
    """
    cfg = config or GroundingConfig()
    collision = world.checker()  # built once per world/cell, not part of an op's planning time
    compile_kernels(collision.motion)  # once per process, likewise
    t_start, cpu_start = time.perf_counter(), time.process_time()
    times = {"scene": 0.0, "ik": 0.0, "path": 0.0, "timing": 0.0, "check": 0.0}
    cell = world.cell
    q_robot = np.asarray(cell.q_home if world.q_robot is None else world.q_robot, float)

    def fail(reason, detail):
        return GroundedOp(op, False, reason, detail, plan_time_s=time.perf_counter() - t_start,
                          plan_cpu_s=time.process_time() - cpu_start, times=times)

    def elapsed():
        return time.perf_counter() - t_start

    def use(scene):
        t = time.perf_counter()
        collision.set_scene(scene)
        times["scene"] += time.perf_counter() - t

    checks = {"spacing_m": 0.0, "tilt_rad": 0.0, "configs": 0, "certified_m": 0.0, "queries": 0}

    def timed_segment(name, waypoints, scene, apart=(), contact_m=CONTACT_MARGIN_M):
        """Timed and densely verified (``apart``, ``contact_m``: see :func:`verify_segment`):
        ``(Segment, None)`` or ``(None, (reason, detail))``."""
        t = time.perf_counter()
        timed = time_optimal(densify(waypoints), cell.limits.velocity, cell.limits.acceleration)
        times["timing"] += time.perf_counter() - t
        if timed is None:
            return None, ("timing_failed", f"toppra found no parametrisation of the {name} segment")
        t = time.perf_counter()
        carrying = scene.carried is not None

        def verify(timed_path):
            return verify_segment(timed_path, scene, collision, cell.limits, step_m=cfg.check_step_m, dt=2e-3,
                                  motion=collision.motion, tilt=carrying, apart=apart, contact_m=contact_m)

        verdict = verify(timed)
        if not verdict.ok and "collision" in verdict.reason and len(waypoints) > 2:
            # the spline cut a corner of the checked polyline: time the polyline itself
            chained = _stop_at_corners(waypoints, cell)
            if chained is not None:
                timed = chained
                verdict = verify(timed)
        times["check"] += time.perf_counter() - t
        if not verdict.ok:
            return None, ("in_collision" if "collision" in verdict.reason else "timing_failed",
                          f"{name}: {verdict.reason}")
        checks["spacing_m"] = max(checks["spacing_m"], verdict.spacing_m)
        checks["configs"] += verdict.checked
        checks["certified_m"] = max(checks["certified_m"], verdict.certified_m)
        checks["queries"] += verdict.clearance_queries
        if carrying:
            checks["tilt_rad"] = max(checks["tilt_rad"], verdict.max_tilt_rad)
        return Segment(name, timed, scene), None

    methods_of = [{}]

    def direct(name, q_from, q_to, scene):
        """The straight transit timed and verified at once, with the transits' planning padding as
        the verification's contact margin instead of a planning check first: a Segment or None."""
        seg, _ = timed_segment(name, np.stack([q_from, q_to]), scene, contact_m=collision.planning_padding_m)
        if seg is not None:
            methods_of[0][name] = "direct"
        return seg

    def transit(name, q_from, from_pose, q_to, to_pose, z_via, subspace=None):
        remaining = cfg.budget_s - elapsed()
        if remaining <= 0:
            return None, ("budget_exceeded", f"no time left for the {name} path")
        t = time.perf_counter()
        with collision.padded_tool():
            path, status = _transit(cell, collision, q_from, from_pose, q_to, to_pose, z_via, cfg,
                                    min(cfg.path_time_s, remaining), subspace)
        times["path"] += time.perf_counter() - t
        if path is None:
            return None, ("in_collision" if "collision" in status else "budget_exceeded", f"{name}: {status}")
        methods_of[0][name] = status
        return path, None

    t = time.perf_counter()
    pick, place, obstacles, moved = _op_geometry(op, world)
    carry_obstacles = {k: v for k, v in obstacles.items() if k != moved}
    margin = cfg.footprint_margin_m
    h = pick.size[2]
    top_pick = pick.X_WB.translation()[2] + h / 2
    z_pick_above = max(_clear_height(cell, obstacles, moved, pick, margin) + h, top_pick) + cfg.clearance_m
    z_place_above = max(_clear_height(cell, carry_obstacles, "", place, margin) + h,
                        place.X_WB.translation()[2] + h / 2) + cfg.clearance_m
    z_layer_empty = _transit_layer(cell, obstacles) + cfg.clearance_m
    z_layer = _transit_layer(cell, carry_obstacles) + h + cfg.clearance_m
    pairs = grasp_pairs(pick.size, pick.X_WB, place.size, place.X_WB)
    approach_scene = Scene(obstacles)
    retreat_scene = Scene(dict(carry_obstacles, placed=place))
    times["scene"] += time.perf_counter() - t
    # every candidate's carry starts with the box at its pick pose and ends with it at its place
    # pose: a box that meets a neighbour there fails them all, so say so before planning any
    for where, box in (("pick", pick), ("place", place)):
        hit = _carried_box_meets(box, carry_obstacles)
        if hit is not None:
            return fail("in_collision", f"the carried box at its {where} pose meets {hit}")

    t = time.perf_counter()
    cands, reach = _candidates(cell, pairs, z_pick_above, z_place_above, q_robot, cfg.max_candidates)
    times["ik"] += time.perf_counter() - t
    if not reach["pick"] or not reach["place"]:
        where = "pick" if not reach["pick"] else "place"
        return fail("unreachable", f"no IK solution at or above the {where} pose")
    if not cands:
        return fail("unreachable", "no IK branch within the joint limits")

    robot_pose = _tool_down_pose(cell, q_robot)
    last_err, tried = None, 0
    for _, pair, bp, bl, q_above_pick, q_above_place in cands[:cfg.max_candidates]:
        if elapsed() > cfg.budget_s:
            return fail("budget_exceeded", f"{tried} grasp/IK candidates failed within the budget"
                        + (f" (last: {last_err[1]})" if last_err else ""))
        t = time.perf_counter()
        down_pick = _line_configs(cell, _raised(pair.X_WTipPick, z_pick_above), pair.X_WTipPick, bp,
                                  q_above_pick, cfg.vertical_step_m)
        down_place = _line_configs(cell, _raised(pair.X_WTipPlace, z_place_above), pair.X_WTipPlace, bl,
                                   q_above_place, cfg.vertical_step_m)
        times["ik"] += time.perf_counter() - t
        if down_pick is None or down_place is None:
            continue
        tried += 1
        methods = methods_of[0] = {}
        checks.update(spacing_m=0.0, tilt_rad=0.0, configs=0, certified_m=0.0, queries=0)
        result, last_err = _try_candidate(
            cand=dict(pair=pair, bp=bp, bl=bl, down_pick=down_pick, down_place=down_place, robot_pose=robot_pose),
            use=use, transit=transit, direct=direct, timed_segment=timed_segment, q_robot=q_robot,
            approach_scene=approach_scene, retreat_scene=retreat_scene, carry_obstacles=carry_obstacles,
            pick=pick, z_layer=z_layer, z_layer_empty=z_layer_empty)
        if result is None:
            continue
        segments = result  # kept even if its checks ended past the budget: it is verified, and ready
        lead_in = sum(sg.timed.duration for sg in segments if sg.name == "lead_in")
        return GroundedOp(op, True, segments=segments, duration_s=sum(sg.timed.duration for sg in segments) - lead_in,
                          lead_in_s=lead_in, plan_time_s=elapsed(), plan_cpu_s=time.process_time() - cpu_start,
                          times=times, q_end=down_place[0].copy(), path_methods=methods,
                          check_spacing_mm=1e3 * checks["spacing_m"], max_tilt_deg=float(np.degrees(checks["tilt_rad"])),
                          configs_checked=checks["configs"], certified_skip_mm=1e3 * checks["certified_m"],
                          clearance_queries=checks["queries"])
    if last_err is not None:
        return fail(last_err[0], f"all {tried} grasp/IK candidates failed; last: {last_err[1]}")
    return fail("unreachable", "no grasp/IK candidate has a straight vertical approach within the joint limits")


def _try_candidate(cand, use, transit, direct, timed_segment, q_robot, approach_scene, retreat_scene,
                   carry_obstacles, pick, z_layer, z_layer_empty):
    """Segments for one grasp/IK candidate, scene by scene: ``(segments, None)`` or ``(None, (reason, detail))``."""
    pair, bp, bl = cand["pair"], cand["bp"], cand["bl"]
    down_pick, down_place = cand["down_pick"], cand["down_place"]
    segments = []
    # approach scene: the lead-in to above the box and the descent onto it
    use(approach_scene)
    if _cost(q_robot, down_pick[0]) > 1e-6:
        seg = direct("lead_in", q_robot, down_pick[0], approach_scene)
        if seg is None:
            path, err = transit("lead_in", q_robot, cand["robot_pose"], down_pick[0], (pair.X_WTipPick, bp),
                                z_layer_empty)
            if err:
                return None, err
            seg, err = timed_segment("lead_in", path, approach_scene)
            if err:
                return None, err
        segments.append(seg)
    seg, err = timed_segment("approach", down_pick, approach_scene)
    if err:
        return None, err
    segments.append(seg)
    # carry scene: the box on the tool, lifted, moved and lowered, all in one level subspace
    carry_scene = Scene(carry_obstacles, (pick.size, pair.X_TipBox))
    use(carry_scene)
    level = level_subspace(down_pick[-1])
    if level.offset(np.vstack([down_pick, down_place])) > 1e-6:
        return None, ("unreachable", "the vertical lines leave the pick's wrist branch")
    down_pick, down_place = level.project(down_pick), level.project(down_place)
    path, err = transit("transit", down_pick[0], (pair.X_WTipPick, bp), down_place[0], (pair.X_WTipPlace, bl), z_layer,
                        level)
    if err:
        return None, err
    seg, err = timed_segment("carry", level.project(np.vstack([down_pick[::-1], path[1:], down_place[1:]])), carry_scene)
    if err:
        return None, err
    segments.append(seg)
    # retreat scene (the box released at its place): the arm rises from the released box, which a
    # separating axis keeps apart (no collision shape to add; a shape where that test fails)
    seg, err = timed_segment("retreat", down_place[::-1], retreat_scene, apart=("placed",))
    if err:
        return None, err
    segments.append(seg)
    return segments, None


def _tool_down_pose(cell: Cell, q) -> tuple[RigidTransform, int] | None:
    """``(X_WTip, IK branch)`` of a configuration whose tool points straight down (the end of
    every op, and home), so that a lead-in can rise from it on its own branch; None otherwise."""
    X = cell.fk_tip(q)
    if X.rotation().matrix()[2, 2] > -1.0 + 1e-9:
        return None
    sols = cell.ik_branches_many([X])[0]
    with np.errstate(invalid="ignore"):
        off = np.abs((sols - np.asarray(q) + np.pi) % (2 * np.pi) - np.pi).max(axis=1)
    k = int(np.nanargmin(off)) if np.isfinite(off).any() else -1
    return (X, k) if k >= 0 and off[k] < 1e-6 else None


def _transit_layer(cell: Cell, obstacles: dict) -> float:
    """Top (m) of the highest box or fixture below the ceiling camera (the transit layer's floor)."""
    tops = [ob.X_WB.translation()[2] + ob.size[2] / 2 for ob in obstacles.values()]
    tops += [a[1][2] for a in cell.fixture_aabbs if a[0][2] < 1.5]
    return float(max(tops))


def _transit(cell, collision, q_from, from_pose, q_to, to_pose, z_via, cfg, time_limit_s,
             subspace: LevelSubspace | None = None):
    """``(path (n, 6) or None, how)``: how = "direct", "layer" or "ompl".

    "layer": straight up to the transit layer ``z_via`` on the start's IK branch, across, and
    straight down on the goal's branch, then shortcut: the lowest points of the two vertical
    lines that one free joint-space edge joins (bisection; every kept edge is checked).
    With ``subspace`` (a carry) the vertical lines are projected onto it and OMPL plans in it.
    """
    if collision.edge_free(q_from, q_to):
        return np.stack([q_from, q_to]), "direct"
    up = [np.asarray(q_from)]
    if from_pose is not None and z_via > _above_z(cell, q_from):
        line = _line_configs(cell, _raised(from_pose[0], z_via), _raised(from_pose[0], _above_z(cell, q_from)),
                             from_pose[1], None, cfg.vertical_step_m, q_bottom=q_from)
        line = _onto(subspace, line)
        up = None if line is None else list(line[::-1])  # bottom (q_from) first
    down = [np.asarray(q_to)]
    if up is not None and z_via > _above_z(cell, q_to):
        line = _line_configs(cell, _raised(to_pose[0], z_via), _raised(to_pose[0], _above_z(cell, q_to)),
                             to_pose[1], None, cfg.vertical_step_m, q_bottom=q_to)
        line = _onto(subspace, line)
        down = None if line is None else list(line)[::-1]  # bottom (q_to) first
    if up is not None and down is not None:
        i, j = len(up) - 1, len(down) - 1
        # probes at twice the edge step (a collision they find is real; a free probe is only a
        # candidate): the tops, then bisection for the lowest points; the edge kept is checked at
        # the full step, one sample above the lowest free one (a shortcut that grazes an obstacle
        # is no good), and the tops' edge at the full step only if that shortcut fails. Of the
        # vertical lines only the parts the path keeps are checked (at the full step): the rest
        # of a line up to the transit layer is not travelled
        with collision.edge_step(PROBE_STEPS * collision.checker.edge_step_size()):
            tops = collision.edge_free(up[i], down[j])
            if tops:
                j = min(_lowest(lambda k: collision.edge_free(up[i], down[k]), j) + 1, len(down) - 1)
                i = min(_lowest(lambda k: collision.edge_free(up[k], down[j]), i) + 1, len(up) - 1)
        if (tops and collision.path_free(up[:i + 1]) and collision.path_free(down[:j + 1])
                and collision.edge_free(up[i], down[j])):
            return np.array(up[:i + 1] + down[:j + 1][::-1]), "layer"
        if (tops and (i, j) != (len(up) - 1, len(down) - 1) and collision.path_free(up)
                and collision.path_free(down) and collision.edge_free(up[-1], down[-1])):
            return np.array(up + down[::-1]), "layer"
    res = plan_path(collision, q_from, q_to, cell.limits.lower, cell.limits.upper, time_limit_s=time_limit_s,
                    planner=cfg.planner, seed=cfg.seed, subspace=subspace)
    return res.path, ("ompl" if res.path is not None else res.status)


def _onto(subspace: LevelSubspace | None, line: np.ndarray) -> np.ndarray | None:
    """A vertical line's configurations on ``subspace`` (None if they are on another wrist branch)."""
    if subspace is None or line is None:
        return line
    return subspace.project(line) if subspace.offset(line) <= 1e-6 else None


def _lowest(free, top: int) -> int:
    """Smallest k in [0, top] with ``free(k)``, by bisection (``free(top)`` holds)."""
    if free(0):
        return 0
    lo, hi = 0, top
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if free(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _above_z(cell: Cell, q) -> float:
    return float(cell.fk_tip(q).translation()[2])


class _Chain:
    """Rest-to-rest timed pieces played one after another (the interface of ``TimedPath``)."""

    def __init__(self, pieces):
        self.pieces = pieces
        self.starts = np.r_[0.0, np.cumsum([p.duration for p in pieces])]
        self.duration = float(self.starts[-1])
        self.waypoints = np.vstack([p.waypoints for p in pieces])
        self.time_scale = max(p.time_scale for p in pieces)

    def grid(self, dt: float) -> np.ndarray:
        return np.unique(np.concatenate([start + p.grid(dt) for start, p in zip(self.starts, self.pieces)]))

    def limits(self, v_max, a_max, lower, upper, dt: float = 1e-3):
        ratios = [p.limits(v_max, a_max, lower, upper, dt) for p in self.pieces]
        return max(r[0] for r in ratios), max(r[1] for r in ratios), all(r[2] for r in ratios)

    def _eval(self, t, order):
        t = np.atleast_1d(np.asarray(t, float))
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        out = np.empty((len(t), 6))
        for j in np.unique(k):
            sel = k == j
            local = np.clip(t[sel] - self.starts[j], 0.0, self.pieces[j].duration)
            piece = self.pieces[j]
            out[sel] = (piece.q, piece.qd, piece.qdd)[order](local)
        return out

    def q(self, t):
        return self._eval(t, 0)

    def qd(self, t):
        return self._eval(t, 1)

    def qdd(self, t):
        return self._eval(t, 2)


def _stop_at_corners(waypoints: np.ndarray, cell: Cell):
    pieces = []
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        if np.abs(b - a).max() < 1e-9:
            continue
        timed = time_optimal(np.stack([a, b]), cell.limits.velocity, cell.limits.acceleration)
        if timed is None:
            return None
        pieces.append(timed)
    return _Chain(pieces) if pieces else None
