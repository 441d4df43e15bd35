"""Cell scenario files (``robot_models/scenarios/<preset>.yaml``): parsing and validation.

A scenario is data: which arm and fixtures to load, where each is welded in the world, and
which named frames are the bin, the conveyor pick point, the staging slots and the camera.
:func:`load_scenario` returns a checked :class:`Scenario` or raises ``ValueError`` naming
the file and the bad entry. No Drake here; :mod:`tamp.motion.cell` builds the diagram.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .kinematics import UR10E, ArmDH

MODELS_DIR = Path(__file__).resolve().parents[2] / "robot_models"
SCENARIOS_DIR = MODELS_DIR / "scenarios"


@dataclass(frozen=True)
class Pose:
    """A rigid pose: ``xyz`` metres, ``rpy_deg`` roll/pitch/yaw degrees (fixed axes)."""

    xyz: tuple[float, float, float]
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Fixture:
    name: str
    file: Path
    X_W: Pose


@dataclass(frozen=True)
class FrameRef:
    """A frame of a fixture, by fixture name and frame name."""

    fixture: str
    frame: str


@dataclass(frozen=True)
class Scenario:
    """One cell layout.

    Fields:
        name, preset:   layout name and the ``BinSpec`` preset it serves.
        path:           the file it came from.
        robot_file:     arm URDF; ``limits_file``: its velocity/acceleration limits (YAML).
        base_frame, tool_frame: frame names in the arm model.
        mount:          fixture frame the arm's base is welded to.
        nominal_q:      (6,) rad, the IK branch the home configuration follows.
        home_tool_xyz:  (3,) m, tool-tip position of the home configuration (tool down).
        fixtures:       the fixtures, each welded to the world at ``X_W``.
        bin, conveyor, camera: frame references; ``staging``: one frame per staging slot.
    """

    name: str
    preset: str
    path: Path
    robot_file: Path
    limits_file: Path
    base_frame: str
    tool_frame: str
    mount: FrameRef
    nominal_q: tuple[float, ...]
    home_tool_xyz: tuple[float, float, float]
    fixtures: tuple[Fixture, ...]
    bin: FrameRef
    conveyor: FrameRef
    staging: tuple[FrameRef, ...]
    camera: FrameRef


def scenario_path(name_or_path) -> Path:
    """A preset name maps to ``robot_models/scenarios/<name>.yaml``; anything with a suffix is a path."""
    p = Path(name_or_path)
    return p if p.suffix else SCENARIOS_DIR / f"{p.name}.yaml"


def load_scenario(name_or_path) -> Scenario:
    """Parse and check a scenario file (a preset name or a path); ValueError on any problem."""
    path = scenario_path(name_or_path)
    if not path.is_file():
        known = sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml"))
        raise ValueError(f"scenario file {path} does not exist (known scenarios: {', '.join(known)})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"scenario file {path} is not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ValueError(f"scenario file {path}: expected a mapping at the top level, got {type(data).__name__}")
    return _parse(data, path)


def _parse(d: dict, path: Path) -> Scenario:
    def need(mapping, key, where):
        if not isinstance(mapping, dict) or key not in mapping:
            raise ValueError(f"scenario file {path}: missing '{key}' in {where}")
        return mapping[key]

    def vec(value, n, where):
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ValueError(f"scenario file {path}: {where} must be a list of {n} numbers, got {value!r}")
        try:
            out = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(f"scenario file {path}: {where} must be numbers, got {value!r}") from None
        if not all(math.isfinite(v) for v in out):
            raise ValueError(f"scenario file {path}: {where} must be finite, got {value!r}")
        return out

    def pose(value, where):
        if not isinstance(value, dict):
            raise ValueError(f"scenario file {path}: {where} must be a mapping with xyz (and rpy_deg), got {value!r}")
        unknown = set(value) - {"xyz", "rpy_deg"}
        if unknown:
            raise ValueError(f"scenario file {path}: {where} has unknown keys {sorted(unknown)}")
        return Pose(vec(need(value, "xyz", where), 3, f"{where}.xyz"),
                    vec(value.get("rpy_deg", [0, 0, 0]), 3, f"{where}.rpy_deg"))

    def model_file(value, where):
        if not isinstance(value, str) or not value:
            raise ValueError(f"scenario file {path}: {where} must be a file path, got {value!r}")
        f = (MODELS_DIR / value).resolve()
        if not f.is_file():
            raise ValueError(f"scenario file {path}: {where} {value!r} does not exist under robot_models/")
        return f

    def frame_ref(value, where, names):
        fixture = need(value, "fixture", where)
        if fixture not in names:
            raise ValueError(f"scenario file {path}: {where}.fixture {fixture!r} is not a fixture "
                             f"(fixtures: {', '.join(sorted(names))})")
        return FrameRef(str(fixture), str(need(value, "frame", where)))

    robot = need(d, "robot", "the top level")
    fixtures_raw = need(d, "fixtures", "the top level")
    if not isinstance(fixtures_raw, list) or not fixtures_raw:
        raise ValueError(f"scenario file {path}: 'fixtures' must be a non-empty list")
    fixtures = []
    for k, f in enumerate(fixtures_raw):
        where = f"fixtures[{k}]"
        fixtures.append(Fixture(str(need(f, "name", where)), model_file(need(f, "file", where), f"{where}.file"),
                                pose(need(f, "X_W", where), f"{where}.X_W")))
    names = {f.name for f in fixtures}
    if len(names) != len(fixtures):
        raise ValueError(f"scenario file {path}: fixture names must be unique")
    staging = need(d, "staging", "the top level")
    slot_frames = need(staging, "frames", "staging")
    if not isinstance(slot_frames, list) or not slot_frames:
        raise ValueError(f"scenario file {path}: staging.frames must be a non-empty list of frame names")
    staging_fixture = frame_ref({"fixture": need(staging, "fixture", "staging"), "frame": ""}, "staging", names).fixture
    nominal = vec(need(robot, "nominal_q_deg", "robot"), 6, "robot.nominal_q_deg")
    return Scenario(
        name=str(need(d, "name", "the top level")), preset=str(need(d, "preset", "the top level")), path=path,
        robot_file=model_file(need(robot, "file", "robot"), "robot.file"),
        limits_file=model_file(need(robot, "limits", "robot"), "robot.limits"),
        base_frame=str(need(robot, "base_frame", "robot")), tool_frame=str(need(robot, "tool_frame", "robot")),
        mount=frame_ref(need(robot, "mount", "robot"), "robot.mount", names),
        nominal_q=tuple(np.radians(nominal)), home_tool_xyz=vec(need(robot, "home_tool_xyz", "robot"), 3,
                                                                "robot.home_tool_xyz"),
        fixtures=tuple(fixtures),
        bin=frame_ref(need(d, "bin", "the top level"), "bin", names),
        conveyor=frame_ref(need(d, "conveyor", "the top level"), "conveyor", names),
        staging=tuple(FrameRef(staging_fixture, str(s)) for s in slot_frames),
        camera=frame_ref(need(d, "camera", "the top level"), "camera", names),
    )


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, each (6,): positions rad, velocity rad/s, acceleration rad/s^2."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def load_accelerations(path: Path, joint_names: list[str]) -> np.ndarray:
    """Acceleration limits (6,) from a limits YAML whose joint order must match the model."""
    try:
        d = yaml.safe_load(Path(path).read_text())
        names, acc = list(d["joint_names"]), np.asarray(d["acceleration_rad_s2"], float)
    except (yaml.YAMLError, KeyError, TypeError) as e:
        raise ValueError(f"joint limits file {path} is malformed: {e!r}") from None
    if names != list(joint_names) or acc.shape != (len(joint_names),) or not np.all(acc > 0):
        raise ValueError(f"joint limits file {path}: joints {names} / accelerations {acc.tolist()} do not match "
                         f"the arm's joints {list(joint_names)} with positive limits")
    return acc


def load_dh(path: Path) -> ArmDH:
    """The arm's DH lengths (``ArmDH``) from a limits YAML's ``dh_m`` mapping (d1 a2 a3 d4 d5 d6,
    metres); ``UR10E`` when the file has none."""
    try:
        dh = yaml.safe_load(Path(path).read_text()).get("dh_m")
        return UR10E if dh is None else ArmDH(**{k: float(dh[k]) for k in ("d1", "a2", "a3", "d4", "d5", "d6")})
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as e:
        raise ValueError(f"joint limits file {path}: dh_m must map d1, a2, a3, d4, d5, d6 to lengths in m ({e!r})") \
            from None
