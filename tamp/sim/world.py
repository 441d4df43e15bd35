"""The cell's physical world: the true pose, size, mass and CoG of every carton.

The world holds the truth the cell is measured in; the planner never reads it (it sees the
world through the cameras). Frames: W is the cell's world frame (floor z = 0); a carton's
frame C sits at its geometric centre with axes along its own l, w, h.

A Drake plant cannot gain bodies after ``Finalize``, so the world keeps the poses itself and
builds a small plant for each settle: the cartons the operation can disturb are free bodies
(the released carton, or the cartons the picked one touched, plus their support chains down
to the floor and every carton resting on one of those), every other resting carton is welded
at its true pose (at rest, so its contacts still carry its weight), and so are the cell's
fixtures (pallet deck and rim, conveyor, staging table, floor) as the cell builds them. On
20-carton rs64 stacks built op by op this agreed with freeing every carton to 0.013 mm, at a
median of 2-3.5 free cartons (``docs/results/world.md``).

Contact (chosen by measurement, ``docs/results/world.md``) is the physics judge's
packing-aware point contact (``tamp.sim.physics``), computed from the cartons' current poses
instead of a grid layout: where a carton's bottom face rests on a supporter's top face (a
carton or a fixture; the supporters are the highest top faces under its footprint, within
``touch_gap_m`` of each other), 3 mm spheres sit at the corners of the overlap polygon. The
upper carton's footprint corners are carried by the upper carton; every corner on the
supporter's edge is carried by the supporter, so a carton tipping or sliding over an edge
pivots on that edge. Each sphere touches only the face it was put against; box-box point
contact is filtered out for supporting pairs and kept for all others (side contact, a carton
tipping onto a neighbour). Collision boxes and support polygons lie ``side_clearance_m``
(0.25 mm) inside the true side faces: box-box point contact between cartons placed face to
face pushed a released carton sideways off its support. A sphere's radius exceeds one step's fall
at impact (0.97-1.26 mm for a 3-4.4 mm drop at 4 ms; the step before contact applies no force):
past a sphere's centre, its contact with a box resolves through the nearest face, and a centre
on the other carton's side plane (an overlap corner set by the upper carton's side, as in every
overhang) is pushed sideways a radius deep instead of up. With 1 mm spheres a carton dropped
3.3 mm with its CoG 118 mm inside its support's edge sank and tipped this way.
Compliant hydroelastic boxes and plain box point contact were measured against this and fail:
with hydroelastic boxes a carton with its CoG 10 mm inside its support's edge fell, box point
contact sank.
Discrete ``kLagged`` at 4 ms, point stiffness 3e6 N/m, Hunt-Crossley dissipation 100 s/m,
friction 0.5 (the judge's values). A settle runs until, after ``min_settle_s``, every point of
every free carton is slower than ``rest_speed_m_s``, with a cap of ``max_settle_s``. Released
``release_height_m`` (3 mm) above its support, a carton whose CoG lies 1 mm or more beyond its
support's edge falls and one 2 mm or more inside stands; within 1 mm inside, the impact decides.

Collapse bookkeeping: each carton's reference pose is its pose after its own settle (a
released carton is compared with where it was let go, sideways and in rotation: how far it fell
straight down onto its support is its drop). A carton that later ends more than
``collapse_displacement_m`` or ``collapse_rotation_deg`` from its reference is collapsed;
``collapsed()`` lists each such carton once.

Usage (the cell's op)::

    world = PhysicalWorld(cell)
    world.add(Carton(7, size_m=[0.3, 0.18, 0.12], mass_kg=2.0, cog_m=[0.01, 0, 0]), X_WBelt)
    world.pick(7)                                   # SettleReport of the cartons it touched
    report = world.release(7, X_WPlanned_plus_release_height)
    report.X_WC_released, world.boxes(), world.collapsed()
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, AddRigidHydroelasticProperties,
                              Box, CollisionFilterDeclaration, Cylinder, GeometrySet, ProximityProperties, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction,
                                     DiscreteContactApproximation)
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

CONTACT_MODELS = ("support_points", "hydroelastic", "point")
SUBSETS = ("touching", "loaded", "all")
SOLVERS = {"lagged": DiscreteContactApproximation.kLagged, "sap": DiscreteContactApproximation.kSap}
_MIN_OVERLAP_M2 = 1e-6  # a supporting overlap smaller than 1 mm^2 is a shared edge, not support


@dataclass(frozen=True)
class Carton:
    """One carton's truth (hidden from the planner).

    Fields:
        id:      carton (item) id.
        size_m:  (3,) extents along its own l, w, h (metres).
        mass_kg: mass (kg).
        cog_m:   (3,) CoG offset from the geometric centre in the carton frame (metres).
    """

    id: int
    size_m: np.ndarray
    mass_kg: float
    cog_m: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        size = np.asarray(self.size_m, float)
        cog = np.asarray(self.cog_m, float)
        if size.shape != (3,) or not (np.all(np.isfinite(size)) and np.all(size > 0)):
            raise ValueError(f"carton {self.id}: size_m must be 3 positive finite lengths, got {self.size_m!r}")
        if not (np.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ValueError(f"carton {self.id}: mass_kg must be positive and finite, got {self.mass_kg!r}")
        if cog.shape != (3,) or not np.all(np.isfinite(cog)) or np.any(np.abs(cog) > size / 2):
            raise ValueError(f"carton {self.id}: cog_m must be a finite (3,) offset inside the carton "
                             f"(|cog| <= size/2 = {(size / 2).tolist()}), got {self.cog_m!r}")
        object.__setattr__(self, "size_m", size)
        object.__setattr__(self, "cog_m", cog)
        object.__setattr__(self, "mass_kg", float(self.mass_kg))


@dataclass(frozen=True)
class WorldConfig:
    """Physics settings of the world (SI units).

    Fields:
        contact:                 ``"support_points"`` (the default, see module docstring),
                                 ``"hydroelastic"`` (compliant boxes) or ``"point"`` (box point contact).
        subset:                  which cartons a settle frees (the others are welded): the
                                 seeds (the released carton, or those the picked one touched)
                                 and their support chains, plus ``"touching"``: every carton
                                 touching one of those, or ``"loaded"``: every carton resting
                                 on one; ``"all"``: every resting carton (the reference).
        solver:                  discrete contact approximation, ``"lagged"`` or ``"sap"``.
        time_step_s:             discrete step.
        point_stiffness_n_m:     per contact point (``support_points`` and ``point``).
        dissipation_s_m:         Hunt-Crossley dissipation (``lagged``).
        hydroelastic_modulus_pa: carton pressure-field modulus (``hydroelastic``).
        sphere_radius_m:         support sphere radius; more than one step's fall at impact
                                 (see module docstring).
        friction:                Coulomb friction (static = dynamic) of every contact.
        release_height_m:        how far above its resting pose the cell lets a carton go
                                 (the cell adds it; the world does not).
        min_settle_s:            simulated time before the rest test applies.
        max_settle_s:            cap on the simulated time of one settle.
        rest_speed_m_s:          at rest when every point of every free carton is slower than this.
        check_every_steps:       steps between rest tests.
        touch_gap_m:             faces closer than this touch (disturbed set, supporters).
        side_clearance_m:        collision boxes and support polygons lie this far inside the
                                 cartons' true side faces.
        scene_margin_m:          welded cartons and fixtures further than this from every free
                                 carton are left out of the settle's plant.
        collapse_displacement_m, collapse_rotation_deg: a carton further from its reference collapsed.
    """

    contact: str = "support_points"
    subset: str = "loaded"
    solver: str = "lagged"
    time_step_s: float = 0.004
    point_stiffness_n_m: float = 3e6
    dissipation_s_m: float = 100.0
    hydroelastic_modulus_pa: float = 5e6
    sphere_radius_m: float = 0.003
    friction: float = 0.5
    release_height_m: float = 0.003
    min_settle_s: float = 0.1
    max_settle_s: float = 1.0
    rest_speed_m_s: float = 1e-3
    check_every_steps: int = 5
    touch_gap_m: float = 0.003
    side_clearance_m: float = 0.00025
    scene_margin_m: float = 0.15
    collapse_displacement_m: float = 0.010
    collapse_rotation_deg: float = 2.0

    def __post_init__(self):
        for name, options in (("contact", CONTACT_MODELS), ("subset", SUBSETS), ("solver", tuple(SOLVERS))):
            if getattr(self, name) not in options:
                raise ValueError(f"WorldConfig.{name} must be one of {options}, got {getattr(self, name)!r}")
        for name in ("time_step_s", "point_stiffness_n_m", "hydroelastic_modulus_pa", "sphere_radius_m",
                     "max_settle_s", "rest_speed_m_s", "touch_gap_m", "scene_margin_m", "collapse_displacement_m",
                     "collapse_rotation_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"WorldConfig.{name} must be positive and finite, got {v!r}")
        for name in ("dissipation_s_m", "release_height_m", "min_settle_s", "side_clearance_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"WorldConfig.{name} must be >= 0 and finite, got {v!r}")
        if not (0 <= self.friction < 10):
            raise ValueError(f"WorldConfig.friction must be in [0, 10), got {self.friction!r}")
        if not (isinstance(self.check_every_steps, int) and self.check_every_steps >= 1):
            raise ValueError(f"WorldConfig.check_every_steps must be an int >= 1, got {self.check_every_steps!r}")


@dataclass(frozen=True)
class SettleReport:
    """What one settle did.

    Fields:
        sim_s:            simulated seconds.
        wall_s:           wall seconds (plant build + simulation).
        cpu_s:            CPU seconds of this process for the same (what an uncontended core
                          takes: the settle runs on one thread).
        at_rest:          every free carton came to rest before the cap.
        free_ids:         the cartons simulated as free bodies.
        displacement_mm:  {id: centre displacement (mm)} of each free carton other than the released one.
        rotation_deg:     {id: rotation (deg)} of the same cartons.
        released_id:      the released carton (None for a pick).
        X_WC_released:    its final pose (None for a pick).
    """

    sim_s: float
    wall_s: float
    cpu_s: float
    at_rest: bool
    free_ids: tuple[int, ...]
    displacement_mm: dict
    rotation_deg: dict
    released_id: int | None = None
    X_WC_released: RigidTransform | None = None

    @property
    def max_displacement_mm(self) -> float:
        """Largest displacement of a carton other than the released one (mm)."""
        return max(self.displacement_mm.values(), default=0.0)

    @property
    def max_rotation_deg(self) -> float:
        """Largest rotation of a carton other than the released one (deg)."""
        return max(self.rotation_deg.values(), default=0.0)


def _check_pose(what: str, X: RigidTransform) -> RigidTransform:
    if not isinstance(X, RigidTransform):
        raise ValueError(f"{what}: pose must be a RigidTransform, got {type(X).__name__}")
    if not np.all(np.isfinite(X.GetAsMatrix4())):
        raise ValueError(f"{what}: pose holds NaN or inf: {X.GetAsMatrix4()[:3].tolist()}")
    return X


def pose_change(X_a: RigidTransform, X_b: RigidTransform) -> tuple[float, float]:
    """``(distance (m), rotation angle (deg))`` between two poses of one frame."""
    d = float(np.linalg.norm(X_b.translation() - X_a.translation()))
    R = (X_a.rotation().inverse() @ X_b.rotation()).matrix()
    return d, float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


@dataclass(frozen=True)
class _Face:
    """The face of a box that points most nearly up (or down).

    Fields:
        xy:     (4, 2) its corners' world x, y, counter-clockwise.
        z:      mean world height of its corners (m).
        axis:   the box-frame axis (0, 1, 2) normal to it; ``sign``: +1 or -1, which end.
    """

    xy: np.ndarray
    z: float
    axis: int
    sign: float


def _face(size: np.ndarray, X_WB: RigidTransform, up: bool, inset: float = 0.0) -> _Face:
    """The face pointing most nearly up (or down), its edges ``inset`` towards its middle."""
    R = X_WB.rotation().matrix()
    k = int(np.argmax(np.abs(R[2])))
    sign = float(np.sign(R[2, k]) or 1.0) * (1.0 if up else -1.0)
    a, b = [j for j in range(3) if j != k]
    local = np.zeros((4, 3))
    local[:, k] = sign * size[k] / 2
    local[:, a] = np.array([-1, 1, 1, -1]) * (size[a] / 2 - inset)
    local[:, b] = np.array([-1, -1, 1, 1]) * (size[b] / 2 - inset)
    pts = local @ R.T + X_WB.translation()
    xy = pts[:, :2]
    if _signed_area(xy) < 0:
        xy = xy[::-1]
    return _Face(xy.copy(), float(pts[:, 2].mean()), k, sign)


def _on_boundary(poly: np.ndarray, p, tol: float = 1e-6) -> bool:
    """Whether point ``p`` lies within ``tol`` of an edge of a convex polygon."""
    for k in range(len(poly)):
        a, b = poly[k], poly[(k + 1) % len(poly)]
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        if np.linalg.norm(a + t * (b - a) - p) < tol:
            return True
    return False


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _clip(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """(K, 2) intersection of two counter-clockwise convex polygons (Sutherland-Hodgman)."""
    out = [p for p in subject]
    for i in range(len(clip)):
        if not out:
            break
        a, e = clip[i], clip[(i + 1) % len(clip)] - clip[i]
        side = [e[0] * (p[1] - a[1]) - e[1] * (p[0] - a[0]) for p in out]
        nxt = []
        for j, p in enumerate(out):
            q, sp, sq = out[(j + 1) % len(out)], side[j], side[(j + 1) % len(out)]
            if sp >= 0:
                nxt.append(p)
            if (sp >= 0) != (sq >= 0):
                nxt.append(p + (q - p) * (sp / (sp - sq)))
        out = nxt
    if not out:
        return np.zeros((0, 2))
    pts = np.array(out)
    keep = [j for j in range(len(pts)) if np.linalg.norm(pts[j] - pts[j - 1]) > 1e-7] if len(pts) > 1 else [0]
    return pts[keep]


def _on_face(size: np.ndarray, X_WB: RigidTransform, face: _Face, xy, inset: float) -> np.ndarray:
    """Box-frame point ``inset`` inside ``face`` under (or over) world point ``xy``."""
    p = X_WB.inverse() @ np.array([xy[0], xy[1], face.z])
    p[face.axis] = face.sign * (size[face.axis] / 2 - inset)
    return p


@dataclass(frozen=True)
class _Solid:
    """A box in the scene: a carton (``key`` its id) or a fixture (``key`` = ("fixture", k));
    ``inset``: how far its collision box lies inside its true faces (m)."""

    key: object
    size: np.ndarray
    X_WB: RigidTransform
    inset: float = 0.0

    def face(self, up: bool) -> _Face:
        return _face(self.size, self.X_WB, up, self.inset)


class PhysicalWorld:
    """The cartons of one cell, persistent from op to op (see module docstring).

    ``cell`` is a ``tamp.motion.cell.Cell``: its fixtures' collision shapes are welded into every
    settle's plant. A carton is either resting (in the physics) or carried (held by suction, out
    of the physics).
    """

    def __init__(self, cell, config: WorldConfig = WorldConfig()):
        if not isinstance(config, WorldConfig):
            raise ValueError(f"config must be a WorldConfig, got {type(config).__name__}")
        self.cell = cell
        self.config = config
        self._cartons: dict[int, Carton] = {}
        self._X_WC: dict[int, RigidTransform] = {}
        self._reference: dict[int, RigidTransform] = {}
        self._carried: set[int] = set()
        self._collapsed: set[int] = set()
        self._fixtures = _fixture_shapes(cell)
        self._fixture_solids = [_Solid(("fixture", k), np.array([s.width(), s.depth(), s.height()]), X)
                                for k, (s, X) in enumerate(self._fixtures) if isinstance(s, Box)]
        self._fixture_aabbs = [_shape_aabb(shape, X) for shape, X in self._fixtures]
        self._props = _proximity_properties(config)

    # -- the truth -----------------------------------------------------------------------
    def carton(self, id: int) -> Carton:
        return self._cartons[self._known(id)]

    def pose(self, id: int) -> RigidTransform:
        """``X_WC`` of a carton (while carried: where it was picked)."""
        return self._X_WC[self._known(id)]

    def poses(self) -> dict[int, RigidTransform]:
        """``{id: X_WC}`` of every carton that is not carried."""
        return {i: X for i, X in self._X_WC.items() if i not in self._carried}

    def boxes(self) -> dict[int, tuple[np.ndarray, RigidTransform]]:
        """``{id: (size_m (3,), X_WC)}`` of every carton that is not carried (rendering, collision checks)."""
        return {i: (self._cartons[i].size_m, X) for i, X in self.poses().items()}

    def carried(self) -> set[int]:
        return set(self._carried)

    def collapsed(self) -> set[int]:
        """Cartons that ever ended further than the thresholds from their reference pose."""
        return set(self._collapsed)

    def copy(self, config: WorldConfig | None = None) -> "PhysicalWorld":
        """An independent world in the same state, with ``config`` (default: this one's)."""
        other = PhysicalWorld(self.cell, self.config if config is None else config)
        other._cartons, other._X_WC = dict(self._cartons), dict(self._X_WC)
        other._reference, other._carried = dict(self._reference), set(self._carried)
        other._collapsed = set(self._collapsed)
        return other

    # -- operations ----------------------------------------------------------------------
    def add(self, carton: Carton, X_WC: RigidTransform) -> None:
        """A carton appears at rest at ``X_WC`` (e.g. on the belt)."""
        if not isinstance(carton, Carton):
            raise ValueError(f"add: expected a Carton, got {type(carton).__name__}")
        if carton.id in self._cartons:
            raise ValueError(f"add: carton {carton.id} is already in the world")
        _check_pose(f"add carton {carton.id}", X_WC)
        self._cartons[carton.id] = carton
        self._X_WC[carton.id] = X_WC
        self._reference[carton.id] = X_WC

    def pick(self, id: int) -> SettleReport:
        """Suction takes the carton out of the physics; the cartons it touched settle."""
        if self._known(id) in self._carried:
            raise ValueError(f"pick: carton {id} is already carried")
        touched = self._touching({id}) - {id}
        self._carried.add(id)
        self._reference.pop(id)
        return self._settle(touched, released=None)

    def release(self, id: int, X_WC: RigidTransform) -> SettleReport:
        """Let a carried carton go at ``X_WC`` (the caller adds the release height) and settle it
        and what it can disturb."""
        if self._known(id) not in self._carried:
            raise ValueError(f"release: carton {id} is not carried")
        _check_pose(f"release carton {id}", X_WC)
        self._carried.discard(id)
        self._X_WC[id] = X_WC
        self._reference[id] = X_WC
        report = self._settle({id}, released=id)
        self._reference[id] = self._X_WC[id]
        return report

    def settle(self, ids=None) -> SettleReport:
        """Let resting cartons ``ids`` (default: all) and what they can disturb settle, e.g. a
        stack just added at its planned poses."""
        resting = self.poses()
        seeds = set(resting) if ids is None else {self._known(i) for i in ids}
        if seeds - set(resting):
            raise ValueError(f"settle: cartons {sorted(seeds - set(resting))} are carried")
        return self._settle(seeds, released=None)

    # -- which cartons an op disturbs ----------------------------------------------------
    def _known(self, id) -> int:
        if id not in self._cartons:
            raise ValueError(f"unknown carton id {id!r}")
        return id

    def _collision_box(self, i: int) -> Box:
        """The carton's collision box, ``side_clearance_m`` inside its true side faces (its top
        and bottom stay, where the support spheres press): cartons placed face to face then do
        not touch, where box-box point contact at a shared face pushes sideways."""
        size = self._cartons[i].size_m.copy()
        vertical = int(np.argmax(np.abs(self._X_WC[i].rotation().matrix()[2])))
        size[[j for j in range(3) if j != vertical]] -= 2 * self.config.side_clearance_m
        return Box(*size)

    def _solid(self, i: int) -> _Solid:
        return _Solid(i, self._cartons[i].size_m, self._X_WC[i], self.config.side_clearance_m)

    def _touching(self, seeds: set[int]) -> set[int]:
        """``seeds`` and every resting carton whose bounding box comes within ``touch_gap_m`` of one."""
        ids = set(self.poses()) | set(seeds)
        box = {i: _aabb(self._cartons[i].size_m, self._X_WC[i]) for i in ids}
        g = self.config.touch_gap_m
        return set(seeds) | {i for i in ids for s in seeds
                             if np.all(box[i][0] <= box[s][1] + g) and np.all(box[s][0] <= box[i][1] + g)}

    def _supporters(self) -> dict[int, list[tuple[_Solid, _Face, np.ndarray]]]:
        """``{id: [(supporter, its top face, (K, 2) overlap polygon)]}`` for every resting carton:
        the highest top faces (within ``touch_gap_m``) under its bottom face that it overlaps."""
        g = self.config.touch_gap_m
        solids = [self._solid(i) for i in self.poses()] + self._fixture_solids
        tops = [s.face(up=True) for s in solids]
        lo = np.array([t.xy.min(axis=0) for t in tops])
        hi = np.array([t.xy.max(axis=0) for t in tops])
        zs = np.array([t.z for t in tops])
        out = {}
        for i in self.poses():
            bottom = self._solid(i).face(up=False)
            b_lo, b_hi = bottom.xy.min(axis=0), bottom.xy.max(axis=0)
            near = np.flatnonzero(np.all(lo < b_hi, axis=1) & np.all(b_lo < hi, axis=1) & (zs <= bottom.z + g))
            found = []
            for k in near:
                if solids[k].key == i:
                    continue
                poly = _clip(bottom.xy, tops[k].xy)
                if len(poly) >= 3 and _signed_area(poly) > _MIN_OVERLAP_M2:
                    found.append((solids[k], tops[k], poly))
            z_top = max((t.z for _, t, _ in found), default=-np.inf)
            out[i] = [f for f in found if f[1].z >= z_top - g]
        return out

    def _free_set(self, seeds: set[int], supporters) -> set[int]:
        """``seeds``, their support chains down to the floor, and the cartons ``subset`` adds."""
        if self.config.subset == "all":
            return set(self.poses())
        chain, todo = set(seeds), list(seeds)
        while todo:
            for s, _, _ in supporters.get(todo.pop(), []):
                if not isinstance(s.key, tuple) and s.key not in chain:
                    chain.add(s.key)
                    todo.append(s.key)
        if self.config.subset == "loaded":
            return chain | {i for i, found in supporters.items() if any(s.key in chain for s, _, _ in found)}
        return self._touching(chain)

    # -- one settle ----------------------------------------------------------------------
    def _build(self, free: list[int], supporters):
        """``(simulator, plant, plant context, bodies)``: ``free`` as free bodies at their poses,
        every other resting carton and the fixtures welded."""
        c, props = self.config, self._props
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=c.time_step_s)
        plant.set_discrete_contact_approximation(SOLVERS[c.solver])
        plant.set_contact_model(ContactModel.kHydroelastic if c.contact == "hydroelastic" else ContactModel.kPoint)
        world = plant.world_body()
        # what lies beyond scene_margin_m of every free carton cannot touch one within the cap
        reach = [_aabb(self._cartons[i].size_m, self._X_WC[i]) + [[-c.scene_margin_m], [c.scene_margin_m]]
                 for i in free]

        def near(box) -> bool:
            return any(np.all(box[0] <= r[1]) and np.all(r[0] <= box[1]) for r in reach)

        geom = {}
        for k, (shape, X_WG) in enumerate(self._fixtures):
            if near(self._fixture_aabbs[k]):
                geom[("fixture", k)] = plant.RegisterCollisionGeometry(world, X_WG, shape, f"fixture{k}",
                                                                       props["fixture"])
        for i, X in self.poses().items():
            if i not in free and near(_aabb(self._cartons[i].size_m, X)):
                geom[i] = plant.RegisterCollisionGeometry(world, X, self._collision_box(i), f"welded{i}",
                                                          props["carton"])
        bodies = {}
        for i in free:
            ct = self._cartons[i]
            inertia = SpatialInertia(ct.mass_kg, ct.cog_m,
                                     UnitInertia.SolidBox(*ct.size_m).ShiftFromCenterOfMass(-ct.cog_m))
            bodies[i] = plant.AddRigidBody(f"carton{i}", inertia)
            geom[i] = plant.RegisterCollisionGeometry(bodies[i], RigidTransform(), self._collision_box(i),
                                                      f"carton{i}", props["carton"])
        stacked, spheres = [], []
        if c.contact == "support_points":
            r = c.sphere_radius_m

            def add_sphere(solid: _Solid, p_B: np.ndarray, target) -> None:
                if solid.key in bodies:
                    body, X = bodies[solid.key], RigidTransform(p_B)
                else:
                    body, X = world, solid.X_WB @ RigidTransform(p_B)
                g = plant.RegisterCollisionGeometry(body, X, Sphere(r), f"foot{len(spheres)}", props["carton"])
                spheres.append((g, target))

            for i, found in supporters.items():
                upper = self._solid(i)
                bottom = upper.face(up=False)
                for lower, top, poly in found:
                    if (i not in bodies and lower.key not in bodies) or i not in geom or lower.key not in geom:
                        continue
                    stacked.append((i, lower.key))
                    for xy in bottom.xy:
                        add_sphere(upper, _on_face(upper.size, upper.X_WB, bottom, xy, r), lower.key)
                    # a corner on the supporter's edge is carried by the supporter (also where it is
                    # the upper carton's corner too: a sphere sliding off an edge stops supporting)
                    for xy in poly:
                        upper_corner = np.min(np.linalg.norm(bottom.xy - xy, axis=1)) < 1e-6
                        if not upper_corner or _on_boundary(top.xy, xy):
                            add_sphere(lower, _on_face(lower.size, lower.X_WB, top, xy, r), i)
        plant.Finalize()
        manager = scene_graph.collision_filter_manager()
        for up, lo in stacked:
            manager.Apply(CollisionFilterDeclaration().ExcludeBetween(GeometrySet(geom[up]), GeometrySet(geom[lo])))
        if spheres:
            # a sphere touches only the face it was put against, not a side neighbour sharing that plane
            declaration = CollisionFilterDeclaration().ExcludeBetween(
                GeometrySet([g for g, _ in spheres]), GeometrySet(scene_graph.model_inspector().GetAllGeometryIds()))
            for g, target in spheres:
                declaration.AllowBetween(GeometrySet(g), GeometrySet(geom[target]))
            manager.Apply(declaration)
        simulator = Simulator(builder.Build())
        ctx = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        for i, body in bodies.items():
            plant.SetFreeBodyPose(ctx, body, self._X_WC[i])
        return simulator, plant, ctx, [bodies[i] for i in free]

    def _settle(self, seeds: set[int], released: int | None) -> SettleReport:
        t0, c0 = time.perf_counter(), time.process_time()
        c = self.config
        if not seeds:
            return SettleReport(0.0, time.perf_counter() - t0, time.process_time() - c0, True, (), {}, {})
        supporters = self._supporters()
        free = sorted(self._free_set(seeds, supporters))
        simulator, plant, ctx, bodies = self._build(free, supporters)
        v_index = np.array([b.floating_velocities_start_in_v() for b in bodies], int)
        half_diag = np.array([0.5 * np.linalg.norm(self._cartons[i].size_m) for i in free])
        chunk = c.check_every_steps * c.time_step_s
        t, at_rest = 0.0, False
        while t < c.max_settle_s - 1e-9:
            t = min(t + chunk, c.max_settle_s)
            simulator.AdvanceTo(t)
            if t >= c.min_settle_s - 1e-9:
                v = plant.GetVelocities(ctx)[v_index[:, None] + np.arange(6)[None, :]]
                speed = np.linalg.norm(v[:, 3:], axis=1) + np.linalg.norm(v[:, :3], axis=1) * half_diag
                if float(speed.max()) < c.rest_speed_m_s:
                    at_rest = True
                    break
        disp, rot = {}, {}
        for i, body in zip(free, bodies):
            X = plant.EvalBodyPoseInWorld(ctx, body)
            if i != released:
                d, a = pose_change(self._X_WC[i], X)
                disp[i], rot[i] = 1e3 * d, a
            self._X_WC[i] = X
        self._update_collapsed(released)
        X_rel = self._X_WC[released] if released is not None else None
        return SettleReport(t, time.perf_counter() - t0, time.process_time() - c0, at_rest, tuple(free), disp, rot,
                            released, X_rel)

    def _update_collapsed(self, released: int | None = None) -> None:
        """Mark cartons off their reference; the carton just released is compared with its release
        pose sideways and in rotation only (its fall onto what it lands on is its drop, not a collapse)."""
        c = self.config
        for i, X in self.poses().items():
            d, a = pose_change(self._reference[i], X)
            if i == released:
                d = float(np.linalg.norm((X.translation() - self._reference[i].translation())[:2]))
            if d > c.collapse_displacement_m or a > c.collapse_rotation_deg:
                self._collapsed.add(i)


