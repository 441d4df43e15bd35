"""The pick-and-place cell: a Drake ``RobotDiagram`` (MultibodyPlant + SceneGraph) built
from a scenario file, and the named poses other layers need.

``load_cell(preset)`` is the entry point::

    cell = load_cell("rs64")
    cell.X_WBin            # RigidTransform: bin frame (inner front-left-bottom corner) in world
    cell.X_WStagingSlots   # list of RigidTransform, slot centres on the table top
    cell.X_WConveyorPick   # where a waiting box's bottom-face centre rests
    cell.X_WCamera         # the ceiling camera's optical frame (z = viewing direction)
    cell.box_pose_in_world(state, rec)  # (size_m, RigidTransform of the box centre)
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.planning import RobotDiagram, RobotDiagramBuilder

from tamp.packing.spec import BinSpec, preset
from tamp.packing.state import BinState, PlacedItem

from .kinematics import UR10E, ArmDH, forward, inverse, inverse_branches, inverse_branches_many, nearest_equivalent
from .scenario import JointLimits, Pose, Scenario, load_accelerations, load_dh, load_scenario

TOOL_DOWN = RotationMatrix.MakeXRotation(np.pi)  # tool z axis along world -z


def to_rigid_transform(p: Pose) -> RigidTransform:
    return RigidTransform(RollPitchYaw(np.radians(p.rpy_deg)), np.asarray(p.xyz, float))


@dataclass
class Cell:
    """A built cell. Poses are ``RigidTransform``s in the world frame (floor z = 0).

    Fields:
        scenario, spec:  the layout and the preset's ``BinSpec``.
        diagram, plant, scene_graph: the Drake model (plant finalized, no simulation state).
        arm:             model instance of the arm (+ tool); ``fixtures``: name -> instance.
        X_WBase:         arm base frame; IK works in it.
        X_FlangeTip:     tool tip in the flange frame (0.45 m along flange z).
        limits:          joint position / velocity / acceleration limits.
        dh:              the arm's DH lengths (its limits file's ``dh_m``; UR10e when absent).
        q_home:          (6,) rad, tool down above the bin.
        fixture_aabbs:   (n, 2, 3) world-axis bounding boxes (min, max corners, m) of the
                         fixtures' collision shapes, for clearance heights.
    """

    scenario: Scenario
    spec: BinSpec
    diagram: RobotDiagram
    plant: object
    scene_graph: object
    arm: ModelInstanceIndex
    fixtures: dict
    X_WBase: RigidTransform
    X_WBin: RigidTransform
    X_WConveyorPick: RigidTransform
    X_WStagingSlots: list
    X_WCamera: RigidTransform
    X_FlangeTip: RigidTransform
    limits: JointLimits
    dh: ArmDH = UR10E
    q_home: np.ndarray = field(default=None)
    fixture_aabbs: np.ndarray = field(default=None)

    @property
    def tool_length_m(self) -> float:
        return float(self.X_FlangeTip.translation()[2])

    def box_pose_in_world(self, state: BinState, rec: PlacedItem) -> tuple[np.ndarray, RigidTransform]:
        """``(size_m (3,), X_WBox)`` of a packed box (box frame at its centre, axes as the bin's)."""
        size, centre = state.box_pose_m(rec)
        return np.asarray(size), self.X_WBin @ RigidTransform(np.asarray(centre))

    def tool_pose(self, position_W, yaw: float) -> RigidTransform:
        """Tool-tip pose in world: at ``position_W`` (3,), tool axis down, rotated ``yaw`` rad about z."""
        return RigidTransform(RotationMatrix.MakeZRotation(yaw) @ TOOL_DOWN, np.asarray(position_W, float))

    def ik(self, X_WTip: RigidTransform) -> np.ndarray:
        """All closed-form joint solutions (n, 6) placing the tool tip at ``X_WTip`` (wrapped to (-pi, pi])."""
        X_BaseFlange = self.X_WBase.inverse() @ X_WTip @ self.X_FlangeTip.inverse()
        return inverse(X_BaseFlange.GetAsMatrix4(), self.dh)

    def ik_branches(self, X_WTip: RigidTransform) -> np.ndarray:
        """The 8 IK branches (8, 6) for a tool-tip pose, NaN rows where a branch has no solution."""
        X_BaseFlange = self.X_WBase.inverse() @ X_WTip @ self.X_FlangeTip.inverse()
        return inverse_branches(X_BaseFlange.GetAsMatrix4(), self.dh)

    def ik_branches_many(self, X_WTips) -> np.ndarray:
        """:meth:`ik_branches` for a list of n poses at once: (n, 8, 6)."""
        return self.ik_branches_at_poses(np.array([X.GetAsMatrix34() for X in X_WTips]).reshape(-1, 3, 4))

    def ik_branches_at(self, R_WTip, positions) -> np.ndarray:
        """:meth:`ik_branches` for tool-tip poses of one orientation ``R_WTip`` (RotationMatrix) at
        ``positions`` (n, 3): (n, 8, 6)."""
        p = np.atleast_2d(np.asarray(positions, float))
        poses = np.broadcast_to(np.hstack([R_WTip.matrix(), np.zeros((3, 1))]), (len(p), 3, 4)).copy()
        poses[:, :, 3] = p
        return self.ik_branches_at_poses(poses)

    def ik_branches_at_poses(self, X_WTips) -> np.ndarray:
        """:meth:`ik_branches` for tool-tip poses given as an array (n, 3, 4) (rotation, translation)
        in one batch: (n, 8, 6)."""
        B, F = self.X_WBase.inverse().GetAsMatrix4(), self.X_FlangeTip.inverse().GetAsMatrix4()
        X = np.asarray(X_WTips, float)
        T = np.broadcast_to(np.eye(4), (len(X), 4, 4)).copy()
        T[:, :3, :3] = B[:3, :3] @ X[:, :, :3] @ F[:3, :3]
        T[:, :3, 3] = (X[:, :, :3] @ F[:3, 3] + X[:, :, 3]) @ B[:3, :3].T + B[:3, 3]
        return inverse_branches_many(T, self.dh)

    def fk_tip(self, q) -> RigidTransform:
        return self.X_WBase @ RigidTransform(forward(q, self.dh)) @ self.X_FlangeTip

    def within_limits(self, q, q_ref) -> np.ndarray | None:
        return nearest_equivalent(q, q_ref, self.limits.lower, self.limits.upper)


def build_robot_diagram(scenario: Scenario, meshcat: Meshcat | None = None):
    """``(RobotDiagram, arm instance, {fixture name: instance})`` for a scenario.

    Each fixture's ``base`` link is welded to the world at its ``X_W``; the arm's base frame
    is welded to the mount frame. With ``meshcat`` the illustration geometry is published.
    """
    builder = RobotDiagramBuilder(time_step=0.0)
    plant, parser = builder.plant(), builder.parser()
    fixtures = {}
    for f in scenario.fixtures:
        try:
            (mi,) = parser.AddModels(str(f.file))
        except (RuntimeError, ValueError) as e:
            raise ValueError(f"scenario {scenario.path}: fixture {f.name!r} file {f.file} does not parse: {e}") from None
        plant.RenameModelInstance(mi, f.name)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", mi), to_rigid_transform(f.X_W))
        fixtures[f.name] = mi
    try:
        (arm,) = parser.AddModels(str(scenario.robot_file))
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"scenario {scenario.path}: robot file {scenario.robot_file} does not parse: {e}") from None
    plant.WeldFrames(_frame(plant, scenario, scenario.mount.fixture, scenario.mount.frame, fixtures),
                     _frame(plant, scenario, None, scenario.base_frame, {None: arm}))
    _frame(plant, scenario, None, scenario.tool_frame, {None: arm})
    plant.Finalize()
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder.builder(), builder.scene_graph(), meshcat,
                                       MeshcatVisualizerParams(role=Role.kIllustration))
    return builder.Build(), arm, fixtures


