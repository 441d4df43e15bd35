"""MCTS ``fallback``: when a node's own rollouts fail, one more rollout with a heuristic's
placements (items in critic or volume order), scored by the policy's critic."""
import numpy as np
import pytest

from tamp.packing.policies import heuristic
from tamp.packing.spec import Item
from tamp.planning.mcts import MCTSConfig, mcts_search
from tamp.planning.operations import count_violations, replay
from tamp.planning.rollout import PlacedBy, pack_items


class UnpackedFirstHighestX:
    """Ranks the staged / unpacked items before the new one (id 9) and places each at its
    stable candidate of highest x: on ``one_blocker`` it puts C back on B, where N then needs
    the space, so its own rollouts never pack N."""

    name = "highest-x"

    def __init__(self):
        self.calls = 0

    def rank_items(self, state, items):
        return sorted(items, key=lambda it: (it.id == 9, it.id))

    def value(self, state, item):
        self.calls += 1
        return state.utilization

    def select(self, state, item, cands, mask):
        idx = np.flatnonzero(mask)
        return int(idx[np.argmax(cands.x[idx] * 2 + cands.rotated[idx])])


def test_placed_by_takes_the_critic_of_one_policy_and_the_placements_of_another(one_blocker):
    state, new = one_blocker
    critic, dbl = UnpackedFirstHighestX(), heuristic("dbl")
    c = Item(2, (2, 2, 1))
    s = state.copy()
    s.remove(2)
    both = PlacedBy(critic, dbl)
    assert [it.id for it in both.rank_items(s, [new, c])] == [2, 9]  # the critic's order
    assert [it.id for it in PlacedBy(critic, dbl, "volume").rank_items(s, [c, new])] == [9, 2]
    assert both.value(s, None) == s.utilization and critic.calls == 1
    res = pack_items(s.copy(), [c, new], PlacedBy(critic, dbl, "volume"))
    assert not res.remaining  # N first (larger), on A and B, then C on N
    assert pack_items(s.copy(), [c, new], critic).remaining == [new]
    with pytest.raises(ValueError, match="unknown rollout order 'tallest'"):
        PlacedBy(critic, dbl, "tallest")


def test_the_fallback_rollout_finds_the_plan_the_policy_alone_misses(one_blocker):
    state, new = one_blocker
    policy = UnpackedFirstHighestX()
    alone = mcts_search(state, new, policy, MCTSConfig(max_nodes=4, new_item_first=0), np.random.default_rng(0))
    assert not alone.success
    cfg = MCTSConfig(max_nodes=4, new_item_first=0, fallback="dbl:volume")
    res = mcts_search(state, new, policy, cfg, np.random.default_rng(0))
    assert res.success and not res.rollout.remaining
    assert count_violations(state, res.plan) == 0
    assert set(replay(state, res.plan).items) == {0, 1, 2, 3, 9}
    again = mcts_search(state, new, policy, cfg, np.random.default_rng(0))
    assert (again.nodes, repr(again.plan)) == (res.nodes, repr(res.plan))
    # a second fallback runs only when the first fails: behind a useless one it still finds the plan
    second = MCTSConfig(max_nodes=4, new_item_first=0, fallback="random,dbl:volume")
    assert mcts_search(state, new, policy, second, np.random.default_rng(0)).success


def test_fallback_names_are_checked():
    assert MCTSConfig(fallback="dbl-gap:volume").fallback == "dbl-gap:volume"
    assert MCTSConfig(fallback="dbl-gap:volume,hm").fallback == "dbl-gap:volume,hm"
    for bad in ("nope", "dbl:tallest", "dbl:volume:x", "dbl,", "dbl,nope"):
        with pytest.raises(ValueError, match=f"MCTS fallback '{bad}'"):
            MCTSConfig(fallback=bad)


def test_better_prefers_success_then_every_item_packed_then_fuller():
    from tamp.planning.mcts import _better
    from tamp.planning.rollout import RolloutResult

    left = RolloutResult([], [Item(5, (1, 1, 1))])
    every = RolloutResult([], [])
    fail_hi, fail_lo = (9.0, left, False, 0.7), (8.0, left, False, 0.9)
    rep_hi, rep_lo, full = (1.0, left, True, 0.86), (2.0, left, True, 0.82), (0.5, every, True, 0.81)
    assert _better(fail_lo, fail_hi) is fail_hi and _better(fail_hi, fail_lo) is fail_hi
    assert _better(rep_lo, fail_hi) is rep_lo and _better(fail_hi, rep_lo) is rep_lo
    assert _better(rep_hi, rep_lo) is rep_hi and _better(rep_lo, rep_hi) is rep_hi
    assert _better(full, rep_hi) is full and _better(rep_hi, full) is full
    assert _better(rep_lo, rep_lo) is rep_lo


def test_refill_keeps_trying_a_replacement_node_and_never_returns_a_worse_plan():
    from tamp.packing import BinState, preset
    from tamp.packing.sequences import generate_sequence
    from tamp.planning.heuristics import heuristic_policy
    from tamp.planning.rollout import place_with_policy

    rs64, policy = preset("rs64"), heuristic_policy("dbl-gap", 0)
    seen = 0
    for seed in (1, 2, 3):
        state = BinState(rs64)
        for item in generate_sequence(rs64, 150, seed):
            if place_with_policy(state, item, policy) is not None:
                continue
            plain = mcts_search(state, item, policy, MCTSConfig(fallback="hm:volume"), np.random.default_rng(0))
            if not plain.success:
                break
            if plain.rollout.remaining:  # a replacement: refill tries the node's other rollouts too
                cfg = MCTSConfig(fallback="hm:volume", refill=True)
                res = mcts_search(state, item, policy, cfg, np.random.default_rng(0))
                assert res.success and res.nodes == plain.nodes  # the same node wins
                u, u_plain = replay(state, res.plan).utilization, replay(state, plain.plan).utilization
                assert u >= u_plain or not res.rollout.remaining
                assert count_violations(state, res.plan) == 0
                seen += 1
                break
            state = replay(state, plain.plan)
    assert seen >= 2
