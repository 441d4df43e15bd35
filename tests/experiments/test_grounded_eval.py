"""The grounded SRP evaluation (``tamp eval srp --ground``, tamp/experiments/grounded_eval.py):
the cell's loop with every op grounded, journaled per sequence."""
from __future__ import annotations

import json

import pytest

from tamp.experiments.grounded_eval import main


def test_grounded_eval_grounds_every_op_into_the_empty_bin_and_resumes(tmp_path):
    out = tmp_path / "srp_ground.json"
    # a generous budget: the wall-clock limit must not decide a test on a loaded machine
    argv = ["--sequences", "1", "--length", "4", "--policy", "hm", "--grounding-budget", "60", "--out", str(out)]
    assert main(argv) == 0
    result = json.loads(out.read_text())
    journal = out.with_name("srp_ground.srp_ground.jsonl")
    lines = journal.read_text().splitlines()
    row = json.loads(lines[1])["result"]
    # four cartons into an empty bin: each is one pick-and-place that grounds at the first try
    assert (row["attempts"], row["grounded"], row["items_packed"]) == (4, 4, 4)
    assert result["grounding_success"] == 1.0 and result["failure_reasons"] == {}
    assert result["ops_mean"] == {"pack": 4.0, "unpack": 0.0, "repack": 0.0}
    assert result["world_collisions"] == 0 and result["world_collapses"] == 0
    # the summary is the journal's row: robot time per packed carton, seconds each
    assert result["robot_time_per_item_s"] == pytest.approx(row["robot_time_s"] / 4)
    assert 2.0 < result["robot_time_per_item_s"] < 30.0
    # a rerun takes the finished sequence from the journal instead of planning it again
    assert main(argv) == 0
    assert journal.read_text().splitlines() == lines
    assert json.loads(out.read_text()) == result
