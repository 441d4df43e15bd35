"""``tamp eval srp --ground`` (tamp/experiments/grounded_eval.py): the cell's loop with every op grounded, journaled per sequence."""
from __future__ import annotations

import json

from tamp.cli import main


def test_grounded_srp_eval_reports_grounding_and_resumes(tmp_path):
    out = tmp_path / "srp_ground.json"
    argv = ["eval", "srp", "--ground", "--sequences", "1", "--length", "4", "--policy", "hm", "--out", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    assert result["sequences"] == 1
    assert 0.5 <= result["grounding_success"] <= 1.0
    assert result["items_packed_mean"] == 4.0 and result["collisions"] == 0
    # four conveyor-to-bin motions: seconds of robot time each, less planning than motion
    assert 2.0 < result["robot_time_per_item_s"] < 30.0
    assert result["planning_time_per_item_s"] < result["robot_time_per_item_s"]
    journal = out.with_name("srp_ground.srp_ground.jsonl")
    lines = journal.read_text().splitlines()
    # a rerun takes the finished sequence from the journal instead of planning it again
    assert main(argv) == 0
    assert journal.read_text().splitlines() == lines
    assert json.loads(out.read_text())["robot_time_per_item_s"] == result["robot_time_per_item_s"]
