"""The rendered world of perception: the bin with its boxes, the inbound conveyor with one
carton, a ceiling depth camera over the bin and a second one over the conveyor.

One Drake diagram (SceneGraph + ``RenderEngineVtk`` + two ``RgbdSensor``s) is built once.
Boxes are a fixed pool of geometries, each on its own frame: a frame moves and resizes only
the boxes that changed (``SceneGraph.ChangeShape`` in the context), so a new placement costs
one update. Box poses are arbitrary rigid transforms (settled cartons may be tilted). The
scene shows the boxes it is given, never the robot, so the arm is never in the image.

Frames: the scene's frame is the bin frame B (origin at the inner front-left-bottom corner of
the bin, z up); ``X_WB`` places it in the cell's world frame W (identity by default), and box
and carton poses are given in W. ``X_BC`` is a camera's pose in B (Drake camera frame: x
right, y down, z out of the lens). The conveyor's pick frame P has its origin on the belt top
where a waiting carton's bottom-face centre rests, z up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (Box, ClippingRange, DepthRange, DepthRenderCamera, FramePoseVector, GeometryFrame,
                              GeometryInstance, MakeRenderEngineVtk, PerceptionProperties, RenderCameraCore, RenderEngineVtkParams,
                              RenderLabel, Rgba, SceneGraph)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from tamp.packing.spec import BinSpec
from tamp.packing.state import BinState

from .carton import CartonEstimate, estimate_carton
from .heightmap import HeightmapTracker, PinholeCamera, check_depth, depth_to_heightmap, observe_heightmap
from .noise import DepthNoise
from .state_estimation import observe_cartons

RENDERER = "vtk"
PARK_Z = -50.0            # parked pool boxes sit far behind every camera's far plane
WALL_THICKNESS_M = 0.02


def looking_down(position_B) -> RigidTransform:
    """A camera pose at ``position_B`` with its optical axis pointing straight down (-z of B)."""
    return RigidTransform(RotationMatrix.MakeXRotation(np.pi), np.asarray(position_B, float))


@dataclass(frozen=True)
class CameraConfig:
    """A depth camera: image size, vertical field of view and pose in the bin frame."""

    width: int
    height: int
    fov_y_deg: float
    X_BC: RigidTransform
    near_m: float = 0.1
    far_m: float = 5.0

    def __post_init__(self):
        if self.width < 8 or self.height < 8:
            raise ValueError(f"camera image must be at least 8 x 8 pixels, got {self.width} x {self.height}")
        if not 1.0 < self.fov_y_deg < 170.0:
            raise ValueError(f"camera fov_y_deg must be in (1, 170), got {self.fov_y_deg!r}")


DEFAULT_CAMERA_HEIGHT_M = 2.5


def default_bin_camera(spec: BinSpec, height_above_floor_m: float = DEFAULT_CAMERA_HEIGHT_M,
                       pixels: int = 480) -> CameraConfig:
    """The ceiling camera over the bin centre, looking down (see ``bin_camera``)."""
    L, W, H = (s * spec.cell_m for s in spec.size_cells)
    if height_above_floor_m <= H + 0.1:
        raise ValueError(f"camera height {height_above_floor_m} m must clear the bin rim ({H} m) by 0.1 m")
    return bin_camera(spec, looking_down([L / 2, W / 2, height_above_floor_m]), pixels)


def bin_camera(spec: BinSpec, X_BC: RigidTransform, pixels: int = 480) -> CameraConfig:
    """A square camera at ``X_BC`` whose field of view holds the whole bin (floor and rim
    corners) with 10 % to spare. ValueError if a corner is behind the camera."""
    L, W, H = (s * spec.cell_m for s in spec.size_cells)
    corners_B = np.array([[x, y, z] for x in (0, L) for y in (0, W) for z in (0, H)]).T
    p_C = X_BC.inverse().multiply(corners_B)
    if np.any(p_C[2] <= 0.05):
        raise ValueError(f"camera pose {X_BC.translation()} does not look at the whole bin (a corner is behind it)")
    tan_half = 1.1 * float(np.max(np.abs(p_C[:2] / p_C[2])))
    return CameraConfig(pixels, pixels, 2 * np.degrees(np.arctan(tan_half)), X_BC)


@dataclass(frozen=True)
class Conveyor:
    """The inbound conveyor as the camera sees it: the pick frame ``X_BP`` (in B; its x-y
    plane is the belt top), the belt's top face ``belt_m`` (``((x_min, x_max), (y_min,
    y_max))`` in P), the camera over it, and ``reach_m``: how far from the pick point (in x-y)
    a waiting carton can reach (what lies beyond, e.g. the bin's rim, is not the carton)."""

    X_BP: RigidTransform
    belt_m: tuple[tuple[float, float], tuple[float, float]]
    camera: CameraConfig
    reach_m: float


CONVEYOR_CLEARANCE_M = 0.7  # the conveyor camera hangs this far above the tallest carton's top
CONVEYOR_MARGIN_M = 0.04    # the view reaches this far beyond the widest carton's half-diagonal


def conveyor_at(X_BP: RigidTransform, largest_m=(0.3, 0.3, 0.3), pixels: int = 320, belt_m=None) -> Conveyor:
    """A conveyor whose pick frame is ``X_BP``, with a camera over the pick point looking
    down, ``CONVEYOR_CLEARANCE_M`` above the top of a carton of size ``largest_m`` (l, w, h),
    whose view holds that carton's footprint in any yaw with ``CONVEYOR_MARGIN_M`` to spare
    (for the arrival offset) at its top, and little more (so that the bin beside the belt
    stays out of view). ``belt_m``: the belt's top face in P (the cell's conveyor fixture);
    default: as wide as the view at the belt."""
    l, w, h = (float(v) for v in largest_m)
    tan_half = (0.5 * np.hypot(l, w) + CONVEYOR_MARGIN_M) / CONVEYOR_CLEARANCE_M
    height = h + CONVEYOR_CLEARANCE_M
    X_BC = X_BP @ RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.0, 0.0, height])
    half = tan_half * height
    belt = ((-half, half), (-half, half)) if belt_m is None else tuple(tuple(map(float, r)) for r in belt_m)
    reach = 0.5 * np.hypot(l, w) + CONVEYOR_MARGIN_M
    return Conveyor(X_BP, belt, CameraConfig(pixels, pixels, 2 * np.degrees(np.arctan(tan_half)), X_BC), reach)


