"""``tamp eval srp`` end to end on two short sequences: the result keys, SRP's gains over the baselines, A*'s shortening, resuming."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tamp.cli import main

KEYS = {"arms", "mcts_success_rate", "mcts_success_by_utilization", "plan_len_mcts_mean", "plan_len_astar_mean",
        "astar_reduction", "stability_violations", "plan_time_s_median"}


def test_eval_srp_writes_the_documented_json_and_resumes(tmp_path, capsys):
    out = tmp_path / "srp.json"
    argv = ["eval", "srp", "--sequences", "2", "--length", "40", "--out", str(out)]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert set(res) == KEYS
    assert set(res["arms"]) == {"none", "unpack_heuristic", "srp_mcts", "srp"}
    for arm in res["arms"].values():
        assert set(arm) == {"utilization_mean", "ops_mean"}
    assert res["stability_violations"] == 0
    arms = res["arms"]
    # the paper's claims on these two sequences: SRP packs well beyond the policy alone and
    # beyond the unpack heuristic, with fewer operations than the heuristic
    assert arms["srp"]["utilization_mean"] >= arms["none"]["utilization_mean"] + 0.05
    assert arms["srp"]["utilization_mean"] > arms["unpack_heuristic"]["utilization_mean"]
    assert arms["srp"]["ops_mean"] < arms["unpack_heuristic"]["ops_mean"]
    assert res["mcts_success_rate"] >= 0.5
    assert out.with_suffix(".png").stat().st_size > 10_000
    journal = tmp_path / "srp.srp.jsonl"
    rows = [json.loads(line) for line in journal.read_text().splitlines()]
    assert [r["key"] for r in rows] == ["__config__", "seq0", "seq1"]
    # the summary is the per-sequence rows' figures, and A* shortens MCTS's plans, not only
    # keeps them (srp.py never lengthens a plan, so "A* <= MCTS" alone could not fail)
    seqs = [r["result"] for r in rows[1:]]
    for arm in arms:
        assert arms[arm]["utilization_mean"] == pytest.approx(np.mean([s[arm]["utilization"] for s in seqs]))
        assert arms[arm]["ops_mean"] == pytest.approx(np.mean([s[arm]["ops"] for s in seqs]))
    solved = [t for s in seqs for t in s["srp"]["triggers"] if t["success"]]
    assert len(solved) >= 3
    assert sum(t["len_final"] < t["len_mcts"] for t in solved) >= len(solved) // 2
    assert res["astar_reduction"] == pytest.approx(
        1 - np.mean([t["len_final"] for t in solved]) / np.mean([t["len_mcts"] for t in solved]))
    assert res["astar_reduction"] >= 0.1
    assert main(argv) == 0  # everything is in the journal: nothing is recomputed
    assert len(journal.read_text().splitlines()) == 3
    assert json.loads(out.read_text()) == res


def test_learned_policy_without_checkpoint_fails_clearly(tmp_path, monkeypatch, capsys):
    import tamp.policy.registry as registry

    monkeypatch.setattr(registry, "POLICIES", tmp_path)  # no checkpoint at all
    assert main(["eval", "srp", "--sequences", "1", "--policy", "learned"]) == 2
    err = capsys.readouterr().err
    assert "learned" in err and "no checkpoint for preset 'rs64'" in err


def test_bad_arm_is_named(capsys):
    assert main(["eval", "srp", "--sequences", "1", "--arms", "srp,magic"]) == 2
    assert "magic" in capsys.readouterr().err


def test_baseline_arms_alone_report_no_search_figures(tmp_path, capsys):
    out = tmp_path / "base.json"
    assert main(["eval", "srp", "--sequences", "1", "--length", "40", "--arms", "none,unpack_heuristic",
                 "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["mcts_success_rate"] is None and res["astar_reduction"] is None
    assert "MCTS success n/a" in capsys.readouterr().out