def _aabb(size: np.ndarray, X_WB: RigidTransform) -> np.ndarray:
    """(2, 3) world-axis bounding box (min, max corners) of a box."""
    half = np.abs(X_WB.rotation().matrix()) @ (size / 2)
    return np.array([X_WB.translation() - half, X_WB.translation() + half])


def _shape_aabb(shape, X_WG: RigidTransform) -> np.ndarray:
    """(2, 3) world-axis bounding box of a fixture ``Box`` or ``Cylinder``."""
    if isinstance(shape, Box):
        return _aabb(np.array([shape.width(), shape.depth(), shape.height()]), X_WG)
    return _aabb(np.array([2 * shape.radius(), 2 * shape.radius(), shape.length()]), X_WG)


def _proximity_properties(config: WorldConfig) -> dict[str, ProximityProperties]:
    """``{"carton", "fixture"}`` proximity properties for the contact model (built once per world)."""
    friction = CoulombFriction(config.friction, config.friction)
    out = {}
    for what in ("carton", "fixture"):
        props = ProximityProperties()
        if config.contact == "hydroelastic":
            AddContactMaterial(dissipation=config.dissipation_s_m, friction=friction, properties=props)
            if what == "carton":
                AddCompliantHydroelasticProperties(1.0, config.hydroelastic_modulus_pa, props)
            else:
                AddRigidHydroelasticProperties(1.0, props)
        else:
            AddContactMaterial(dissipation=config.dissipation_s_m, point_stiffness=config.point_stiffness_n_m,
                               friction=friction, properties=props)
        out[what] = props
    return out