def largest_carton_m(spec: BinSpec) -> tuple[float, float, float]:
    """(l, w, h) metres: the widest footprint and the tallest height among the spec's types
    (a spec without an item set: half the bin in each axis)."""
    try:
        types = spec.types()
    except ValueError:
        return tuple(0.5 * n * spec.cell_m for n in spec.size_cells)
    l, w, _ = max(types, key=lambda d: d[0] ** 2 + d[1] ** 2)
    return l * spec.cell_m, w * spec.cell_m, max(d[2] for d in types) * spec.cell_m


def default_conveyor(spec: BinSpec) -> Conveyor:
    """A belt beside the bin's x = 0 wall, top at 0.3 m above the bin floor."""
    W = spec.size_cells[1] * spec.cell_m
    return conveyor_at(RigidTransform([-0.75, W / 2, 0.3]), largest_carton_m(spec))


def _pinhole(config: CameraConfig) -> PinholeCamera:
    """The intrinsics of a rendered camera. VTK's images are half a pixel off ``CameraInfo``'s
    principal point (measured: back-projected points of a tilted plane lie 0.27 mm off it at
    0.8 m with ``center_x()``, under 0.001 mm with ``center_x() - 0.5``)."""
    info = CameraInfo(config.width, config.height, np.radians(config.fov_y_deg))
    return PinholeCamera(config.width, config.height, info.focal_x(), info.focal_y(), info.center_x() - 0.5,
                         info.center_y() - 0.5, config.X_BC.GetAsMatrix4())


@dataclass
class _Slot:
    frame: object
    geometry: object
    key: tuple | None = None