def _frame(plant, scenario, fixture, name, instances):
    mi = instances[fixture]
    if not plant.HasFrameNamed(name, mi):
        raise ValueError(f"scenario {scenario.path}: model {fixture or 'robot'!r} has no frame {name!r}")
    return plant.GetFrameByName(name, mi)


def load_cell(name_or_path="rs64", meshcat: Meshcat | None = None) -> Cell:
    """Build the cell of a preset (``robot_models/scenarios/<preset>.yaml``) or of a scenario path."""
    scenario = load_scenario(name_or_path)
    spec = preset(scenario.preset)
    if len(scenario.staging) != spec.staging_capacity:
        raise ValueError(f"scenario {scenario.path}: {len(scenario.staging)} staging slots, but preset "
                         f"{spec.name!r} has staging_capacity {spec.staging_capacity}")
    diagram, arm, fixtures = build_robot_diagram(scenario, meshcat)
    plant = diagram.plant()
    ctx = plant.CreateDefaultContext()

    def pose(ref):
        return _frame(plant, scenario, ref.fixture, ref.frame, fixtures).CalcPoseInWorld(ctx)

    base = _frame(plant, scenario, None, scenario.base_frame, {None: arm})
    tip = _frame(plant, scenario, None, scenario.tool_frame, {None: arm})
    flange_name = "flange"
    X_FlangeTip = plant.CalcRelativeTransform(ctx, plant.GetFrameByName(flange_name, arm), tip)
    joints = [plant.get_joint(j) for j in plant.GetJointIndices(arm) if plant.get_joint(j).num_positions() == 1]
    limits = JointLimits(lower=plant.GetPositionLowerLimits(), upper=plant.GetPositionUpperLimits(),
                         velocity=plant.GetVelocityUpperLimits(),
                         acceleration=load_accelerations(scenario.limits_file, [j.name() for j in joints]))
    cell = Cell(scenario=scenario, spec=spec, diagram=diagram, plant=plant, scene_graph=diagram.scene_graph(),
                arm=arm, fixtures=fixtures, X_WBase=base.CalcPoseInWorld(ctx), X_WBin=pose(scenario.bin),
                X_WConveyorPick=pose(scenario.conveyor), X_WStagingSlots=[pose(s) for s in scenario.staging],
                X_WCamera=pose(scenario.camera), X_FlangeTip=X_FlangeTip, limits=limits,
                dh=load_dh(scenario.limits_file))
    cell.q_home = _home_configuration(cell)
    cell.fixture_aabbs = _fixture_aabbs(plant, diagram.scene_graph(), ctx, fixtures.values())
    return cell


