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


def test_fallback_names_are_checked():
    assert MCTSConfig(fallback="dbl-gap:volume").fallback == "dbl-gap:volume"
    for bad in ("nope", "dbl:tallest", "dbl:volume:x"):
        with pytest.raises(ValueError, match=f"MCTS fallback '{bad}'"):
            MCTSConfig(fallback=bad)
