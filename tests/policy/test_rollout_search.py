"""Decision-time rollout search over the learned actor: admitted actions only, among the actor's
top M, reproducible by seed, and refused where it would not mean what it says."""
import argparse
from pathlib import Path

import numpy as np
import pytest
import torch

from tamp.experiments import policy_eval
from tamp.packing import BinState, candidates, preset, stable_mask
from tamp.packing.sequences import generate_sequence
from tamp.policy import LearnedPolicy
from tamp.policy.checkpoint import save_policy
from tamp.policy.model import ModelConfig, PackingTransformer
from tamp.policy.search import RolloutSearch

SPEC = preset("rs64").with_cell(0.06)


@pytest.fixture
def actor(tmp_path):
    save_policy(tmp_path / "pol", PackingTransformer(ModelConfig(embed=32, blocks=1)), {"preset": "rs64", "k": 32})
    return LearnedPolicy.load(tmp_path / "pol")


def _decisions(policy, seed=3, n=12):
    """(state, item, candidates, mask, action) along one sequence packed by ``policy``."""
    state, out = BinState(SPEC), []
    for item in generate_sequence(SPEC, n, seed):
        c = candidates(state, item, 32)
        m = stable_mask(state, item, c)
        if not m.any():
            break
        a = policy.select(state, item, c, m)
        out.append((state.copy(), item, c, m, a))
        state.place(item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]))  # check=True re-validates
    return out


def test_one_action_is_the_actor(actor):
    search = RolloutSearch(actor, actions=1, rollouts=2, horizon=2)
    for state, item, c, m, a in _decisions(actor):
        assert search.select(state, item, c, m) == a


@pytest.mark.parametrize("horizon", [0, 2])
def test_search_picks_an_admitted_top_action_reproducibly(actor, horizon):
    a1 = RolloutSearch(actor, actions=3, rollouts=3, horizon=horizon, seed=5)
    a2 = RolloutSearch(actor, actions=3, rollouts=3, horizon=horizon, seed=5)
    picks = _decisions(a1)
    assert len(picks) >= 6
    for state, item, c, m, a in picks:
        assert m[a]
        with torch.inference_mode():
            logits = actor.model(*LearnedPolicy._batch(SPEC, [(c, item, m)]))[0][0].numpy()
        admitted = np.flatnonzero(m[:logits.shape[0]])
        top3 = admitted[np.argsort(-logits[admitted], kind="stable")][:3]
        assert a in top3
    assert [p[4] for p in _decisions(a2)] == [p[4] for p in picks]
    state, item, c, m, _ = picks[-1]
    with pytest.raises(ValueError, match="no stable candidate"):
        a1.select(state, item, c, np.zeros_like(m))
    assert a1.value(state, item) == actor.value(state, item)


@pytest.mark.parametrize("kw", [{"actions": 0}, {"rollouts": 0}, {"horizon": -1}, {"actions": 1.5}])
def test_bad_search_sizes_are_named(actor, kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        RolloutSearch(actor, **kw)


def test_eval_search_option(actor, tmp_path):
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    policy_eval.configure(p)
    ckpt = str(tmp_path / "pol")
    for bad, msg in [(["--search", "4,8"], "three integers"), (["--search", "0,8,3"], ">= 1"),
                     (["--search", "2,2,1", "--policy", "dbl"], "needs --policy learned"),
                     (["--search", "2,2,1", "--lookahead", "2"], "lookahead-1")]:
        with pytest.raises(ValueError, match=msg):
            policy_eval.run(p.parse_args(["--sequences", "1", "--checkpoint", ckpt, *bad]))
    out = policy_eval.run(p.parse_args(["--sequences", "2", "--length", "30", "--checkpoint", ckpt, "--search",
                                        "2,2,1", "--out", str(tmp_path / "s.json")]))
    assert out["search"] == [2, 2, 1] and 0.1 < out["utilization_mean"] < 1
    assert (tmp_path / "s.learned-k1-search2_2_1.jsonl").exists()  # its own resumable journal


def test_symbolic_srp_eval_refuses_search():
    from tamp.experiments import srp_eval

    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    srp_eval.configure(p)
    with pytest.raises(ValueError, match="add --ground"):
        srp_eval.run(p.parse_args(["--search", "4,8,3", "--sequences", "1"]))


def test_search_needs_the_learned_policy():
    from tamp.packing.policies import heuristic

    with pytest.raises(ValueError, match="needs the learned policy, not 'dbl'"):
        RolloutSearch(heuristic("dbl"))
