"""MCTS ``replacement_nodes``: after the first replacement, search on for a better one (or a plan
that packs every item) within a bounded number of nodes."""
import numpy as np
import pytest

from tamp.packing import BinState, preset
from tamp.packing.sequences import generate_sequence
from tamp.planning.heuristics import heuristic_policy
from tamp.planning.mcts import MCTSConfig, mcts_search
from tamp.planning.operations import count_violations, replay
from tamp.planning.rollout import place_with_policy

RS64 = preset("rs64")
POLICY = heuristic_policy("dbl-gap", 0)


def first_replacement(seed: int):
    """The bin and item of the first trigger of sequence ``seed`` whose default search returns a
    replacement (earlier triggers are planned and executed with the default search)."""
    state = BinState(RS64)
    for item in generate_sequence(RS64, 150, seed):
        if place_with_policy(state, item, POLICY) is not None:
            continue
        res = mcts_search(state, item, POLICY, MCTSConfig(), np.random.default_rng(0))
        assert res.success, f"sequence {seed}: the default search failed before any replacement"
        if res.rollout.remaining:
            return state, item, res
        state = replay(state, res.plan)
    raise AssertionError(f"sequence {seed} has no replacement")


def test_a_later_plan_that_packs_every_item_beats_the_first_replacement():
    state, item, first = first_replacement(1)
    u_first = replay(state, first.plan).utilization
    assert u_first >= 0.8 and first.nodes == 2
    res = mcts_search(state, item, POLICY, MCTSConfig(replacement_nodes=30), np.random.default_rng(0))
    after = replay(state, res.plan)
    assert not res.rollout.remaining and not after.staging  # every item packed: the episode goes on
    assert after.utilization > u_first + 0.01 and first.nodes < res.nodes <= first.nodes + 30
    assert count_violations(state, res.plan) == 0


def test_without_a_better_plan_the_first_replacement_is_kept_after_the_extra_nodes():
    state, item, first = first_replacement(2)
    res = mcts_search(state, item, POLICY, MCTSConfig(replacement_nodes=30), np.random.default_rng(0))
    assert res.nodes == first.nodes + 30
    assert replay(state, res.plan).utilization == pytest.approx(replay(state, first.plan).utilization)
    same = mcts_search(state, item, POLICY, MCTSConfig(replacement_nodes=0), np.random.default_rng(0))
    assert (same.nodes, repr(same.plan)) == (first.nodes, repr(first.plan))


def test_replacement_nodes_must_not_be_negative():
    with pytest.raises(ValueError, match="replacement_nodes must be >= 0, got -1"):
        MCTSConfig(replacement_nodes=-1)
