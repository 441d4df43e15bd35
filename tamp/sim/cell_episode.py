"""The closed loop of the pick-and-place cell over a stream of cartons, in a physical world.

The world (``tamp.sim.world.PhysicalWorld``) holds the truth: every carton a body with its
real size, mass and CoG, at the pose where it really settled. The robot's belief is a
``BinState`` plus the poses its cameras observed; nothing the planner uses is read from
the world. Per arriving carton:

1. the carton lands on the belt at a random pose; the conveyor camera estimates its size and
   pose (``CellCameras.perceive_carton``); the symbolic layer plans with the perceived item
   and the grasp is planned at the estimated pose;
2. the policy picks among the LBCP-stable EMS candidates; every pick is grounded by
   ``tamp.motion.ground`` (which verifies the timed trajectory densely); a candidate whose
   op cannot be grounded is masked and the policy picks again (a grounding failure; the
   decision is *recovered* when a later pick grounds), and a carton of the same size is not
   offered a place refused in collision again while the belief around it is unchanged. An op
   that only ran out of planning budget is first grounded once more with twice the budget;
3. with no stable (or no groundable) candidate, SRP plans a rearrangement, grounded op by op
   on the intermediate belief before anything moves; a plan with an op that cannot be
   grounded is dropped and SRP asked again (another seed; a carton the plan had to move but the
   robot could not is left where it is, ``MCTSConfig.fixed``);
4. each op runs in the Drake arm simulation (``ArmExecutor``); the suction cup seals on the
   carton where it really is, carries it with the executed tool and lets it go a few mm
   above its target (``tamp.sim.suction``); it settles in the world. The executed motion is
   checked against the world's true boxes (``world_collisions``), the released carton's
   settled pose against the planned one (``placement_error``);
5. the ceiling camera renders the world; each visible carton's observed pose is compared with
   the belief and a carton that settled off is re-registered at its observed cells
   (``state_corrections``); a belief that is no longer LBCP-stable there is repaired by
   repacking that carton, or the episode stops with the reason;
6. staged items are packed back as soon as one has a stable, groundable placement.

The episode ends when the sequence ends or an item finds neither a placement nor a plan.
Every op leaves a bin-state JSON (the belief) in ``states/``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from tamp.packing.ems import DEFAULT_K, candidates, stable_mask
from tamp.packing.spec import Item
from tamp.packing.state import BinState, Placement
from tamp.planning.mcts import DEFAULT_FALLBACK

from .episode_result import SUMMARY_KEYS, EpisodeResult, OpRecord

__all__ = ["SUMMARY_KEYS", "EpisodeConfig", "EpisodeResult", "OpRecord", "CellEpisode", "planned_execution"]


REFUSAL_REACH_M = 0.35  # the arm meets what stands this near a place: the wrist rides 0.26 m off the tool's axis


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one episode.

    Fields:
        k:                  EMS candidates per item.
        max_pick_tries:     policy picks grounded per item before SRP is asked.
        srp_tries:          SRP plans tried (different seeds) when ops of a plan do not ground.
        srp_max_nodes, t_uti: SRP's MCTS budget and target utilisation.
        srp_fallback:       MCTS's fallback rollouts (``MCTSConfig.fallback``; "" = off).
        srp_cpu_budget_s:   CPU seconds one SRP search may use before it gives up, so that the
                            planner keeps up with the robot.
        grounding_budget_s: planning budget of one op (``GroundingConfig.budget_s``).
        budget_retry_factor: an op that ran out of planning budget is grounded once more with
                            this many times the budget (1 = no retry).
        belt_yaw_deg, belt_offset_m: an arriving carton lies on the belt turned by up to this
                            yaw and shifted by up to this much from the nominal pick pose.
        carton_clearance_m: a carton of whole cells is really this much shorter in l and w
                            (cartons are not machined; the grid slot is the nominal size); a
                            carton with a real size (``Item.size``) has that size.
        margin_mm:          the belief's LBCP rule grows every CoG box by this much (on top of the
                            spec's own margin): a carton released a millimetre off, or whose CoG
                            lies within a millimetre of its support's edge, can tip in the world.
        estimate_pose:      grasp at the conveyor camera's pose estimate (False: at the nominal
                            belt pose, the control that shows the estimate matters).
        stability:          only LBCP-stable placements (False: every fitting placement, the
                            control that shows the world can collapse).
        simulate:           execute every op in the Drake arm simulation (else the arm follows
                            the grounded trajectory exactly).
        cameras:            render the conveyor and ceiling cameras (else the belief takes the
                            true size and the nominal belt pose, and is never corrected).
        record:             build the meshcat recording.
        seed:               seeds the belt poses, SRP, the cameras' noise and the cartons' loads.
        buffer_cells, shrink_cells: the belief's buffer space and shrunk window (the founding
                            paper's remedy against placement errors; ``BinSpec``), None = the preset's.
        search:             ``(M, R, T)``: the learned policy places each arriving carton with
                            ``RolloutSearch(policy, M, R, T)`` (``tamp.policy.search``); SRP keeps
                            the plain policy. None = the policy's own choice.
    """

    k: int = DEFAULT_K
    max_pick_tries: int = 4
    srp_tries: int = 3
    srp_max_nodes: int = 100
    srp_fallback: str = DEFAULT_FALLBACK
    srp_cpu_budget_s: float = 20.0
    t_uti: float = 0.8
    grounding_budget_s: float = 3.0
    budget_retry_factor: float = 2.0
    belt_yaw_deg: float = 10.0
    belt_offset_m: float = 0.02
    carton_clearance_m: float = 0.002
    margin_mm: float = 2.5
    estimate_pose: bool = True
    stability: bool = True
    simulate: bool = True
    cameras: bool = True
    record: bool = True
    seed: int = 0
    buffer_cells: int | None = None
    shrink_cells: int | None = None
    search: tuple[int, int, int] | None = None


