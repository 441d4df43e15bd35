"""The closed loop of the pick-and-place cell over a stream of cartons.

Per arriving carton:

1. the conveyor camera estimates its size (``CellCameras.perceive_carton``); the symbolic
   layer plans with the perceived item;
2. the policy picks among the LBCP-stable EMS candidates; every pick is grounded by
   ``tamp.motion.ground`` and the timed trajectory re-checked for collisions every 10 ms; a
   candidate whose op cannot be grounded is masked and the policy picks again (a grounding
   failure; the decision is *recovered* when a later pick grounds). An op that only ran out
   of planning budget is first grounded once more with twice the budget;
3. with no stable (or no groundable) candidate, SRP plans a rearrangement; the whole plan is
   grounded op by op on the intermediate states before anything moves, and a plan with an
   op that cannot be grounded is dropped and SRP asked again (another seed);
4. each grounded op runs in the Drake arm simulation (``ArmExecutor``: computed-torque
   tracking of the timed trajectory, the box as a payload on the suction tool between grasp
   and release); the executed configurations are collision-checked against the op's scenes
   (carried box attached, zero padding); the op is applied to the symbolic state, the
   released boxes settle in the physics judge, and the ceiling camera's heightmap is checked
   against the symbolic state;
5. staged items are packed back as soon as one has a stable, groundable placement.

The episode ends when the sequence ends or an item finds neither a placement nor a plan.
Every op leaves a bin-state JSON in ``states/``; ``EpisodeResult.summary()`` is the
``summary.json`` of the run folder.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from tamp.packing.ems import DEFAULT_K, candidates, stable_mask
from tamp.packing.spec import Item
from tamp.packing.state import BinState, Placement

SUMMARY_KEYS = ("preset", "items_arrived", "items_packed", "utilization", "ops", "robot_time_s",
                "planning_time_s", "grounding_failures", "recoveries", "collisions", "collapses")


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one episode.

    Fields:
        k:                  EMS candidates per item.
        max_pick_tries:     policy picks grounded per item before SRP is asked.
        srp_tries:          SRP plans tried (different seeds) when ops of a plan do not ground.
        srp_max_nodes, t_uti: SRP's MCTS budget and target utilisation.
        srp_cpu_budget_s:   CPU seconds one SRP search may use before it gives up, so that the
                            planner keeps up with the robot (a failing search with the learned
                            critic otherwise ran 166 s on the default episode).
        grounding_budget_s: planning budget of one op (``GroundingConfig.budget_s``).
        budget_retry_factor: an op that ran out of planning budget is grounded once more with
                            this many times the budget (1 = no retry).
        dense_check_dt:     a grounded trajectory is re-checked for collisions every this many
                            seconds (zero padding, carried box attached) before it is accepted.
        simulate:           execute every op in the Drake arm simulation (else robot time is
                            the grounded trajectories' duration; no tracking figures).
        judge:              run the physics judge after every op.
        cameras:            render the conveyor and ceiling cameras (else the true size is used).
        record:             build the meshcat recording.
        seed:               seeds SRP, the cameras' noise and the judge's loads.
        search:             ``(M, R, T)``: the learned policy places each arriving carton with
                            ``RolloutSearch(policy, M, R, T)`` (``tamp.policy.search``); SRP keeps
                            the plain policy. None = the policy's own choice.
    """

    k: int = DEFAULT_K
    max_pick_tries: int = 4
    srp_tries: int = 3
    srp_max_nodes: int = 100
    srp_cpu_budget_s: float = 20.0
    t_uti: float = 0.8
    grounding_budget_s: float = 2.0
    budget_retry_factor: float = 2.0
    dense_check_dt: float = 0.01
    simulate: bool = True
    judge: bool = True
    cameras: bool = True
    record: bool = True
    seed: int = 0
    search: tuple[int, int, int] | None = None


@dataclass
class OpRecord:
    """One executed op: kind, item, robot time window [t0, t1] s, its planning seconds, the
    utilisation after it, tracking error, collision and judge verdicts."""

    index: int
    kind: str
    item: int
    t0: float
    t1: float
    plan_time_s: float
    utilization: float
    tracking_rad: float
    tip_error_m: float
    effort_ratio: float
    collision: bool
    collapsed: bool
    heightmap: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"index": self.index, "kind": self.kind, "item": self.item, "t0": round(self.t0, 3),
                "t1": round(self.t1, 3), "plan_time_s": round(self.plan_time_s, 4),
                "utilization": round(self.utilization, 4), "tracking_rad": round(self.tracking_rad, 5),
                "tip_error_mm": round(1e3 * self.tip_error_m, 3), "effort_ratio": round(self.effort_ratio, 3),
                "collision": self.collision, "collapsed": self.collapsed, "heightmap": self.heightmap}


