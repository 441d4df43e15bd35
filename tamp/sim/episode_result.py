"""What one cell episode reports: a record per executed op and the episode's totals.

Every figure about the physical outcome (collisions, collapses, placement and pick errors,
tilt) is measured in the world (``tamp.sim.world``), never read back from the plan.
``EpisodeResult.summary()`` is the run folder's ``summary.json`` (exactly ``SUMMARY_KEYS``);
``details()`` is ``details.json``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from tamp.packing.state import BinState

from .measure import distribution

SUMMARY_KEYS = ("preset", "items_arrived", "items_packed", "utilization", "ops", "robot_time_s",
                "planning_time_s", "grounding_failures", "recoveries", "collisions", "collapses",
                "world_collisions", "world_collapses", "placement_error_mm", "placement_error_deg",
                "pick_pose_error_mm", "pick_pose_error_deg", "release_drop_mm", "state_corrections",
                "cartons_per_robot_minute", "robot_time_by_kind_s")


@dataclass
class OpRecord:
    """One executed op: kind, item, robot time window [t0, t1] s, its planning seconds, the
    utilisation after it, arm tracking, the planned trajectory's densest check spacing, and
    what the world says of it: the carried carton's worst tilt along the executed carry, segments whose executed motion touched what it should not, cartons that
    collapsed, the released carton's placement error and drop (how far its bottom fell from where the
    cup let it go to where it settled), the camera's view of the bin."""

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
    max_tilt_deg: float
    check_spacing_mm: float
    collisions: list
    collapsed: list
    placement_error_mm: float
    placement_error_deg: float
    release_drop_mm: float = 0.0
    settle: dict = field(default_factory=dict)
    heightmap: dict = field(default_factory=dict)
    corrections: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"index": self.index, "kind": self.kind, "item": self.item, "t0": round(self.t0, 3),
                "t1": round(self.t1, 3), "plan_time_s": round(self.plan_time_s, 4),
                "utilization": round(self.utilization, 4), "tracking_rad": round(self.tracking_rad, 5),
                "tip_error_mm": round(1e3 * self.tip_error_m, 3), "effort_ratio": round(self.effort_ratio, 3),
                "max_tilt_deg": round(self.max_tilt_deg, 3), "check_spacing_mm": round(self.check_spacing_mm, 2),
                "collisions": self.collisions,
                "collapsed": self.collapsed, "placement_error_mm": round(self.placement_error_mm, 3),
                "placement_error_deg": round(self.placement_error_deg, 3),
                "release_drop_mm": round(self.release_drop_mm, 3), "settle": self.settle,
                "heightmap": self.heightmap, "corrections": self.corrections}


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
    refusals: list = field(default_factory=list)       # every grounding failure: op, item, placement, reason, detail
    srp_calls: int = 0
    srp_failures: int = 0
    perception: list = field(default_factory=list)      # one record per arriving carton
    true_volume_m3: dict = field(default_factory=dict)  # item id -> the carton's real volume
    collapsed: set = field(default_factory=set)         # world cartons that collapsed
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
        collisions = sum(bool(r.collisions) for r in self.ops)
        placed = [r for r in self.ops if r.kind != "unpack"]
        return {"preset": self.preset, "items_arrived": self.items_arrived, "items_packed": len(self.state.items),
                "utilization": round(float(self.state.utilization), 4), "ops": counts,
                "robot_time_s": round(self.robot_time_s, 3), "planning_time_s": round(self.planning_time_s, 3),
                "grounding_failures": self.grounding_failures, "recoveries": self.recoveries,
                "collisions": collisions, "collapses": len(self.collapsed),
                "world_collisions": collisions, "world_collapses": len(self.collapsed),
                "placement_error_mm": distribution(r.placement_error_mm for r in placed),
                "placement_error_deg": distribution(r.placement_error_deg for r in placed),
                "pick_pose_error_mm": distribution(p["pose_error_mm"] for p in self.perception),
                "pick_pose_error_deg": distribution(p["pose_error_deg"] for p in self.perception),
                "release_drop_mm": distribution(r.release_drop_mm for r in self.ops),
                "state_corrections": sum(len(r.corrections) for r in self.ops),
                "cartons_per_robot_minute": round(60.0 * len(self.state.items) / self.robot_time_s, 3)
                if self.robot_time_s > 0 else 0.0,
                "robot_time_by_kind_s": {k: round(sum((r.t1 - r.t0 for r in self.ops if r.kind == k), 0.0), 3) for k in counts}}

    def details(self) -> dict:
        """Everything else worth keeping (written beside the summary)."""
        spec = self.state.spec
        bin_m3 = spec.volume * spec.cell_m ** 3
        return {"stop_reason": self.stop_reason, "wall_s": round(self.wall_s, 2), "warm_up_s": round(self.warm_up_s, 2),
                "grounded_ops": self.grounded_ops,
                "unrecovered_decisions": self.unrecovered, "srp_calls": self.srp_calls,
                "srp_failures": self.srp_failures, "failure_reasons": self.failure_reasons,
                "grounding_refusals": self.refusals,
                "max_tracking_rad": max((r.tracking_rad for r in self.ops), default=0.0),
                "max_tip_error_mm": 1e3 * max((r.tip_error_m for r in self.ops), default=0.0),
                "max_effort_ratio": max((r.effort_ratio for r in self.ops), default=0.0),
                "max_tilt_deg": max((r.max_tilt_deg for r in self.ops), default=0.0),
                "max_check_spacing_mm": max((r.check_spacing_mm for r in self.ops), default=0.0),
                "perception_exact": sum(p["exact"] for p in self.perception),
                "utilization_true_volume": round(sum(self.true_volume_m3.get(i, 0.0) for i in self.state.items)
                                                 / bin_m3, 4),
                "world_settle_wall_s": round(sum(r.settle.get("wall_s", 0.0) for r in self.ops), 2),
                "heightmap_inconsistent_ops": sum(not r.heightmap.get("consistent", True) for r in self.ops),
                "collapsed_cartons": sorted(self.collapsed),
                "ops": [r.to_dict() for r in self.ops], "perception": self.perception}