def planned_execution(g, t0: float, dt: float = 0.02):
    """An ``Execution`` that is the grounded trajectory itself (no simulation): zero tracking error."""
    from .execution import Execution

    t, q, seg = g.sample(dt)
    return Execution(t=t0 + t, q=q, q_ref=q, segment=seg, max_tracking_rad=0.0, max_tip_error_m=0.0,
                     max_effort_ratio=0.0, duration_s=float(t[-1]))


class CellEpisode:
    """The cell with its models built once; ``run(items)`` plays one episode.

    Args: ``cell`` (``tamp.motion.cell.Cell``), ``policy`` (a ``Policy``), ``config``,
    ``meshcat`` (a served ``Meshcat`` to watch live, or None), ``states_dir`` (where the
    per-op state JSON goes; None = not written), ``progress`` (a tqdm-like bar or None).
    """

    def __init__(self, cell, policy, config: EpisodeConfig = EpisodeConfig(), *, meshcat=None,
                 states_dir: Path | None = None, progress=None):
        from tamp.motion.collision import CellCollisionChecker
        from tamp.motion.ground import GroundingConfig, ground

        from .execution import ArmExecutor
        from .world import PhysicalWorld

        self.cell, self.policy, self.config = cell, policy, config
        self.placer = policy  # decides where an arriving carton goes; SRP always uses ``policy``
        if config.search is not None:
            from tamp.policy.search import RolloutSearch

            self.placer = RolloutSearch(policy, *config.search, seed=config.seed)
        if config.margin_mm < 0 or not np.isfinite(config.margin_mm):
            raise ValueError(f"EpisodeConfig.margin_mm must be >= 0, got {config.margin_mm!r}")
        # the belief's LBCP rule keeps every CoG box this far inside its support (the world's margin)
        remedy = {k: getattr(config, k) for k in ("buffer_cells", "shrink_cells") if getattr(config, k) is not None}
        self.spec = replace(cell.spec, margin_cells=cell.spec.margin_cells + config.margin_mm / 1e3 / cell.spec.cell_m,
                            **remedy)
        self.grounding = GroundingConfig(budget_s=config.grounding_budget_s, seed=config.seed)
        self.ground_fn = ground
        self.collision = CellCollisionChecker(cell)        # the planner's (the belief's boxes)
        self.world_checker = CellCollisionChecker(cell)    # the world's (its true boxes)
        self.world = PhysicalWorld(cell)
        self.executor = ArmExecutor(cell) if config.simulate else None
        self.clock = 0.0  # robot time (s) when nothing is simulated
        self.cameras = None
        if config.cameras:
            from .cell_perception import CameraCheckConfig, CellCameras

            self.cameras = CellCameras(cell, CameraCheckConfig(carton_clearance_m=config.carton_clearance_m),
                                       seed=config.seed)
        self.recorder = None
        if config.record or meshcat is not None:
            from tamp.viz.episode_replay import EpisodeRecorder

            self.recorder = EpisodeRecorder(cell, meshcat)
        self.states_dir = Path(states_dir) if states_dir is not None else None
        if self.states_dir is not None:
            self.states_dir.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.rng = np.random.default_rng([config.seed, 5])
        self.q_robot = np.asarray(cell.q_home, float)
        self.state = BinState(self.spec)  # the belief: cells, LBCPs, staging
        self.slots: dict[int, Item] = {}
        self.believed: dict = {}          # item id -> X_WC (x along its l): where the camera last saw it
        self.on_belt = None               # BoxObstacle: the arriving carton as the conveyor camera sees it
        self.polygon_keys: dict[int, str] = {}
        self._unresolved_failures = 0
        self._unstable: list[int] = []    # re-registered cartons whose belief is no longer LBCP-stable
        self._refused: dict = {}          # (carton size, place) refused in collision -> the beliefs around it then

    # -- grounding -----------------------------------------------------------------------
    def _world(self, state: BinState, slots: dict, q_robot, believed=None):
        """The grounding ``World``: the belief's boxes, at their observed poses where seen, each
        the size the ceiling camera observes it at (a whole-cell carton is ``carton_clearance_m``
        shorter in l and w than its cells): a carton that settled a millimetre off its window's
        centre still lies inside its cells, and a neighbour's carry may pass beside it. The
        height is the cells' (a carton rests on its supports, whose heights are exact; a top's
        depth fit is millimetres off, most of all for a carton half hidden under others)."""
        from tamp.motion.collision import BoxObstacle
        from tamp.motion.ground import World
        from pydrake.math import RigidTransform, RotationMatrix

        from .suction import level

        observed = {} if self.on_belt is None else {"conveyor": self.on_belt}
        for i, X in (self.believed if believed is None else believed).items():
            rec = state.items.get(i)
            if rec is None:
                continue
            size = np.asarray(rec.dims_placed, float) * self.spec.cell_m  # along the bin's axes
            if rec.item.size is None:
                size -= [self.config.carton_clearance_m, self.config.carton_clearance_m, 0.0]
            turn = RotationMatrix.MakeZRotation(-np.pi / 2 if rec.placement.rotated else 0.0)
            X_WSeen = level(X) @ RigidTransform(turn)
            p = X_WSeen.translation().copy()
            p[2] = self.cell.box_pose_in_world(state, rec)[1].translation()[2]
            observed[f"bin:{i}"] = BoxObstacle(tuple(size), RigidTransform(X_WSeen.rotation(), p))
        return World(self.cell, state, staging=dict(slots), q_robot=q_robot, collision=self.collision,
                     observed=observed)

    def _ground(self, op, state, slots, q_robot, result: EpisodeResult, believed=None):
        g = self.ground_fn(op, self._world(state, slots, q_robot, believed), self.grounding)
        if not g.ok and g.reason == "budget_exceeded" and self.config.budget_retry_factor > 1:
            # running out of planning time says nothing about feasibility: one more try with more time
            self._count_failure(g, result)
            retry = replace(self.grounding, budget_s=self.grounding.budget_s * self.config.budget_retry_factor)
            g = self.ground_fn(op, self._world(state, slots, q_robot, believed), retry)
        result.grounded_ops += g.ok
        if g.ok:
            result.planning_time_s += g.plan_time_s
        else:
            self._count_failure(g, result)
        return g

    def _count_failure(self, g, result: EpisodeResult) -> None:
        result.planning_time_s += g.plan_time_s
        self._unresolved_failures += 1
        result.grounding_failures += 1
        result.failure_reasons[g.reason] = result.failure_reasons.get(g.reason, 0) + 1
        p = getattr(g.op, "placement", None)
        result.refusals.append({"op": type(g.op).__name__.lower(), "item": g.op.item.id, "reason": g.reason,
                                "placement": None if p is None else [p.x, p.y, p.z, p.rotated],
                                "detail": g.detail})

    def _mask(self, state, item: Item, cands) -> np.ndarray:
        if self.config.stability:
            return stable_mask(state, item, cands)
        return cands.fits.copy()  # the control: whatever fits, stable or not

    def _pick_and_ground(self, state, item: Item, source: str, result: EpisodeResult, repack_from=None):
        """The policy's best groundable placement of ``item`` in ``state``: ``(op, grounded)`` or None
        (mask exhausted). A ``Pack`` from ``source``; with ``repack_from`` (the belief that still
        holds the item, ``state`` being it without the item) a ``Repack``."""
        from tamp.planning.operations import Pack, Repack

        t = time.perf_counter()
        cands = candidates(state, item, self.config.k)
        mask = self._mask(state, item, cands)
        if self._refused and source != "bin":  # a place the arm could not reach stays so while around it nothing moved
            for a in np.nonzero(mask)[0]:
                place, around = self._refusal_key(state, item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]))
                if around in self._refused.get(place, ()):
                    mask[a] = False
        result.planning_time_s += time.perf_counter() - t
        for _ in range(self.config.max_pick_tries):
            if not mask.any():
                break
            t = time.perf_counter()
            a = int(self.placer.select(state, item, cands, mask))
            _, z = state.validate(item, cands.x[a:a + 1], cands.y[a:a + 1], cands.rotated[a:a + 1])
            result.planning_time_s += time.perf_counter() - t
            p = Placement(item.id, int(cands.x[a]), int(cands.y[a]), int(z[0]), bool(cands.rotated[a]))
            op = Pack(item, p, source) if repack_from is None else Repack(item, p)
            g = self._ground(op, state if repack_from is None else repack_from, self.slots, self.q_robot, result)
            if g.ok:
                self._decided(result)
                return op, g
            if g.reason == "in_collision" and source != "bin":
                place, around = self._refusal_key(state, item, p.x, p.y, p.rotated)
                self._refused.setdefault(place, set()).add(around)
            mask = mask.copy()
            mask[a] = False  # TAMP feedback: the symbolic layer decides again without it
        return None

    def _refusal_key(self, state: BinState, item: Item, x: int, y: int, rotated: bool) -> tuple:
        """``(place, around)``: a placement of a carton of ``item``'s size, and the belief's heights
        within ``REFUSAL_REACH_M`` of its window (where the arm reaches in to put it there)."""
        L, W, _ = self.spec.size_cells
        r = int(np.ceil(REFUSAL_REACH_M / self.spec.cell_m))
        wx, wy = item.footprint(rotated)
        around = state.heightmap[max(0, x - r):min(L, x + wx + r), max(0, y - r):min(W, y + wy + r)]
        return (item.dims, item.size, x, y, rotated), around.tobytes()

    def _decided(self, result: EpisodeResult) -> None:
        """A decision found groundable ops: the grounding failures met on the way are recovered."""
        result.recoveries += self._unresolved_failures > 0
        self._unresolved_failures = 0

    def _plan_rearrangement(self, state, item: Item, result: EpisodeResult, rng_key: int):
        """An SRP plan whose every op grounds: list of (op, grounded), or None."""
        from tamp.planning.mcts import MCTSConfig
        from tamp.planning.operations import Pack, Repack, Unpack, apply
        from tamp.planning.srp import SRPConfig, plan_detailed

        mcts = MCTSConfig(max_nodes=self.config.srp_max_nodes, t_uti=self.config.t_uti, k=self.config.k,
                          cpu_budget_s=self.config.srp_cpu_budget_s, fallback=self.config.srp_fallback)
        fixed: set[int] = set()  # cartons a plan had to move and the robot could not: SRP leaves them be
        for attempt in range(self.config.srp_tries):
            result.srp_calls += 1
            srp_config = SRPConfig(mcts=replace(mcts, fixed=frozenset(fixed)))
            res = plan_detailed(state, item, self.policy, srp_config,
                                np.random.default_rng([self.config.seed, rng_key, attempt]))
            result.planning_time_s += res.time_s
            if res.plan is None:
                result.srp_failures += 1
                return None
            sim, slots, q, believed = state.copy(), dict(self.slots), self.q_robot, dict(self.believed)
            sim.staging = [slots[s] for s in sorted(slots)]
            grounded = []
            for op in res.plan:
                if isinstance(op, Unpack):
                    op = replace(op, slot=min(set(range(self.spec.staging_capacity)) - set(slots)))
                g = self._ground(op, sim, slots, q, result, believed)
                if not g.ok:
                    if isinstance(op, (Unpack, Repack)):
                        fixed.add(op.item.id)
                    break
                grounded.append((op, g))
                apply(sim, op)
                believed.pop(op.item.id, None)  # a moved carton is where the plan puts it
                if isinstance(op, Unpack):
                    slots[op.slot] = op.item
                elif isinstance(op, Pack) and op.source == "staging":
                    slots = {s: it for s, it in slots.items() if it.id != op.item.id}
                q = g.q_end
            else:
                self._decided(result)
                return grounded
        return None

    # -- the world -----------------------------------------------------------------------
    def _arrive(self, true_item: Item, result: EpisodeResult) -> Item:
        """The carton appears on the belt at a random pose; returns the item as perceived."""
        from pydrake.math import RigidTransform, RotationMatrix

        from tamp.motion.collision import BoxObstacle

        from .measure import pose_error
        from .world import Carton

        c, cfg = self.spec.cell_m, self.config
        size = np.array([float(e) for e in true_item.extent]) * c
        if true_item.size is None:  # a whole-cell carton: its cells are the nominal size
            size -= [cfg.carton_clearance_m, cfg.carton_clearance_m, 0.0]
        density, u = self.carton_load(true_item.id)
        mass = true_item.mass_kg if true_item.mass_kg is not None else density * float(np.prod(size))
        cog = np.array([*(u * self.spec.delta_cog * size[:2]), 0.0])
        X_WC = self._belt_pose(size)
        self.world.add(Carton(true_item.id, size, mass, cog), X_WC)
        result.true_volume_m3[true_item.id] = float(np.prod(size))
        nominal = self.cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, size[2] / 2])
        if self.cameras is not None:
            item, X_est, record = self.cameras.perceive_carton(true_item.id, size, X_WC)
        else:
            item, X_est, record = true_item, nominal, {"item": true_item.id, "perceived_dims": list(true_item.dims),
                                                       "exact": True}
        if not cfg.estimate_pose:  # the control: grasp where the carton should lie, not where it does
            turn = 0.0 if tuple(item.dims[:2]) == tuple(true_item.dims[:2]) else np.pi / 2
            X_est = nominal @ RigidTransform(RotationMatrix.MakeZRotation(turn))
        if true_item.size is not None:
            # a real-sized carton keeps its declared size and mass (the items file; the camera's
            # size rounded to cells could be a cell short of it), its longer side along the seen l
            l, w, h = true_item.size
            item = Item.of_size(true_item.id, (max(l, w), min(l, w), h), true_item.mass_kg, self.spec.gap_cells())
        believed = np.array([float(e) for e in item.extent]) * c
        # the carton rests on the belt: its believed box stands on the belt plane (a centre at half
        # another height would sink the carried box into the belt or lift the cup off its top)
        p = X_est.translation().copy()
        p[2] = self.cell.X_WConveyorPick.translation()[2] + believed[2] / 2
        X_est = RigidTransform(X_est.rotation(), p)
        self.on_belt = BoxObstacle(tuple(believed), X_est)
        err_mm, err_deg = pose_error(believed, X_est, size, X_WC)
        result.perception.append({**record, "pose_error_mm": round(err_mm, 3), "pose_error_deg": round(err_deg, 3)})
        if self.recorder is not None:
            self.recorder.add_box(true_item.id, size, self._now(), X_WC)
        return item

    def _belt_pose(self, size) -> object:
        """A random pose of a carton of ``size`` on the belt (yaw and offset within the config's
        spread), pushed along the belt clear of the conveyor's fixtures (its end stop)."""
        from pydrake.math import RigidTransform, RotationMatrix

        cfg = self.config
        yaw = np.radians(self.rng.uniform(-cfg.belt_yaw_deg, cfg.belt_yaw_deg))
        offset = self.rng.uniform(-cfg.belt_offset_m, cfg.belt_offset_m, 2)
        X_WP = self.cell.X_WConveyorPick
        belt_z = X_WP.translation()[2]
        above = [a for a in self.cell.fixture_aabbs if a[1][2] > belt_z + 1e-3 and a[0][2] < belt_z + size[2]]
        corners = np.array([[sx, sy] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5)]) * size[:2]
        for _ in range(200):
            X = X_WP @ RigidTransform(RotationMatrix.MakeZRotation(yaw), [*offset, size[2] / 2])
            xy = np.array([X @ np.array([cx, cy, 0.0]) for cx, cy in corners])[:, :2]
            lo, hi = xy.min(axis=0) - 0.002, xy.max(axis=0) + 0.002
            if not any(np.all(lo < a[1][:2]) and np.all(a[0][:2] < hi) for a in above):
                return X
            offset[1] += 0.002  # along the belt, away from its end
        raise ValueError(f"a carton of size {np.round(size, 3).tolist()} m does not fit on the belt clear of its fixtures")

    def carton_load(self, item_id: int) -> tuple[float, np.ndarray]:
        """``(density kg/m^3, CoG offset as fractions (2,) of delta_cog * (l, w))`` of a carton,
        drawn once per carton (seeded by the episode seed and the item id); hidden from the planner."""
        from .execution import CARTON_DENSITY_RANGE_KG_M3

        rng = np.random.default_rng([self.config.seed, item_id, 11])
        return float(rng.uniform(*CARTON_DENSITY_RANGE_KG_M3)), rng.uniform(-1.0, 1.0, 2)

    def _now(self) -> float:
        return self.executor.time if self.executor is not None else self.clock

    def _planned_box(self, state: BinState, op, item: Item):
        """``(size (3,), X_W)`` where ``op`` means to leave the carton (box axes as the bin's / slot's)."""
        from pydrake.math import RigidTransform

        from tamp.planning.operations import Unpack

        c = self.spec.cell_m
        if isinstance(op, Unpack):
            size = np.asarray(item.dims, float) * c
            return size, self.cell.X_WStagingSlots[op.slot] @ RigidTransform([0.0, 0.0, size[2] / 2])
        return self.cell.box_pose_in_world(state, state.items[item.id])

    def _execute(self, op, g, result: EpisodeResult, plan_time_s: float) -> None:
        from tamp.planning.operations import Pack, Unpack

        from .measure import pose_error
        from .suction import executed_collisions, grasp_offset, release_pose, world_scene

        item, t0 = op.item, self._now()
        carton = self.world.carton(item.id)
        if self.executor is not None:
            ex = self.executor.execute(g, carton.size_m, density=carton.mass_kg / float(np.prod(carton.size_m)))
        else:
            ex = planned_execution(g, t0)
            self.clock = float(ex.t[-1])
        names = [s.name for s in g.segments]
        carry = names.index("carry")
        q_seg = {name: ex.q[ex.segment == k] for k, name in enumerate(names)}
        # the cup seals where the carton really is; it rides the executed tool to the release
        X_TipC = grasp_offset(self.cell.fk_tip(q_seg["carry"][0]), self.world.pose(item.id), carton.size_m[2])
        boxes_before = self.world.boxes()
        picked = self.world.pick(item.id)
        boxes_carry = self.world.boxes()
        carried_X = [self.cell.fk_tip(q) @ X_TipC for q in q_seg["carry"]]
        tilt = max(float(np.degrees(np.arccos(np.clip(X.rotation().matrix()[2, 2], -1.0, 1.0)))) for X in carried_X)
        X_release = release_pose(self.cell.fk_tip(q_seg["carry"][-1]), X_TipC, self.world.config.release_height_m)
        settled = self.world.release(item.id, X_release)
        drop_mm = 1e3 * float(X_release.translation()[2] - self.world.pose(item.id).translation()[2])
        boxes_after = self.world.boxes()
        scenes = {name: world_scene(boxes_before, touched=item.id) for name in names}
        scenes["carry"] = world_scene(boxes_carry, carried=(tuple(carton.size_m), X_TipC))
        if "retreat" in scenes:
            scenes["retreat"] = world_scene(boxes_after, touched=item.id)
        collisions = executed_collisions(self.world_checker, q_seg, scenes)
        # the belief: the plan's effect, then what the ceiling camera sees
        self._apply(self.state, op)
        self.believed.pop(item.id, None)
        if isinstance(op, Pack) and op.source == "conveyor":
            self.on_belt = None
        if isinstance(op, Unpack):
            self.slots[op.slot] = item
        elif isinstance(op, Pack) and op.source == "staging":
            self.slots = {s: it for s, it in self.slots.items() if it.id != item.id}
        planned_size, X_planned = self._planned_box(self.state, op, item)
        err_mm, err_deg = pose_error(planned_size, X_planned, carton.size_m, self.world.pose(item.id))
        new_collapses = sorted(self.world.collapsed() - result.collapsed)
        result.collapsed |= set(new_collapses)
        heightmap, corrections = self._observe(result)
        if self.recorder is not None:
            self._record(item.id, ex, carry, carried_X, result)
        self.q_robot = g.q_end
        settle = {"wall_s": round(picked.wall_s + settled.wall_s, 3), "sim_s": round(picked.sim_s + settled.sim_s, 3),
                  "at_rest": bool(settled.at_rest)}
        rec = OpRecord(len(result.ops), type(op).__name__.lower(), item.id, t0, self._now(), plan_time_s,
                       float(self.state.utilization), ex.max_tracking_rad, ex.max_tip_error_m, ex.max_effort_ratio,
                       tilt, g.check_spacing_mm, collisions, new_collapses, err_mm, err_deg, drop_mm, settle, heightmap,
                       corrections)
        result.ops.append(rec)
        if self.states_dir is not None:
            (self.states_dir / f"{rec.index:03d}_{rec.kind}_{item.id}.json").write_text(self.state.to_json())

    def _apply(self, state: BinState, op) -> None:
        from tamp.planning.operations import Pack, apply

        if self.config.stability or not isinstance(op, Pack):
            apply(state, op)
            return
        if op.source == "staging":
            state.unstage(op.item.id)
        p = op.placement
        state.place(op.item, p.x, p.y, p.rotated, check=False)  # the control: unstable allowed

    def _observe(self, result: EpisodeResult) -> tuple[dict, list]:
        """The ceiling camera's view of the world corrects the belief: ``(heightmap record,
        re-registrations)``; re-registered cartons the belief no longer holds stable are queued
        for repair."""
        if self.cameras is None:
            return {}, []
        from tamp.perception.state_estimation import symbolic_poses

        believed = {i: self.cell.X_WBin @ X for i, X in symbolic_poses(self.state).items()}
        believed.update({i: X for i, X in self.believed.items() if i in believed})
        observations, check = self.cameras.observe_bin(self.world.boxes(), self.state, believed)
        fixed = self.cameras.corrections(self.state, observations, believed)
        self.state = result.state = fixed.state
        self.believed = dict(fixed.poses)
        if self.config.stability:
            self._unstable += [i for i in fixed.unstable if i not in self._unstable]
        return check.to_dict(), fixed.records

    def _record(self, item_id: int, ex, carry: int, carried_X, result: EpisodeResult) -> None:
        sel = ex.segment == carry
        ts = ex.t[sel]
        if self.polygon_keys.get(item_id):
            self.recorder.hide_polygon(self.polygon_keys.pop(item_id), ts[0])
        self.recorder.move_box(item_id, [ts[0] - 1e-3], [carried_X[0]])
        self.recorder.move_box(item_id, ts, carried_X)
        t_end = ts[-1] + 1e-3
        for i, X in self.world.poses().items():  # every carton where the world has it now
            self.recorder.move_box(i, [t_end], [X])
        if item_id in self.state.items:
            key = f"{item_id}_{len(result.ops)}"
            self.recorder.show_polygon(key, self._polygon_world(self.state, item_id), ts[-1])
            self.polygon_keys[item_id] = key
        self.recorder.arm(ex.t, ex.q)

    def _polygon_world(self, state: BinState, item_id: int) -> np.ndarray:
        """(K, 3) world vertices of an item's LBCP on its top face (2 mm above it, to be seen)."""
        rec = state.items[item_id]
        c = self.spec.cell_m
        pts = np.asarray(rec.lbcp, float) * c
        z = rec.top * c + 0.002
        X = self.cell.X_WBin
        return np.array([X @ np.array([p[0], p[1], z]) for p in pts])

    # -- the loop ------------------------------------------------------------------------
    def warm_up(self) -> float:
        """Compile the symbolic kernels (numba), load the policy's first batch and allocate the
        collision checker's contexts on a scratch bin, so that one-off start-up cost is not
        charged to the episode's planning time. Returns the seconds it took."""
        from tamp.motion.ground import ground
        from tamp.planning.operations import Pack

        t = time.perf_counter()
        scratch = BinState(self.spec)
        smallest = min(self.spec.types(), key=lambda d: d[0] * d[1] * d[2])
        first = None
        for n in range(2):  # the second lands on the first: supported-polygon paths too
            item = Item(n, smallest)
            cands = candidates(scratch, item, self.config.k)
            mask = stable_mask(scratch, item, cands)
            a = int(self.policy.select(scratch, item, cands, mask))
            self.policy.value(scratch, item)
            _, z = scratch.validate(item, cands.x[a:a + 1], cands.y[a:a + 1], cands.rotated[a:a + 1])
            if first is None:
                first = Pack(item, Placement(item.id, int(cands.x[a]), int(cands.y[a]), int(z[0]),
                                             bool(cands.rotated[a])))
            scratch.place(item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]))
        scratch.remove(1)
        ground(first, self._world(BinState(self.spec), {}, self.q_robot, {}), self.grounding)
        return time.perf_counter() - t

    def run(self, items: list[Item]) -> EpisodeResult:
        warm_up_s = self.warm_up()
        t_wall = time.perf_counter()
        result = EpisodeResult(self.spec.name, self.state)
        result.warm_up_s = warm_up_s
        for n, true_item in enumerate(items):
            result.items_arrived += 1
            item = self._arrive(true_item, result)
            if not self._place_arrival(item, result, n):
                result.stop_reason = f"item {item.id} (arrival {n}): no stable placement and no groundable SRP plan"
                break
            if not self._repair(result):
                break
            self._pack_back(result)
            if self.progress is not None:
                self.progress.update(1)
                self.progress.set_postfix(packed=len(self.state.items), U=f"{self.state.utilization:.3f}")
        result.unrecovered = int(self._unresolved_failures > 0)
        result.wall_s = time.perf_counter() - t_wall
        if self.recorder is not None:
            result.html = self.recorder.finish()
        return result

    def _place_arrival(self, item: Item, result: EpisodeResult, n: int) -> bool:
        """Pack the carton on the belt, or rearrange with SRP to make room; False if neither works.
        A plan whose next op no longer applies to the belief (the camera corrected it under the
        plan) is dropped and the decision made again."""
        for attempt in range(2):
            t_decide = result.planning_time_s
            picked = self._pick_and_ground(self.state, item, "conveyor", result)
            if picked is not None:
                self._execute(*picked, result, result.planning_time_s - t_decide)
                return True
            plan = self._plan_rearrangement(self.state, item, result, 2 * n + attempt)
            if plan is None:
                return False
            share = (result.planning_time_s - t_decide) / len(plan)  # the failed picks' time goes to the plan
            for op, g in plan:
                if not self._applies(op):
                    break
                self._execute(op, g, result, share)
            else:
                return True
            if self.on_belt is None:
                return True
        return False

    def _applies(self, op) -> bool:
        """``op`` can still be applied to the belief as it is now."""
        try:
            self._apply(self.state.copy(), op)
        except ValueError:
            return False
        return True

    def _repair(self, result: EpisodeResult) -> bool:
        """Cartons the cameras re-registered where the belief is no longer LBCP-stable are repacked
        (the policy picks a stable place for each); False (with the stop reason) if one cannot be."""
        while self._unstable:
            item_id = self._unstable.pop(0)
            state = self.state
            if item_id not in state.items:
                continue
            if not state.is_unpackable(item_id):
                result.stop_reason = (f"carton {item_id} settled where the belief is not LBCP-stable and "
                                      f"cartons rest on it: it cannot be repacked")
                return False
            without = state.copy()
            without.remove(item_id)
            t = result.planning_time_s
            picked = self._pick_and_ground(without, state.items[item_id].item, "bin", result, repack_from=state)
            if picked is None:
                result.stop_reason = f"carton {item_id} settled where the belief is not LBCP-stable; no repack grounds"
                return False
            self._execute(*picked, result, result.planning_time_s - t)
        return True

    def _pack_back(self, result: EpisodeResult) -> None:
        """Pack staged items back while one has a stable, groundable placement."""
        progress = True
        while self.slots and progress:
            progress = False
            for slot, item in sorted(self.slots.items()):
                t = result.planning_time_s
                picked = self._pick_and_ground(self.state, item, "staging", result)
                if picked is not None:
                    self._execute(*picked, result, result.planning_time_s - t)
                    progress = True
                    break
