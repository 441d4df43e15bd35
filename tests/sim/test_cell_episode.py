"""The cell episode end to end on tiny settings: run folder, summary contract, the world's
figures, TAMP feedback (an op that does not ground is masked and recovered), the payload's
effect on tracking, the controls that show the world can fail (no stability rule: it
collapses; no pose estimate: placements are off), every rs64 footprint packed as it lies on
the belt, and the replay drawn by headless Chromium."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tamp.packing.sequences import write_sequence
from tamp.packing.spec import Item, preset
from tamp.packing.state import BinState

CARTONS = [Item(0, (30, 24, 18)), Item(1, (24, 18, 12)), Item(2, (18, 12, 24))]
BUDGET_S = 10.0  # a wall-clock grounding budget that machine load cannot decide


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    """``tamp demo --items FILE`` on three cartons (the CLI path, the run folder it writes)."""
    from tamp.cli import main

    root = tmp_path_factory.mktemp("demo")
    items = root / "cartons.json"
    write_sequence(CARTONS, items)
    assert main(["demo", "--items", str(items), "--policy", "hm", "--grounding-budget", str(BUDGET_S),
                 "--out", str(root / "run" / "summary.json")]) == 0
    return root / "run"


@pytest.fixture(scope="module")
def cell():
    from tamp.motion.cell import load_cell

    return load_cell("rs64")


def test_summary_has_exactly_the_contract_keys(run_folder):
    from tamp.sim.cell_episode import SUMMARY_KEYS

    summary = json.loads((run_folder / "summary.json").read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary["items_arrived"] == 3 and summary["items_packed"] == 3
    assert summary["ops"] == {"pack": 3, "unpack": 0, "repack": 0}
    assert summary["collisions"] == 0 and summary["collapses"] == 0
    volume = sum(it.volume for it in CARTONS) / preset("rs64").volume
    assert summary["utilization"] == pytest.approx(volume, abs=1e-4)
    # three pick-and-place motions of a UR10e-sized arm take seconds each
    assert 3.0 < summary["robot_time_s"] / 3 < 30.0
    assert summary["planning_time_s"] > 0.0


def test_run_folder_holds_states_plots_and_replay(run_folder):
    states = sorted((run_folder / "states").glob("*.json"))
    assert [p.name.split("_")[1] for p in states] == ["pack"] * 3
    last = BinState.from_json(states[-1].read_text())
    assert sorted(last.items) == [0, 1, 2]
    for png in ("utilization.png", "timeline.png"):
        assert (run_folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    html = (run_folder / "replay.html").read_text()
    assert "<html" in html.lower() and len(html) > 100_000
    # the recording animates the arm and the boxes, and draws the LBCP polygons
    assert "animation" in html.lower()


def test_world_figures_are_measured_and_small(run_folder):
    """The summary's world figures come from the world: the released cartons settled within a few
    mm of their plan, the belt poses were estimated, nothing collided or collapsed."""
    summary = json.loads((run_folder / "summary.json").read_text())
    details = json.loads((run_folder / "details.json").read_text())
    assert summary["world_collisions"] == summary["collisions"] == 0
    assert summary["world_collapses"] == summary["collapses"] == 0
    # a real carton never lands exactly on its plan (belt pose estimate, tracking, release drop)
    assert 0.0 < summary["placement_error_mm"]["median"] and summary["placement_error_mm"]["max"] < 5.0
    assert 0.0 < summary["pick_pose_error_mm"]["median"] and summary["pick_pose_error_mm"]["max"] < 5.0
    assert details["max_tilt_deg"] < 2.0
    assert details["perception_exact"] == 3
    assert all(op["settle"]["at_rest"] for op in details["ops"])
    assert [o["t0"] for o in details["ops"][1:]] == [o["t1"] for o in details["ops"][:-1]]


def test_an_op_that_does_not_ground_is_masked_and_recovered(cell):
    """The first grounding attempt is refused (as an unreachable pose would be): the policy's
    pick is masked, the next pick grounds, and the episode counts one failure, one recovery."""
    from tamp.motion.ground import GroundedOp, ground
    from tamp.packing.policies import heuristic
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    config = EpisodeConfig(simulate=False, cameras=False, record=False)
    episode = CellEpisode(cell, heuristic("hm"), config)
    tried = []

    def refuse_first(op, world, cfg):
        tried.append(op.placement)
        if len(tried) == 1:
            return GroundedOp(op, False, "unreachable", "refused by the test", plan_time_s=0.01)
        return ground(op, world, cfg)

    episode.ground_fn = refuse_first
    result = episode.run(CARTONS[:1])
    assert result.grounding_failures == 1 and result.recoveries == 1
    assert len(tried) == 2 and tried[0] != tried[1]
    placed = result.state.items[0].placement
    assert (placed.x, placed.y, placed.rotated) == (tried[1].x, tried[1].y, tried[1].rotated)


def test_an_op_out_of_planning_time_is_grounded_again_with_more_time(cell):
    from tamp.motion.ground import GroundedOp, ground
    from tamp.packing.policies import heuristic
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    config = EpisodeConfig(simulate=False, cameras=False, record=False, budget_retry_factor=2.0)
    episode = CellEpisode(cell, heuristic("hm"), config)
    calls = []

    def slow_first(op, world, cfg):
        calls.append((op.placement, cfg.budget_s))
        if len(calls) == 1:
            return GroundedOp(op, False, "budget_exceeded", "refused by the test", plan_time_s=cfg.budget_s)
        return ground(op, world, cfg)

    episode.ground_fn = slow_first
    result = episode.run(CARTONS[:1])
    # the same op again, with twice the budget, not a masked one
    assert calls[1] == (calls[0][0], 2 * calls[0][1])
    assert result.grounding_failures == 1 and result.recoveries == 1
    assert result.failure_reasons == {"budget_exceeded": 1}


def test_heavier_payload_needs_more_effort_and_is_still_tracked(cell):
    """The heaviest carton of the cell's density range is tracked within the effort limits; a
    carton twice as dense (19 kg, above the arm's rated payload) saturates the wrist and loses
    the trajectory, which the tracking figures show."""
    from tamp.motion.ground import World, ground
    from tamp.packing.state import Placement
    from tamp.planning.operations import Pack
    from tamp.sim.execution import CARTON_DENSITY_RANGE_KG_M3, ArmExecutor

    item = Item(0, (30, 30, 30))
    g = ground(Pack(item, Placement(0, 0, 0, 0, False)), World(cell, BinState(cell.spec)))
    assert g.ok, g.detail
    lightest, heaviest = CARTON_DENSITY_RANGE_KG_M3
    executions = {d: ArmExecutor(cell).execute(g, np.full(3, 0.3), density=d) for d in (lightest, heaviest, 700.0)}
    for d in (lightest, heaviest):
        assert executions[d].max_tracking_rad < 0.02
        assert executions[d].max_effort_ratio < 1.0
        assert np.abs(executions[d].q[-1] - g.q_end).max() < 0.01
    assert executions[heaviest].max_effort_ratio > executions[lightest].max_effort_ratio
    assert executions[700.0].max_effort_ratio == pytest.approx(1.0)
    assert executions[700.0].max_tracking_rad > 0.05


def test_grounding_sees_a_settled_carton_at_its_real_size_on_its_supports(cell):
    """The ceiling camera saw carton 0 settled 1.8 mm towards the next window and its top 3 mm high
    (a depth fit's error): grounding takes it at its real size (``carton_clearance_m`` shorter in
    l and w than its cells), where it was seen in x and y, at its cells' height; so the carton
    packed beside it grounds (at its cells' size it would reach 1.8 mm into the new window, within
    the carried box's 2 mm shrink and the descent's deviation from a straight line)."""
    from pydrake.math import RigidTransform

    from tamp.motion.ground import ground
    from tamp.packing.policies import heuristic
    from tamp.packing.state import Placement
    from tamp.perception.state_estimation import symbolic_poses
    from tamp.planning.operations import Pack
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    config = EpisodeConfig(simulate=False, cameras=False, record=False, grounding_budget_s=BUDGET_S)
    episode = CellEpisode(cell, heuristic("hm"), config)
    state = BinState(episode.spec)
    state.place(Item(0, (12, 24, 24)), 0, 0, False)
    X_cells = cell.X_WBin @ symbolic_poses(state)[0]
    X_seen = RigidTransform(X_cells.rotation(), X_cells.translation() + [0.0018, 0.0, 0.003])
    world = episode._world(state, {}, cell.q_home, {0: X_seen})
    box = world.observed["bin:0"]
    np.testing.assert_allclose(box.size, [0.12 - config.carton_clearance_m, 0.24 - config.carton_clearance_m, 0.24])
    np.testing.assert_allclose(box.X_WB.translation(), X_cells.translation() + [0.0018, 0.0, 0.0], atol=1e-9)
    item = Item(1, (24, 24, 24))
    mask, z = state.validate(item, [12], [0], [False])
    assert mask[0] and z[0] == 0
    g = ground(Pack(item, Placement(1, 12, 0, 0, False), "conveyor"), world, episode.grounding)
    assert g.ok, (g.reason, g.detail)


class HighestFirst:
    """A test policy that puts a carton as high as the mask allows (on top of what is there)."""

    def select(self, state, item, cands, mask):
        _, z = state.validate(item, cands.x, cands.y, cands.rotated)
        return int(np.flatnonzero(mask)[np.argmax(z[mask])])

    def value(self, state, item):
        return float(state.utilization)


PILLAR_THEN_SLAB = [Item(0, (12, 12, 24)), Item(1, (30, 30, 6))]


@pytest.mark.parametrize("stability", [True, False])
def test_without_the_stability_rule_the_world_collapses(cell, stability):
    """A slab put on top of a narrow pillar overhangs it: the LBCP rule keeps it off the pillar,
    and with the rule off (every fitting placement allowed) the world shows it falling."""
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    config = EpisodeConfig(simulate=False, record=False, grounding_budget_s=BUDGET_S, stability=stability, seed=2)
    result = CellEpisode(cell, HighestFirst(), config).run(PILLAR_THEN_SLAB)
    summary = result.summary()
    assert summary["items_packed"] == 2
    if stability:
        assert result.state.items[1].placement.z == 0 and summary["world_collapses"] == 0
    else:
        assert result.state.items[1].placement.z == 24 and summary["world_collapses"] >= 1


@pytest.mark.parametrize("estimate", [True, False])
def test_without_the_pose_estimate_placements_are_off(cell, estimate):
    """Cartons arrive turned and shifted on the belt: grasped at the camera's estimate they land
    within a few mm of the plan; grasped at the nominal belt pose they land off by the belt error,
    and the ceiling camera re-registers them."""
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    config = EpisodeConfig(simulate=False, record=False, grounding_budget_s=BUDGET_S, estimate_pose=estimate, seed=4)
    summary = CellEpisode(cell, HighestFirst(), config).run(CARTONS).summary()
    if estimate:
        assert summary["placement_error_mm"]["max"] < 5.0
        assert summary["state_corrections"] == 0  # nothing settled off: the ceiling camera sees no error
    else:
        # off by more than the half-cell tolerance, and the ceiling camera catches it
        assert summary["placement_error_mm"]["max"] > 5.0
        assert summary["state_corrections"] >= 1


def test_every_rs64_footprint_is_packed_as_it_lies(cell):
    """Each of rs64's 16 footprints (l < w ones included) arrives turned on the belt, is grasped at
    its estimated pose and lands within a few mm and a degree of its plan."""
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    sides = (12, 18, 24, 30)
    items = [Item(n, (l, w, 12)) for n, (l, w) in enumerate((l, w) for l in sides for w in sides)]
    from tamp.packing.policies import heuristic

    config = EpisodeConfig(simulate=False, record=False, grounding_budget_s=BUDGET_S, seed=6)
    result = CellEpisode(cell, heuristic("hm"), config).run(items)
    summary = result.summary()
    assert summary["items_packed"] == 16, result.stop_reason
    assert summary["placement_error_mm"]["max"] < 5.0 and summary["placement_error_deg"]["max"] < 1.0
    assert summary["world_collisions"] == 0 and summary["world_collapses"] == 0


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium is not installed (CI installs Debian's chromium)")
def test_replay_is_drawn_in_headless_chromium(run_folder, tmp_path):
    import cv2

    shot = tmp_path / "replay.png"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           "--window-size=800,600", "--virtual-time-budget=5000", f"--screenshot={shot}",
           (run_folder / "replay.html").resolve().as_uri()]
    subprocess.run(cmd, check=True, timeout=120, capture_output=True, env=dict(os.environ, HOME=str(tmp_path)))
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[:2] == (600, 800)
    assert float(image.std()) > 10.0  # not a blank page
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    # coloured cartons, LBCP polygons and the orange suction cup: the background is grey
    assert np.mean(hsv[:, :, 1] > 100) > 0.002


def test_search_places_arriving_cartons_and_needs_the_learned_policy(cell, tmp_path):
    """``EpisodeConfig.search``: the first carton goes where ``RolloutSearch`` puts it on the
    empty bin (same seed), and a heuristic policy is refused by name."""
    from tamp.packing.ems import candidates, stable_mask
    from tamp.packing.policies import heuristic
    from tamp.policy import LearnedPolicy
    from tamp.policy.checkpoint import save_policy
    from tamp.policy.model import ModelConfig, PackingTransformer
    from tamp.policy.search import RolloutSearch
    from tamp.sim.cell_episode import CellEpisode, EpisodeConfig

    import torch

    torch.manual_seed(0)
    save_policy(tmp_path / "pol", PackingTransformer(ModelConfig(embed=32, blocks=1)), {"preset": "rs64", "k": 32})
    policy = LearnedPolicy.load(tmp_path / "pol")
    config = EpisodeConfig(simulate=False, cameras=False, record=False, search=(3, 2, 1), seed=0)
    result = CellEpisode(cell, policy, config).run(CARTONS[:1])
    empty = BinState(cell.spec)
    c = candidates(empty, CARTONS[0], config.k)
    m = stable_mask(empty, CARTONS[0], c)
    a = RolloutSearch(policy, 3, 2, 1, seed=0).select(empty, CARTONS[0], c, m)
    assert a != policy.select(empty, CARTONS[0], c, m)  # so the test tells the search from the actor
    placed = result.state.items[0].placement
    assert (placed.x, placed.y, placed.rotated) == (c.x[a], c.y[a], c.rotated[a])
    with pytest.raises(ValueError, match="needs the learned policy, not 'hm'"):
        CellEpisode(cell, heuristic("hm"), config)
