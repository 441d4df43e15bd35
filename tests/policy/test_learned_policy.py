"""LearnedPolicy: only masked actions, critic values, item ranking, and the eval command."""
import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from tamp.experiments import policy_eval
from tamp.packing import BinState, Item, candidates, preset, stable_mask
from tamp.packing.episode import pack_sequence
from tamp.packing.policies import Policy
from tamp.packing import sequences as seqs
from tamp.packing.sequences import TEST_SEED, generate_sequence
from tamp.policy import LearnedPolicy
from tamp.policy.checkpoint import save_policy
from tamp.policy.model import ModelConfig, PackingTransformer

RS10 = preset("rs64")


@pytest.fixture
def checkpoint(tmp_path):
    save_policy(tmp_path / "pol", PackingTransformer(ModelConfig(embed=32, blocks=1)), {"preset": "rs64", "k": 32,
                                                                                        "env_steps": 0})
    return tmp_path / "pol"


@pytest.mark.parametrize("sample", [False, True])
def test_learned_policy_only_picks_masked_actions(checkpoint, sample):
    policy = LearnedPolicy.load(checkpoint, sample=sample, seed=1)
    assert isinstance(policy, Policy)
    picks = 0
    for seq in seqs.test_sequences(RS10, 3, 40):
        state = BinState(RS10)
        for item in seq:
            c = candidates(state, item)  # k = 80: more slots than in training
            m = stable_mask(state, item, c)
            if not m.any():
                break
            a = policy.select(state, item, c, m)
            assert m[a]
            state.place(item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]))  # check=True re-validates
            picks += 1
    assert picks >= 20
    with pytest.raises(ValueError, match="no stable candidate"):
        policy.select(state, item, c, np.zeros_like(m))


def test_load_runs_decisions_on_one_thread_unless_told_otherwise(checkpoint):
    import torch

    torch.set_num_threads(2)
    LearnedPolicy.load(checkpoint, threads=None)
    assert torch.get_num_threads() == 2
    LearnedPolicy.load(checkpoint)
    assert torch.get_num_threads() == 1


def test_value_and_rank_items(checkpoint):
    policy = LearnedPolicy.load(checkpoint)
    res = pack_sequence(RS10, generate_sequence(RS10, 6, 4), policy)
    state = res.state
    blocked = Item(99, (30, 30, 60))  # too tall for any stable slot in a non-empty bin
    items = [Item(100, (12, 12, 12)), blocked, Item(101, (30, 30, 12)), Item(102, (18, 24, 30))]
    values = policy.item_values(state, items)
    assert values[1] == -np.inf and np.isfinite(values[[0, 2, 3]]).all()
    order = policy.rank_items(state, items)
    assert sorted(order) == [0, 1, 2, 3] and order[-1] == 1
    assert values[order[0]] == max(values)
    assert policy.value(state, items[0]) == pytest.approx(values[0], abs=1e-6)
    # a blocked item: the bin's value for what comes next, not the bare utilisation
    assert policy.value(state, blocked) == policy.terminal_value(state, blocked) == policy.value(state, None)
    assert abs(policy.value(state, blocked) - state.utilization) > 1e-4
    assert LearnedPolicy.load(checkpoint, terminal="utilization").value(state, blocked) == state.utilization


def test_terminal_values_by_their_definitions(checkpoint):
    """Each terminal critic against its definition, from per-type values computed one by one."""
    policy = LearnedPolicy.load(checkpoint)
    state = pack_sequence(RS10, generate_sequence(RS10, 10, 7), policy).state
    u = state.utilization
    # rs64's 64 types up to an l/w swap (same placements): 16 with l = w, 24 pairs counted twice
    unique = sorted({(min(l, w), max(l, w), h) for l, w, h in RS10.types()})
    p = np.array([1 if l == w else 2 for l, w, _ in unique]) / 64
    v = np.array([policy.value(state, Item(0, d)) for d in unique]) - u
    fits = np.array([policy.item_values(state, [Item(0, d)])[0] > -np.inf for d in unique])
    assert 0 < fits.sum() < len(unique) and p.sum() == pytest.approx(1)
    arrivals = policy.terminal_value(state)
    fit_mean = LearnedPolicy.load(checkpoint, terminal="fit-mean").terminal_value(state)
    assert arrivals == pytest.approx(u + np.dot(p[fits], v[fits]), abs=1e-5)  # a blocked type adds 0
    assert fit_mean == pytest.approx(u + np.dot(p[fits], v[fits]) / p[fits].sum(), abs=1e-5)
    blocked = Item(99, (30, 30, 60))
    unmasked = LearnedPolicy.load(checkpoint, terminal="unmasked")
    assert unmasked.terminal_value(state) == u
    assert abs(unmasked.terminal_value(state, blocked) - u) > 1e-4
    with pytest.raises(ValueError, match="'mean'"):
        LearnedPolicy.load(checkpoint, terminal="mean")


def test_eval_command_json_and_lookahead(checkpoint, tmp_path):
    assert generate_sequence(RS10, 150, TEST_SEED + 2) == seqs.test_sequences(RS10, 3)[2]
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    policy_eval.configure(p)
    rows = {}
    for pol, la in [("learned", 1), ("learned", 3), ("dbl", 1), ("dbl", 2)]:
        out = tmp_path / f"{pol}{la}.json"
        args = p.parse_args(["--policy", pol, "--sequences", "3", "--lookahead", str(la), "--checkpoint",
                             str(checkpoint), "--out", str(out)])
        rows[pol, la] = policy_eval.run(args)
        assert (tmp_path / f"{pol}{la}.{pol}-k{la}.jsonl").exists()  # resumable journal
    for r in rows.values():
        assert {"policy", "preset", "sequences", "utilization_mean", "utilization_std", "items_mean",
                "decision_ms_median"} <= set(r)
        assert 0.2 < r["utilization_mean"] < 1 and r["sequences"] == 3 and r["decision_ms_median"] > 0
    # dbl with lookahead 2 never packs fewer items: a blocked item no longer ends the episode
    assert rows["dbl", 2]["items_mean"] >= rows["dbl", 1]["items_mean"]
    json.dumps(rows[("learned", 1)])
    rec = p.parse_args(["--policy", "learned", "--sequences", "3", "--checkpoint", str(checkpoint), "--out",
                        str(tmp_path / "learned1.json"), "--record-in-card"])
    policy_eval.run(rec)  # every row comes from the journal
    card = json.loads(checkpoint.with_suffix(".json").read_text())
    assert card["test_evaluation"]["lookahead_1"]["utilization_mean"] == rows["learned", 1]["utilization_mean"]
    bad = p.parse_args(["--policy", "learned", "--checkpoint", str(tmp_path / "none"), "--sequences", "1"])
    with pytest.raises(ValueError, match="does not exist"):
        policy_eval.run(bad)
