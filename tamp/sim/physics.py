"""The physics stability judge: a bin state's boxes settle under gravity in a Drake plant.

``judge(state)`` loads every box of a ``BinState`` (or its JSON) as a free body with a mass
and a CoG offset (``BoxLoads``; random by default, see ``physics_model``), lets the stack
settle and reports each box's displacement and rotation. The state *collapses* when any box
moves more than ``displacement_limit_m`` (10 mm) or turns more than ``rotation_limit_deg``
(2 deg).

Contact is packing-aware, because Drake's point contact between two ``Box`` geometries keeps a
single point per pair and makes stable stacks rock and fall:
* small spheres sit at the corners of each rectangle where a box rests on a box below (or
  the floor) in the initial layout, and at each box's own bottom corners. A corner on the
  lower box's edge (under the upper box's face) is carried by the lower box, one on the upper
  box's edge by the upper box (see ``_support_points``): the contact then stays at the real
  supporting edge when a box tilts or creeps. A sphere touches only the one face it was put
  against, so that it never presses on a side neighbour whose face it shares;
* the single-point box-box / box-floor contact is filtered out for those stacked pairs, and
  kept for all others (side contacts, or a box tipping onto a neighbour).
The plant is discrete with ``DiscreteContactApproximation.kLagged`` at a 4 ms step. Gravity is
ramped in over 0.3 s (an upward force at each CoG cancels the rest): a stack loaded at once
rings, and the transient alone tipped boxes whose CoG lay under a millimetre inside the
support edge, which a rigid stack holds. After the ramp it runs for up to 1 s, stops as soon
as one box passes a threshold, and calls the stack settled when, 0.4 s after the ramp, every
point of every box moves slower than 2e-4 m/s.

Frames: the world frame is the bin frame (origin at the inner front-left-bottom corner).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box, CollisionFilterDeclaration, GeometrySet, ProximityProperties, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                     DiscreteContactApproximation, ExternallyAppliedSpatialForce)
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.geometry import AddContactMaterial
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from .physics_model import (FLOOR, BoxLayout, BoxLoads, as_state, box_layout, sample_loads)


@dataclass(frozen=True)
class JudgeConfig:
    """Settings of the judge (SI units)."""

    time_step: float = 0.004
    load_ramp_s: float = 0.3             # gravity comes on linearly over this long (quasi-static loading)
    max_time: float = 1.0                # simulated time after the ramp
    settle_after: float = 0.4            # after the ramp
    settle_speed: float = 2e-4
    check_every: int = 5                 # steps between threshold / settling checks
    friction: float = 0.5
    displacement_limit_m: float = 0.010
    rotation_limit_deg: float = 2.0
    sphere_radius_m: float = 0.001
    point_stiffness: float = 3e6         # N/m per contact point
    dissipation: float = 100.0           # Hunt-Crossley, s/m (cardboard is highly damped; at 20 a light box rocked)
    walls: bool = False                  # the bin's walls (off: the rules claim stability without them)
    wall_thickness_m: float = 0.02

    def __post_init__(self):
        for name in ("time_step", "max_time", "settle_speed", "displacement_limit_m", "rotation_limit_deg",
                     "sphere_radius_m", "point_stiffness"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"JudgeConfig.{name} must be positive and finite, got {v!r}")
        if not (np.isfinite(self.load_ramp_s) and self.load_ramp_s >= 0):
            raise ValueError(f"JudgeConfig.load_ramp_s must be >= 0 and finite, got {self.load_ramp_s!r}")
        if not (0 <= self.friction < 10):
            raise ValueError(f"JudgeConfig.friction must be in [0, 10), got {self.friction!r}")


@dataclass
class Judgement:
    """What the judge saw.

    Fields:
        collapsed:      any box passed a threshold.
        ids:            (n,) item ids, placement order.
        displacement_m: (n,) final (or at the early stop) centre displacement, metres.
        rotation_deg:   (n,) final rotation angle, degrees.
        settled:        all boxes came to rest before ``max_time``.
        sim_time_s:     simulated time.
        wall_s:         wall-clock time of build + simulation.
        moved_ids:      ids of the boxes that passed a threshold.
        cpu_s:          CPU time of this process for build + simulation (the wall time an
                        uncontended core would take: the judge runs on one thread).
    """

    collapsed: bool
    ids: np.ndarray
    displacement_m: np.ndarray
    rotation_deg: np.ndarray
    settled: bool
    sim_time_s: float
    wall_s: float
    moved_ids: list[int] = field(default_factory=list)
    cpu_s: float = 0.0

    def to_dict(self) -> dict:
        return {"collapsed": self.collapsed, "settled": self.settled, "sim_time_s": round(self.sim_time_s, 4),
                "wall_s": round(self.wall_s, 4), "cpu_s": round(self.cpu_s, 4), "moved_ids": self.moved_ids,
                "max_displacement_mm": round(1e3 * float(self.displacement_m.max(initial=0.0)), 3),
                "max_rotation_deg": round(float(self.rotation_deg.max(initial=0.0)), 4)}


def _proximity(config: JudgeConfig) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=config.dissipation, point_stiffness=config.point_stiffness,
                       friction=CoulombFriction(config.friction, config.friction), properties=props)
    return props


def _support_points(layout: BoxLayout) -> dict[tuple[int, int], list[tuple[float, float]]]:
    """Where the contact spheres go: ``{(carrier, touches): [(x, y), ...]}`` in the bin frame.

    ``carrier`` is the row whose face holds the sphere and ``touches`` the geometry it may
    press on (a row, or ``FLOOR``). A support rectangle's corner that is not a corner of the
    upper box's footprint lies on an edge of the *lower* box running under the upper box's
    face, so its sphere sits on the lower box's top face and presses on the upper box's flat
    bottom: the contact stays at that edge when the upper box tilts or creeps, as a carton
    resting on an edge does. The other corners (the upper box's own, and all on the floor)
    sit on the upper box's bottom face, as do the upper box's own bottom corners (which
    touch its supporters only if it tips onto them).
    """
    out: dict[tuple[int, int], set] = {}
    for up, lo, (x0, y0, x1, y1) in layout.contacts:
        c, s = layout.centre[up], layout.size[up]
        on_upper = out.setdefault((up, lo), set())
        on_upper.update((x, y) for x in (c[0] - s[0] / 2, c[0] + s[0] / 2) for y in (c[1] - s[1] / 2, c[1] + s[1] / 2))
        for x, y in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
            upper_corner = abs(abs(x - c[0]) - s[0] / 2) < 1e-9 and abs(abs(y - c[1]) - s[1] / 2) < 1e-9
            if lo == FLOOR or upper_corner:
                on_upper.add((x, y))
            else:
                out.setdefault((lo, up), set()).add((x, y))
    return {key: sorted({(round(x, 9), round(y, 9)) for x, y in pts}) for key, pts in out.items()}


class _Scene:
    """One plant holding the boxes of a layout, ready to simulate."""

    def __init__(self, layout: BoxLayout, loads: BoxLoads, config: JudgeConfig, bin_size_m):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=config.time_step)
        plant.set_contact_model(ContactModel.kPoint)
        plant.set_discrete_contact_approximation(DiscreteContactApproximation.kLagged)
        props = _proximity(config)
        floor = plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([0.0, 0.0, -0.05]),
                                                Box(4.0, 4.0, 0.1), "floor", props)
        if config.walls:
            L, W, H = bin_size_m
            t = config.wall_thickness_m
            for k, (cx, cy, sx, sy) in enumerate([(-t / 2, W / 2, t, W + 2 * t), (L + t / 2, W / 2, t, W + 2 * t),
                                                  (L / 2, -t / 2, L, t), (L / 2, W + t / 2, L, t)]):
                plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform([cx, cy, H / 2]),
                                                Box(sx, sy, H), f"wall{k}", props)
        r = config.sphere_radius_m
        self.bodies, box_geoms = [], []
        for row in range(layout.n):
            sx, sy, sz = layout.size[row]
            m = float(loads.mass[row])
            com = loads.cog_offset[row]
            inertia = SpatialInertia(m, com, UnitInertia.SolidBox(sx, sy, sz).ShiftFromCenterOfMass(-com))
            body = plant.AddRigidBody(f"box{int(layout.ids[row])}", inertia)
            box_geoms.append(plant.RegisterCollisionGeometry(body, RigidTransform(), Box(sx, sy, sz), "box", props))
            self.bodies.append(body)
        spheres = []  # (geometry, the one geometry it may touch)
        stacked = layout.stacked_pairs()
        for (carrier, touches), pts in _support_points(layout).items():
            centre, sz = layout.centre[carrier], layout.size[carrier][2]
            # on the carrier's bottom face if it rests on ``touches``, else on its top face
            z = -sz / 2 + r if (carrier, touches) in stacked else sz / 2 - r
            for k, (x, y) in enumerate(pts):
                g = plant.RegisterCollisionGeometry(
                    self.bodies[carrier], RigidTransform([x - centre[0], y - centre[1], z]), Sphere(r),
                    f"foot{touches}_{k}", props)
                spheres.append((g, floor if touches == FLOOR else box_geoms[touches]))
        plant.Finalize()
        manager = scene_graph.collision_filter_manager()
        inspector = scene_graph.model_inspector()
        all_geoms = inspector.GetAllGeometryIds()
        for up, lo in layout.stacked_pairs():
            other = floor if lo == FLOOR else box_geoms[lo]
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(box_geoms[up]), GeometrySet(other)))
        # A sphere touches only the one face it was placed against: at a face shared with a
        # side neighbour it would otherwise push that neighbour away.
        for g, target in spheres:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(
                GeometrySet(g), GeometrySet([h for h in all_geoms if h != target])))
        self.diagram = builder.Build()
        self.plant = plant
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        for row, body in enumerate(self.bodies):
            plant.SetFreeBodyPose(self.plant_context, body, RigidTransform(layout.centre[row]))
        self.q_index = np.array([b.floating_positions_start() for b in self.bodies], int)
        self.v_index = np.array([b.floating_velocities_start_in_v() for b in self.bodies], int)
        self.half_diag = 0.5 * np.linalg.norm(layout.size, axis=1)
        self._loads = loads
        self._force_port = plant.get_applied_spatial_force_input_port()
        self._gravity = np.asarray(plant.gravity_field().gravity_vector())

    def set_gravity_fraction(self, s: float) -> None:
        """Cancel ``1 - s`` of every box's weight with an opposite force at its CoG."""
        forces = []
        for row, body in enumerate(self.bodies):
            f = ExternallyAppliedSpatialForce()
            f.body_index = body.index()
            f.p_BoBq_B = self._loads.cog_offset[row]
            f.F_Bq_W = SpatialForce(np.zeros(3), -(1.0 - s) * float(self._loads.mass[row]) * self._gravity)
            forces.append(f)
        self._force_port.FixValue(self.plant_context, forces)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 4) quaternions wxyz and (n, 3) positions of the body frames."""
        q = self.plant.GetPositions(self.plant_context)
        idx = self.q_index[:, None] + np.arange(7)[None, :]
        qq = q[idx]
        return qq[:, :4], qq[:, 4:]

    def max_point_speed(self) -> float:
        v = self.plant.GetVelocities(self.plant_context)
        vv = v[self.v_index[:, None] + np.arange(6)[None, :]]
        return float(np.max(np.linalg.norm(vv[:, 3:], axis=1) + np.linalg.norm(vv[:, :3], axis=1) * self.half_diag,
                            initial=0.0))


def judge(state_or_json, loads: BoxLoads | None = None, config: JudgeConfig = JudgeConfig(), *,
          rng: np.random.Generator | None = None) -> Judgement:
    """Settle the boxes of a state and say whether it collapses (see module docstring).

    ``loads`` defaults to random densities and random CoG offsets within the spec's
    ``delta_cog``, drawn from ``rng`` (default: seed 0).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    state = as_state(state_or_json)
    layout = box_layout(state)
    n = layout.n
    if n == 0:
        return Judgement(False, layout.ids, np.zeros(0), np.zeros(0), True, 0.0, time.perf_counter() - t0)
    if loads is None:
        loads = sample_loads(layout, rng or np.random.default_rng(0), delta_cog=state.spec.delta_cog)
    if loads.mass.shape[0] != n:
        raise ValueError(f"loads are for {loads.mass.shape[0]} boxes, the state has {n}")
    L, W, H = state.spec.size_cells
    scene = _Scene(layout, loads, config, (L * state.spec.cell_m, W * state.spec.cell_m, H * state.spec.cell_m))
    quat0, pos0 = scene.poses()
    chunk = config.check_every * config.time_step
    ramp, end = config.load_ramp_s, config.load_ramp_s + config.max_time
    t = 0.0
    settled = False
    limit_cos = np.cos(np.radians(config.rotation_limit_deg) / 2)
    while t < end - 1e-9:
        if t < ramp:  # a staircase: each chunk runs at the fraction its end reaches
            scene.set_gravity_fraction(min(1.0, (t + chunk) / ramp))
        t = min(t + chunk, end)
        scene.simulator.AdvanceTo(t)
        quat, pos = scene.poses()
        disp = np.linalg.norm(pos - pos0, axis=1)
        cos_half = np.abs(np.sum(quat * quat0, axis=1))
        if np.any(disp > config.displacement_limit_m) or np.any(cos_half < limit_cos):
            break
        if t >= ramp + config.settle_after - 1e-9 and scene.max_point_speed() < config.settle_speed:
            settled = True
            break
    quat, pos = scene.poses()
    disp = np.linalg.norm(pos - pos0, axis=1)
    rot = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(quat * quat0, axis=1)), 0.0, 1.0)))
    moved = (disp > config.displacement_limit_m) | (rot > config.rotation_limit_deg)
    return Judgement(bool(moved.any()), layout.ids, disp, rot, settled, t, time.perf_counter() - t0,
                     [int(i) for i in layout.ids[moved]], time.process_time() - c0)