@dataclass
class EpisodeResult:
    """The episode's outcome; ``summary()`` gives exactly ``SUMMARY_KEYS``."""

    preset: str
    state: BinState
    items_arrived: int = 0
    ops: list = field(default_factory=list)
    planning_time_s: float = 0.0
    grounded_ops: int = 0        # successful groundings (an SRP plan dropped later included)
    grounding_failures: int = 0
    recoveries: int = 0          # decisions that met grounding failures and still found groundable ops
    unrecovered: int = 0         # 1 when the episode ended on a decision whose ops did not ground
    failure_reasons: dict = field(default_factory=dict)
    srp_calls: int = 0
    srp_failures: int = 0
    perception: list = field(default_factory=list)
    true_volume: dict = field(default_factory=dict)   # item id -> true carton volume (cells^3)
    stop_reason: str = "sequence ended"
    wall_s: float = 0.0
    warm_up_s: float = 0.0
    html: str | None = None

    @property
    def robot_time_s(self) -> float:
        return float(sum(r.t1 - r.t0 for r in self.ops))

    def summary(self) -> dict:
        counts = {"pack": 0, "unpack": 0, "repack": 0}
        for r in self.ops:
            counts[r.kind] += 1
        return {"preset": self.preset, "items_arrived": self.items_arrived, "items_packed": len(self.state.items),
                "utilization": round(float(self.state.utilization), 4), "ops": counts,
                "robot_time_s": round(self.robot_time_s, 3), "planning_time_s": round(self.planning_time_s, 3),
                "grounding_failures": self.grounding_failures, "recoveries": self.recoveries,
                "collisions": sum(r.collision for r in self.ops), "collapses": sum(r.collapsed for r in self.ops)}

    def details(self) -> dict:
        """Everything else worth keeping (written beside the summary)."""
        ops = [r.to_dict() for r in self.ops]
        return {"stop_reason": self.stop_reason, "wall_s": round(self.wall_s, 2), "warm_up_s": round(self.warm_up_s, 2),
                "grounded_ops": self.grounded_ops,
                "unrecovered_decisions": self.unrecovered, "srp_calls": self.srp_calls,
                "srp_failures": self.srp_failures, "failure_reasons": self.failure_reasons,
                "max_tracking_rad": max((r.tracking_rad for r in self.ops), default=0.0),
                "max_tip_error_mm": 1e3 * max((r.tip_error_m for r in self.ops), default=0.0),
                "max_effort_ratio": max((r.effort_ratio for r in self.ops), default=0.0),
                "perception_exact": sum(p["exact"] for p in self.perception),
                "utilization_true_volume": round(sum(self.true_volume.get(i, rec.item.volume) for i, rec in
                                                     self.state.items.items()) / self.state.spec.volume, 4),
                "heightmap_inconsistent_ops": sum(not r.heightmap.get("consistent", True) for r in self.ops),
                "ops": ops, "perception": self.perception}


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

        self.cell, self.policy, self.config = cell, policy, config
        self.placer = policy  # decides where an arriving carton goes; SRP always uses ``policy``
        if config.search is not None:
            from tamp.policy.search import RolloutSearch

            self.placer = RolloutSearch(policy, *config.search, seed=config.seed)
        self.spec = cell.spec
        self.grounding = GroundingConfig(budget_s=config.grounding_budget_s, seed=config.seed)
        self.ground_fn = ground
        self.collision = CellCollisionChecker(cell)
        self.executor = ArmExecutor(cell) if config.simulate else None
        self.clock = 0.0  # robot time (s) when nothing is simulated
        self.cameras = None
        if config.cameras:
            from .cell_perception import CellCameras

            self.cameras = CellCameras(self.spec, seed=config.seed)
        self.recorder = None
        if config.record or meshcat is not None:
            from tamp.viz.episode_replay import EpisodeRecorder

            self.recorder = EpisodeRecorder(cell, meshcat)
        self.states_dir = Path(states_dir) if states_dir is not None else None
        if self.states_dir is not None:
            self.states_dir.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.q_robot = np.asarray(cell.q_home, float)
        self.slots: dict[int, Item] = {}
        self.box_poses: dict[int, object] = {}     # item id -> X_W of the box geometry (own l, w, h)
        self.polygon_keys: dict[int, str] = {}
        self._carton_loads: dict[int, tuple] = {}
        self._unresolved_failures = 0

    # -- grounding -----------------------------------------------------------------------
    def _world(self, state: BinState, slots: dict, q_robot):
        from tamp.motion.ground import World

        return World(self.cell, state, staging=dict(slots), q_robot=q_robot, collision=self.collision)

    def _ground(self, op, state, slots, q_robot, result: EpisodeResult):
        g = self.ground_fn(op, self._world(state, slots, q_robot), self.grounding)
        if not g.ok and g.reason == "budget_exceeded" and self.config.budget_retry_factor > 1:
            # running out of planning time says nothing about feasibility: one more try with more time
            self._count_failure(g, result)
            retry = replace(self.grounding, budget_s=self.grounding.budget_s * self.config.budget_retry_factor)
            g = self.ground_fn(op, self._world(state, slots, q_robot), retry)
        if g.ok:
            t = time.perf_counter()
            # grounding checks its timed segments at GroundingConfig.check_step_m; a spline that
            # bulges between those checks near a neighbour must not reach the robot
            collides = self._collides(g, planned_execution(g, 0.0, self.config.dense_check_dt))
            g.plan_time_s += time.perf_counter() - t
            if collides:
                g = replace(g, ok=False, reason="in_collision_dense", detail="dense re-check of the timed trajectory")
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

    def _pick_and_ground(self, state, item: Item, source: str, result: EpisodeResult):
        """The policy's best groundable pack of ``item``: ``(op, grounded)`` or None (mask exhausted)."""
        from tamp.planning.operations import Pack

        t = time.perf_counter()
        cands = candidates(state, item, self.config.k)
        mask = stable_mask(state, item, cands)
        result.planning_time_s += time.perf_counter() - t
        for _ in range(self.config.max_pick_tries):
            if not mask.any():
                break
            t = time.perf_counter()
            a = int(self.placer.select(state, item, cands, mask))
            _, z = state.validate(item, cands.x[a:a + 1], cands.y[a:a + 1], cands.rotated[a:a + 1])
            result.planning_time_s += time.perf_counter() - t
            op = Pack(item, Placement(item.id, int(cands.x[a]), int(cands.y[a]), int(z[0]), bool(cands.rotated[a])),
                      source)
            g = self._ground(op, state, self.slots, self.q_robot, result)
            if g.ok:
                self._decided(result)
                return op, g
            mask = mask.copy()
            mask[a] = False  # TAMP feedback: the symbolic layer decides again without it
        return None

    def _decided(self, result: EpisodeResult) -> None:
        """A decision found groundable ops: the grounding failures met on the way are recovered."""
        result.recoveries += self._unresolved_failures > 0
        self._unresolved_failures = 0

    def _plan_rearrangement(self, state, item: Item, result: EpisodeResult, rng_key: int):
        """An SRP plan whose every op grounds: list of (op, grounded), or None."""
        from tamp.planning.mcts import MCTSConfig
        from tamp.planning.operations import Pack, Unpack, apply
        from tamp.planning.srp import SRPConfig, plan_detailed

        srp_config = SRPConfig(mcts=MCTSConfig(max_nodes=self.config.srp_max_nodes, t_uti=self.config.t_uti,
                                               k=self.config.k, cpu_budget_s=self.config.srp_cpu_budget_s))
        for attempt in range(self.config.srp_tries):
            result.srp_calls += 1
            res = plan_detailed(state, item, self.policy, srp_config,
                                np.random.default_rng([self.config.seed, rng_key, attempt]))
            result.planning_time_s += res.time_s
            if res.plan is None:
                result.srp_failures += 1
                return None
            sim, slots, q = state.copy(), dict(self.slots), self.q_robot
            sim.staging = [slots[s] for s in sorted(slots)]
            grounded = []
            for op in res.plan:
                if isinstance(op, Unpack):
                    op = replace(op, slot=min(set(range(self.spec.staging_capacity)) - set(slots)))
                g = self._ground(op, sim, slots, q, result)
                if not g.ok:
                    break
                grounded.append((op, g))
                apply(sim, op)
                if isinstance(op, Unpack):
                    slots[op.slot] = op.item
                elif isinstance(op, Pack) and op.source == "staging":
                    slots = {s: it for s, it in slots.items() if it.id != op.item.id}
                q = g.q_end
            else:
                self._decided(result)
                return grounded
        return None

    # -- execution -----------------------------------------------------------------------
    def _box_geometry_pose(self, state: BinState, op, item: Item):
        """World pose of the box geometry (sized by the item's own l, w, h) where ``op`` leaves it."""
        from pydrake.math import RigidTransform, RotationMatrix

        from tamp.planning.operations import Unpack

        c = self.spec.cell_m
        if isinstance(op, Unpack):
            return self.cell.X_WStagingSlots[op.slot] @ RigidTransform([0.0, 0.0, item.dims[2] * c / 2])
        rec = state.items[item.id]
        _, X = self.cell.box_pose_in_world(state, rec)
        yaw = RotationMatrix.MakeZRotation(np.pi / 2) if rec.placement.rotated else RotationMatrix()
        return RigidTransform(X.rotation() @ yaw, X.translation())

    def _execute(self, op, g, state: BinState, result: EpisodeResult, plan_time_s: float) -> None:
        from pydrake.math import RigidTransform

        from tamp.planning.operations import Pack, Unpack, apply

        item = op.item
        c = self.spec.cell_m
        t0 = self.executor.time if self.executor is not None else self.clock
        if isinstance(op, Pack) and op.source == "conveyor":
            X_conv = self.cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, item.dims[2] * c / 2])
            self.box_poses[item.id] = X_conv
            if self.recorder is not None:
                self.recorder.add_box(item.id, np.asarray(item.dims) * c, t0, X_conv)
        size_m = np.asarray(item.dims, float) * c
        if self.executor is not None:
            ex = self.executor.execute(g, size_m, density=self.carton_load(item.id)[0])
        else:
            ex = planned_execution(g, t0)
            self.clock = float(ex.t[-1])
        collided = self._collides(g, ex)
        # the carried box follows the tool: geometry pose = tip pose * X_TipBox * (pick frame -> geometry)
        carry_k = next(k for k, s in enumerate(g.segments) if s.name == "carry")
        seg = g.segments[carry_k]
        X_TipBox = seg.scene.carried[1]
        X_WPickFrame = self.cell.fk_tip(ex.q_ref[ex.segment == carry_k][0]) @ X_TipBox
        X_PickFrameGeom = X_WPickFrame.inverse() @ self.box_poses[item.id]
        if self.polygon_keys.get(item.id) and self.recorder is not None:
            self.recorder.hide_polygon(self.polygon_keys.pop(item.id), ex.t[ex.segment == carry_k][0])
        apply(state, op)
        if isinstance(op, Unpack):
            self.slots[op.slot] = item
        elif isinstance(op, Pack) and op.source == "staging":
            self.slots = {s: it for s, it in self.slots.items() if it.id != item.id}
        X_final = self._box_geometry_pose(state, op, item)
        self.box_poses[item.id] = X_final
        if self.recorder is not None:
            sel = ex.segment == carry_k
            ts = ex.t[sel]
            Xs = [self.cell.fk_tip(q) @ X_TipBox @ X_PickFrameGeom for q in ex.q[sel]]
            self.recorder.move_box(item.id, [ts[0] - 1e-3], [Xs[0]])
            self.recorder.move_box(item.id, ts, Xs)
            self.recorder.move_box(item.id, [ts[-1] + 1e-3], [X_final])
            if item.id in state.items:
                key = f"{item.id}_{len(result.ops)}"
                self.recorder.show_polygon(key, self._polygon_world(state, item.id), ts[-1])
                self.polygon_keys[item.id] = key
            self.recorder.arm(ex.t, ex.q)
        self.q_robot = g.q_end
        collapsed = False
        if self.config.judge:
            from .physics import judge

            collapsed = judge(state, self._loads(state)).collapsed
        heightmap = self.cameras.check_heightmap(state).to_dict() if self.cameras is not None else {}
        t1 = self.executor.time if self.executor is not None else self.clock
        rec = OpRecord(len(result.ops), type(op).__name__.lower(), item.id, t0, t1, plan_time_s,
                       float(state.utilization), ex.max_tracking_rad, ex.max_tip_error_m, ex.max_effort_ratio,
                       collided, collapsed, heightmap)
        result.ops.append(rec)
        if self.states_dir is not None:
            (self.states_dir / f"{rec.index:03d}_{rec.kind}_{item.id}.json").write_text(state.to_json())

    def carton_load(self, item_id: int) -> tuple[float, np.ndarray]:
        """``(density kg/m^3, CoG offset as fractions (2,) of delta_cog * (l, w))`` of a carton,
        drawn once per carton (seeded by the episode seed and the item id)."""
        from .execution import CARTON_DENSITY_RANGE_KG_M3

        if item_id not in self._carton_loads:
            rng = np.random.default_rng([self.config.seed, item_id, 11])
            self._carton_loads[item_id] = (float(rng.uniform(*CARTON_DENSITY_RANGE_KG_M3)), rng.uniform(-1.0, 1.0, 2))
        return self._carton_loads[item_id]

    def _loads(self, state: BinState):
        """The judge's ``BoxLoads`` for ``state``: each carton keeps its own mass and CoG offset."""
        from .physics_model import BoxLoads, box_layout

        layout = box_layout(state)
        mass, cog = np.zeros(layout.n), np.zeros((layout.n, 3))
        for row, item_id in enumerate(layout.ids):
            density, u = self.carton_load(int(item_id))
            if state.items[int(item_id)].placement.rotated:
                u = np.array([-u[1], u[0]])  # the carton's own l axis lies along the bin's y
            mass[row] = density * float(np.prod(layout.size[row]))
            cog[row, :2] = u * self.spec.delta_cog * layout.size[row, :2]
        return BoxLoads(mass, cog)

    def _polygon_world(self, state: BinState, item_id: int) -> np.ndarray:
        """(K, 3) world vertices of an item's LBCP on its top face (2 mm above it, to be seen)."""
        rec = state.items[item_id]
        c = self.spec.cell_m
        pts = np.asarray(rec.lbcp, float) * c
        z = rec.top * c + 0.002
        X = self.cell.X_WBin
        return np.array([X @ np.array([p[0], p[1], z]) for p in pts])

    def _collides(self, g, ex) -> bool:
        """True if any executed configuration collides in its segment's scene (zero padding)."""
        for k, seg in enumerate(g.segments):
            qs = ex.q[ex.segment == k]
            if len(qs) == 0:
                continue
            self.collision.set_scene(seg.scene)
            with self.collision.zero_padding():
                if not self.collision.configs_free(qs).all():
                    return True
        return False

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
        ground(first, self._world(BinState(self.spec), {}, self.q_robot), self.grounding)
        return time.perf_counter() - t

    def run(self, items: list[Item]) -> EpisodeResult:
        warm_up_s = self.warm_up()
        t_wall = time.perf_counter()
        state = BinState(self.spec)
        result = EpisodeResult(self.spec.name, state)
        result.warm_up_s = warm_up_s
        for n, true_item in enumerate(items):
            result.items_arrived += 1
            result.true_volume[true_item.id] = true_item.volume
            item = true_item
            if self.cameras is not None:
                item, record = self.cameras.perceive_carton(true_item)
                result.perception.append(record)
            t_decide = result.planning_time_s
            picked = self._pick_and_ground(state, item, "conveyor", result)
            if picked is not None:
                op, g = picked
                self._execute(op, g, state, result, result.planning_time_s - t_decide)
            else:  # the failed picks' planning time is charged to the plan's ops
                plan = self._plan_rearrangement(state, item, result, n)
                if plan is None:
                    result.stop_reason = f"item {item.id} (arrival {n}): no stable placement and no groundable SRP plan"
                    break
                share = (result.planning_time_s - t_decide) / len(plan)
                for op, g in plan:
                    self._execute(op, g, state, result, share)
            self._pack_back(state, result)
            if self.progress is not None:
                self.progress.update(1)
                self.progress.set_postfix(packed=len(state.items), U=f"{state.utilization:.3f}")
        result.unrecovered = int(self._unresolved_failures > 0)
        result.wall_s = time.perf_counter() - t_wall
        if self.recorder is not None:
            result.html = self.recorder.finish()
        return result

    def _pack_back(self, state: BinState, result: EpisodeResult) -> None:
        """Pack staged items back while one has a stable, groundable placement."""
        progress = True
        while self.slots and progress:
            progress = False
            for slot, item in sorted(self.slots.items()):
                t = result.planning_time_s
                picked = self._pick_and_ground(state, item, "staging", result)
                if picked is not None:
                    self._execute(*picked, state, result, result.planning_time_s - t)
                    progress = True
                    break