def _fixture_shapes(cell) -> list[tuple[object, RigidTransform]]:
    """``[(shape, X_WG)]`` of the collision geometry of every fixture of the cell (not the arm)."""
    plant, inspector = cell.plant, cell.scene_graph.model_inspector()
    ctx = plant.CreateDefaultContext()
    out = []
    for mi in cell.fixtures.values():
        for b in plant.GetBodyIndices(mi):
            body = plant.get_body(b)
            X_WB = plant.EvalBodyPoseInWorld(ctx, body)
            for gid in plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(gid)
                if not isinstance(shape, (Box, Cylinder)):
                    raise ValueError(f"fixture geometry {inspector.GetName(gid)!r}: only boxes and cylinders "
                                     f"are supported, got {type(shape).__name__}")
                out.append((shape, X_WB @ inspector.GetPoseInFrame(gid)))
    return out


def random_carton(id: int, size_m, rng: np.random.Generator, delta_cog: float = 0.1) -> Carton:
    """A carton of ``size_m`` (3,) with its density uniform in ``physics_model.DENSITY_RANGE``
    (kg/m^3) and its CoG offset uniform within ``delta_cog`` of each horizontal side."""
    from .physics_model import DENSITY_RANGE

    size = np.asarray(size_m, float)
    if not (np.isfinite(delta_cog) and 0 <= delta_cog < 0.5):
        raise ValueError(f"carton {id}: delta_cog must be in [0, 0.5), got {delta_cog!r}")
    mass = float(rng.uniform(*DENSITY_RANGE) * np.prod(size))
    return Carton(id, size, mass, np.array([*(rng.uniform(-1, 1, 2) * delta_cog * size[:2]), 0.0]))


def cartons_from_state(cell, state, rng: np.random.Generator, delta_cog: float | None = None):
    """``[(Carton, X_WC)]`` for the packed boxes of a bin state (a ``BinState`` or its JSON text),
    in placement order, at their planned poses in the cell, drawn by :func:`random_carton`
    (``delta_cog`` defaults to the state's spec)."""
    d = json.loads(state if isinstance(state, str) else state.to_json())
    delta = d["spec"].get("delta_cog", 0.1) if delta_cog is None else delta_cog
    cell_m = d["spec"]["cell_m"]
    out = []
    for it in d["items"]:
        carton = random_carton(it["id"], np.asarray(it["dims"], float) * cell_m, rng, delta)
        R = RotationMatrix.MakeZRotation(np.radians(it["yaw_deg"]))
        out.append((carton, cell.X_WBin @ RigidTransform(R, np.asarray(it["center_m"]))))
    return out
