"""LearnedPolicy remembers network outputs per state: the values and decisions stay those of the
uncached computation (candidates per item, one forward pass), bit for bit."""
import numpy as np
import pytest
import torch

from tamp.packing import BinState, Item, candidates, preset
from tamp.packing.ems import stable_rows, stable_rows_of
from tamp.packing.sequences import generate_sequence
from tamp.planning.mcts import MCTSConfig, mcts_search
from tamp.planning.rollout import place_with_policy
from tamp.policy import LearnedPolicy
from tamp.policy.checkpoint import save_policy
from tamp.policy.learned import state_key
from tamp.policy.model import ModelConfig, PackingTransformer

RS64 = preset("rs64")


@pytest.fixture
def checkpoint(tmp_path):
    torch.manual_seed(3)
    save_policy(tmp_path / "pol", PackingTransformer(ModelConfig(embed=32, blocks=1)), {"preset": "rs64", "k": 32})
    return tmp_path / "pol"


def bins(policy, seeds=(0, 1, 2), every=4):
    """(state, next item) pairs along greedy episodes, every ``every``-th arrival and the blocked one."""
    out = []
    for seed in seeds:
        state = BinState(RS64)
        for n, item in enumerate(generate_sequence(RS64, 150, seed)):
            if n % every == 0:
                out.append((state.copy(), item))
            if place_with_policy(state, item, policy, policy.k) is None:
                out.append((state.copy(), item))
                break
    return out


def uncached_terminal(policy, state, blocked):
    """``terminal_value`` as one computation: candidates item by item, one forward pass."""
    u = state.utilization
    if policy.terminal == "unmasked":
        c = candidates(state, blocked, policy.k)
        _, v = policy.forward(*policy._arrays(state.spec, [(c, blocked, np.asarray(c.fits, np.bool_))]))
        return u + float(v[0])
    types, p = policy._arrival_types(state.spec)
    rows, where = stable_rows(((n, state, it) for n, it in enumerate(types)), policy.k)
    if not rows:
        return u
    _, v = policy.forward(*policy._arrays(state.spec, rows))
    w = p[where]
    if policy.terminal == "fit-mean":
        return u + float(np.dot(w, v) / w.sum())
    return u + float(np.dot(w, v))


def test_stable_rows_of_one_state_equal_stable_rows(checkpoint):
    policy = LearnedPolicy.load(checkpoint)
    types, _ = policy._arrival_types(RS64)
    states = bins(policy)
    assert len(states) >= 10
    for state, _ in states:
        ref, ref_keys = stable_rows(((n, state, it) for n, it in enumerate(types)), policy.k)
        rows, keys = stable_rows_of(state, types, policy.k)
        assert keys == ref_keys
        for (c, it, m), (rc, rit, rm) in zip(rows, ref):
            assert it is rit and np.array_equal(m, rm)
            for a, b in zip(c, rc):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("terminal", ["arrivals", "fit-mean", "unmasked"])
def test_terminal_value_is_the_uncached_value_on_first_and_repeated_calls(checkpoint, terminal):
    policy = LearnedPolicy.load(checkpoint, terminal=terminal)
    values = set()
    for state, item in bins(policy):
        ref = uncached_terminal(policy, state, item)
        assert policy.terminal_value(state, item) == ref  # exact: the same forward pass
        assert policy.terminal_value(state.copy(), item) == ref  # remembered
        values.add(ref - state.utilization)
    assert len(values) >= 5  # the states differ, so do their values (the key is not too coarse)


def test_state_key_sees_every_map_the_network_inputs_depend_on(checkpoint):
    policy = LearnedPolicy.load(checkpoint)
    state, _ = bins(policy, seeds=(0,))[-1]
    key = state_key(state)
    assert state_key(state.copy()) == key
    for name in ("heightmap", "height_q", "feasible"):
        other = state.copy()
        a = getattr(other, name).copy()
        a[0, 0] = not a[0, 0] if a.dtype == np.bool_ else a[0, 0] + 1
        setattr(other, name, a)
        assert state_key(other) != key, name
    far = state.copy()  # a fine height outside the packed range takes the digest's other path
    far.height_q = far.height_q.copy()
    far.height_q[0, 0] = 2**40
    assert state_key(far) != key and state_key(far.copy()) == state_key(far)


def test_decisions_and_item_values_are_those_of_a_fresh_policy(checkpoint):
    warm = LearnedPolicy.load(checkpoint)
    states = bins(warm)
    for state, item in states:  # fill the cache
        warm.item_values(state, [item, Item(9000, (10, 12, 8))])
    for state, item in states:
        fresh = LearnedPolicy.load(checkpoint)
        # same sizes, other ids: the remembered entry must answer in terms of these items
        items = [Item(7000 + n, it.dims) for n, it in enumerate([item, Item(0, (10, 12, 8))])]
        assert np.array_equal(warm.item_values(state, items), fresh.item_values(state, items))
        got, ref = warm.select_among(state, items), fresh.select_among(state, items)
        assert (got is None) == (ref is None)
        if ref is not None:
            assert got[0] == ref[0] and got[3] == ref[3] and np.array_equal(got[2], ref[2])


def test_a_warm_cache_leaves_the_search_unchanged(checkpoint):
    warm = LearnedPolicy.load(checkpoint)
    state, item = bins(warm, seeds=(5,))[-1]
    cfg = MCTSConfig(max_nodes=15, k=warm.k)
    first = mcts_search(state, item, warm, cfg, np.random.default_rng(0))
    again = mcts_search(state, item, warm, cfg, np.random.default_rng(0))
    fresh = mcts_search(state, item, LearnedPolicy.load(checkpoint), cfg, np.random.default_rng(0))
    for res in (again, fresh):
        assert (res.nodes, res.best_reward, repr(res.plan)) == (first.nodes, first.best_reward, repr(first.plan))
    assert len(warm._terminal) >= 1 and len(warm._scores) >= 5