class PerceptionScene:
    """Renders the bin (and the conveyor) and turns depth into heightmaps and carton estimates.

    Build once per bin spec; then per frame ``render_bin(boxes)`` (world-frame box poses) +
    ``observe`` / ``depth_to_heightmap``, or ``heightmap(state)`` for a symbolic state, and per
    arriving carton ``set_carton(size, X_WC)`` + ``estimate_carton``. ``X_WB``: the bin frame
    in the world (identity: world = bin frame). ``wall_height_m``: the height of the bin's walls
    (rim) above its floor; None = the bin's full height (a closed bin), 0 = none (a pallet).
    """

    def __init__(self, spec: BinSpec, camera: CameraConfig | None = None, conveyor: Conveyor | None = None,
                 pool_size: int | None = None, X_WB: RigidTransform | None = None, wall_height_m: float | None = None):
        self.spec = spec
        self.X_WB = RigidTransform() if X_WB is None else X_WB
        self._X_BW = self.X_WB.inverse()
        self.camera_config = camera or default_bin_camera(spec)
        self.conveyor = conveyor or default_conveyor(spec)
        L, W, H = (s * spec.cell_m for s in spec.size_cells)
        if pool_size is None:
            pool_size = self._default_pool(spec)
        builder = DiagramBuilder()
        scene_graph = builder.AddSystem(SceneGraph())
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
        self._source = scene_graph.RegisterSource("perception")
        t = WALL_THICKNESS_M
        pad = t + 0.01  # the bin, its walls and their outer faces, seen from above
        self._bin_outline = np.array([[-pad, -pad], [L + pad, W + pad]])
        self._anchor(scene_graph, "floor", Box(L + 2 * t, W + 2 * t, t), RigidTransform([L / 2, W / 2, -t / 2]), 1)
        wall_h = H if wall_height_m is None else float(wall_height_m)
        if not (np.isfinite(wall_h) and 0.0 <= wall_h <= H):
            raise ValueError(f"wall_height_m must lie in [0, {H}] m (the bin's height), got {wall_height_m!r}")
        if wall_h > 0:  # a pallet without a rim has none
            for k, (cx, cy, sx, sy) in enumerate([(-t / 2, W / 2, t, W + 2 * t), (L + t / 2, W / 2, t, W + 2 * t),
                                                  (L / 2, -t / 2, L, t), (L / 2, W + t / 2, L, t)]):
                self._anchor(scene_graph, f"wall{k}", Box(sx, sy, wall_h), RigidTransform([cx, cy, wall_h / 2]), 2)
        cv = self.conveyor
        (x0, x1), (y0, y1) = cv.belt_m
        self._anchor(scene_graph, "belt", Box(x1 - x0, y1 - y0, 0.05),
                     cv.X_BP @ RigidTransform([(x0 + x1) / 2, (y0 + y1) / 2, -0.025]), 3)
        # Anchored geometry cannot move in a context, so every pool box rides on its own frame.
        self._slots = [self._moving(scene_graph, f"box{k}", 10) for k in range(pool_size)]
        self._carton = self._moving(scene_graph, "carton", 4)
        self._poses = {slot.frame: RigidTransform([0.0, 0.0, PARK_Z - k])
                       for k, slot in enumerate(self._slots + [self._carton])}
        self._bin_sensor = self._add_sensor(builder, scene_graph, self.camera_config)
        self._conveyor_sensor = self._add_sensor(builder, scene_graph, cv.camera)
        self._diagram = builder.Build()
        self._context = self._diagram.CreateDefaultContext()
        self._scene_graph = scene_graph
        self._sg_context = scene_graph.GetMyMutableContextFromRoot(self._context)
        self._bin_ctx = self._bin_sensor.GetMyContextFromRoot(self._context)
        self._conv_ctx = self._conveyor_sensor.GetMyContextFromRoot(self._context)
        self.bin_camera = _pinhole(self.camera_config)
        self.conveyor_camera = _pinhole(cv.camera)
        self._bin_rays = np.ascontiguousarray(self.bin_camera.rays_B(), np.float32)  # float32: 0.2 um at 2 m
        self._conv_rays = self.conveyor_camera.rays_B()
        self._by_key: dict[object, int] = {}
        self._pose_port = scene_graph.get_source_pose_port(self._source)
        self._push_poses()

    @staticmethod
    def _default_pool(spec: BinSpec) -> int:
        try:
            smallest = min(l * w * h for l, w, h in spec.types())
        except ValueError:
            return 128
        return int(min(256, spec.volume // smallest + 1))

    @staticmethod
    def _perception(gi: GeometryInstance, label: int) -> GeometryInstance:
        props = PerceptionProperties()
        props.AddProperty("label", "id", RenderLabel(label))
        props.AddProperty("phong", "diffuse", Rgba(0.7, 0.55, 0.35, 1.0))
        gi.set_perception_properties(props)
        return gi

    def _anchor(self, scene_graph, name, shape, X_BG: RigidTransform, label) -> object:
        gi = self._perception(GeometryInstance(X_BG, shape, name), label)
        return scene_graph.RegisterAnchoredGeometry(self._source, gi)

    def _moving(self, scene_graph, name, label) -> _Slot:
        frame = scene_graph.RegisterFrame(self._source, GeometryFrame(name))
        gi = self._perception(GeometryInstance(RigidTransform(), Box(0.01, 0.01, 0.01), name), label)
        return _Slot(frame, scene_graph.RegisterGeometry(self._source, frame, gi))

    def _push_poses(self) -> None:
        poses = FramePoseVector()
        for frame, X in self._poses.items():
            poses.set_value(frame, X)
        self._pose_port.FixValue(self._sg_context, AbstractValue.Make(poses))

    def _show(self, slot: _Slot, size, X: RigidTransform, key) -> None:
        if slot.key is None or slot.key[0] != key[0]:
            self._scene_graph.ChangeShape(self._sg_context, self._source, slot.geometry,
                                          Box(*[float(v) for v in size]))
        self._poses[slot.frame] = X
        slot.key = key

    @staticmethod
    def _add_sensor(builder, scene_graph, config: CameraConfig) -> RgbdSensor:
        core = RenderCameraCore(RENDERER, CameraInfo(config.width, config.height, np.radians(config.fov_y_deg)),
                                ClippingRange(config.near_m, config.far_m), RigidTransform())
        sensor = builder.AddSystem(RgbdSensor(scene_graph.world_frame_id(), config.X_BC,
                                              DepthRenderCamera(core, DepthRange(config.near_m + 0.01, config.far_m - 0.01)),
                                              show_window=False))
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        return sensor

    # -- the bin ---------------------------------------------------------------------------
    def set_boxes(self, boxes: dict) -> None:
        """Show exactly these boxes: ``{key: (size_m (3,) along the box's own axes, X_WBox
        RigidTransform of its centre in the world)}``; any rotation.

        Boxes whose key, size and pose are unchanged are not touched; others take a pool slot.
        """
        if len(boxes) > len(self._slots):
            raise ValueError(f"{len(boxes)} boxes exceed the perception pool of {len(self._slots)}")
        for key in [k for k in self._by_key if k not in boxes]:
            self._park(self._by_key.pop(key))
        free = [i for i, s in enumerate(self._slots) if s.key is None]
        for key, (size, X) in boxes.items():
            sig = (tuple(np.round(np.asarray(size, float), 9)), tuple(np.round(X.GetAsMatrix34().ravel(), 9)))
            slot = self._by_key.get(key)
            if slot is None:
                slot = free.pop()
                self._by_key[key] = slot
            elif self._slots[slot].key == sig:
                continue
            self._show(self._slots[slot], size, self._X_BW @ X, sig)
        self._push_poses()

    def set_state(self, state: BinState) -> None:
        """Show the boxes of a bin state at their nominal poses."""
        boxes = {}
        for rec in state.items.values():
            size, centre = state.box_pose_m(rec)
            boxes[rec.item.id] = (size, self.X_WB @ RigidTransform(np.asarray(centre, float)))
        self.set_boxes(boxes)

    def _park(self, slot: int) -> None:
        s = self._slots[slot]
        self._poses[s.frame] = RigidTransform([0.0, 0.0, PARK_Z - slot])
        s.key = None

    def render_bin(self, boxes: dict | None = None) -> np.ndarray:
        """(height, width) float32 depth image (m) of the bin camera, after showing ``boxes``
        (``set_boxes``) when given."""
        if boxes is not None:
            self.set_boxes(boxes)
        img = self._bin_sensor.depth_image_32F_output_port().Eval(self._bin_ctx)
        return np.array(img.data, np.float32)[:, :, 0]

    def depth_to_heightmap(self, depth) -> np.ndarray:
        """(L, W) int32 heightmap (cells) from a bin-camera depth image."""
        L, W, _ = self.spec.size_cells
        return depth_to_heightmap(depth, self.bin_camera, (L, W), self.spec.cell_m, rays_B=self._bin_rays)

    def observe(self, depth) -> tuple[np.ndarray, np.ndarray]:
        """``(heightmap, observed)`` of a bin-camera depth image (see ``observe_heightmap``)."""
        L, W, _ = self.spec.size_cells
        return observe_heightmap(depth, self.bin_camera, (L, W), self.spec.cell_m, rays_B=self._bin_rays)

    def observe_cartons(self, depth, state: BinState, believed: dict | None = None, clearance_m: float = 0.0) -> dict:
        """``{id: CartonObservation}`` of ``state``'s cartons in a bin-camera depth image;
        ``believed``: ``{id: X_BC}`` in the bin frame (default: as their cells have them). See
        ``state_estimation.observe_cartons``."""
        return observe_cartons(depth, self.bin_camera, state, believed, rays_B=self._bin_rays, clearance_m=clearance_m)

    def tracker(self) -> HeightmapTracker:
        """A fresh ``HeightmapTracker`` for this bin (feed it ``observe(depth)`` frame by frame)."""
        L, W, _ = self.spec.size_cells
        return HeightmapTracker((L, W))

    def heightmap(self, state: BinState | None = None, noise: DepthNoise | None = None,
                  rng: np.random.Generator | None = None) -> np.ndarray:
        """Render (after showing ``state`` if given), add ``noise`` (seeded by ``rng``), convert."""
        if state is not None:
            self.set_state(state)
        depth = self.render_bin()
        if noise is not None:
            depth = noise.apply(depth, rng if rng is not None else np.random.default_rng(0))
        return self.depth_to_heightmap(depth)

    # -- the conveyor ----------------------------------------------------------------------
    @property
    def X_WP(self) -> RigidTransform:
        """The conveyor's pick frame in the world."""
        return self.X_WB @ self.conveyor.X_BP

    def carton_on_belt(self, size_m, yaw_rad: float = 0.0, offset_xy_m=(0.0, 0.0)) -> RigidTransform:
        """``X_WC``: a carton of ``size_m = (l, w, h)`` resting on the belt, its l along the pick
        frame's x turned by ``yaw_rad``, its centre shifted by ``offset_xy_m`` (pick frame)."""
        size = _carton_size(size_m)
        return self.X_WP @ RigidTransform(RotationMatrix.MakeZRotation(float(yaw_rad)),
                                          [float(offset_xy_m[0]), float(offset_xy_m[1]), size[2] / 2])

    def set_carton(self, size_m, X_WC: RigidTransform) -> None:
        """Put a carton of ``size_m = (l, w, h)`` (along its own axes) at ``X_WC`` (its centre)."""
        size = _carton_size(size_m)
        self._show(self._carton, size, self._X_BW @ X_WC, (tuple(np.round(size, 9)), None))
        self._push_poses()

    def render_conveyor(self) -> np.ndarray:
        """(height, width) float32 depth image (m) of the conveyor camera."""
        img = self._conveyor_sensor.depth_image_32F_output_port().Eval(self._conv_ctx)
        return np.array(img.data, np.float32)[:, :, 0]

    def estimate_carton(self, depth=None, noise: DepthNoise | None = None,
                        rng: np.random.Generator | None = None) -> CartonEstimate:
        """The carton's size and pose (``X_PC``, pick frame) from a conveyor depth image
        (rendered now when ``depth`` is None); ``X_WP @ estimate.X_PC`` is its world pose."""
        if depth is None:
            depth = self.render_conveyor()
            if noise is not None:
                depth = noise.apply(depth, rng if rng is not None else np.random.default_rng(0))
        depth = check_depth(depth, self.conveyor_camera)
        return estimate_carton(depth, self.conveyor_camera, self.conveyor.X_BP.GetAsMatrix4(), self.spec.cell_m,
                               rays_B=self._conv_rays, reach_m=self.conveyor.reach_m, keep_out_B=self._bin_outline)


def _carton_size(size_m) -> np.ndarray:
    size = np.asarray(size_m, float)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise ValueError(f"carton size must be three positive lengths (m), got {size_m!r}")
    return size