def _fixture_aabbs(plant, scene_graph, ctx, instances) -> np.ndarray:
    inspector = scene_graph.model_inspector()
    out = []
    for mi in instances:
        for body_index in plant.GetBodyIndices(mi):
            body = plant.get_body(body_index)
            X_WBody = plant.EvalBodyPoseInWorld(ctx, body)
            for gid in plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(gid)
                if isinstance(shape, Box):
                    half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
                elif isinstance(shape, Cylinder):
                    half = np.array([shape.radius(), shape.radius(), shape.length() / 2])
                else:
                    raise ValueError(f"fixture geometry {inspector.GetName(gid)!r}: only boxes and cylinders "
                                     f"are supported, got {type(shape).__name__}")
                X_WG = X_WBody @ inspector.GetPoseInFrame(gid)
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
                pts = (X_WG.rotation().matrix() @ corners.T).T + X_WG.translation()
                out.append([pts.min(axis=0), pts.max(axis=0)])
    return np.array(out)


def _home_configuration(cell: Cell) -> np.ndarray:
    nominal = np.asarray(cell.scenario.nominal_q)
    sols = [cell.within_limits(q, nominal) for q in cell.ik(cell.tool_pose(cell.scenario.home_tool_xyz, 0.0))]
    sols = [q for q in sols if q is not None]
    if not sols:
        raise ValueError(f"scenario {cell.scenario.path}: home_tool_xyz {cell.scenario.home_tool_xyz} is out of reach")
    return min(sols, key=lambda q: float(np.abs(q - nominal).max()))
