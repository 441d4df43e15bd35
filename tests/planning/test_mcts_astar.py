"""SRP on hand-built bins: MCTS finds the one useful unpack, A* returns the shortest plan."""
from __future__ import annotations

import numpy as np
import pytest

from tamp.packing.policies import heuristic
from tamp.packing.precedence import precedence_graph
from tamp.packing.spec import Item
from tamp.packing.state import BinState, Placement
from tamp.planning.astar import refine
from tamp.planning.mcts import MCTSConfig, mcts_search
from tamp.planning.operations import Pack, Repack, Unpack, count_violations, replay
from tamp.planning.srp import SRPConfig, plan, plan_detailed

from strip_bins import fits, strip_spec

DBL = heuristic("dbl")


def test_only_the_one_blocker_helps(one_blocker):
    state, new = one_blocker
    assert not fits(state, new)
    helps = []
    for u in state.unpackable():
        s = state.copy()
        s.remove(u)
        helps.append((u, fits(s, new)))
    assert sorted(helps) == [(1, False), (2, True), (3, False)]


@pytest.mark.parametrize("seed", range(3))
def test_a_fixed_blocker_is_never_unpacked(one_blocker, seed):
    """The cell's feedback: a carton the robot could not pick is fixed, so the search never
    unpacks it; here only that blocker helps, so no plan remains."""
    state, new = one_blocker
    config = SRPConfig(mcts=MCTSConfig(fixed=frozenset({2})))
    res = plan_detailed(state, new, DBL, config, np.random.default_rng(seed))
    assert not res.success
    free = plan_detailed(state, new, DBL, SRPConfig(mcts=MCTSConfig(fixed=frozenset({1}))), np.random.default_rng(seed))
    assert free.success and all(op.item.id != 1 for op in free.plan if isinstance(op, (Unpack, Repack)))


@pytest.mark.parametrize("seed", range(5))
def test_srp_unpacks_the_blocker_and_astar_is_shortest(one_blocker, seed):
    state, new = one_blocker
    res = plan_detailed(state, new, DBL, SRPConfig(), np.random.default_rng(seed))
    assert res.success
    unpacked = [op.item.id for op in res.mcts_plan if isinstance(op, Unpack)]
    assert unpacked[-1] == 2 and len(unpacked) <= 3
    assert len(res.plan) == 3  # hand-computed shortest: unpack C, pack N, pack C
    assert [type(op) for op in res.plan] == [Unpack, Pack, Pack]
    assert [op.item.id for op in res.plan] == [2, 9, 2]
    after = replay(state, res.plan)
    assert set(after.items) == {0, 1, 2, 3, 9} and not after.staging
    assert after.items[9].placement.z == 1
    assert count_violations(state, res.plan) == 0


def test_state_is_not_modified(one_blocker):
    state, new = one_blocker
    before = (state.heightmap.copy(), state.feasible.copy(), dict(state.items))
    assert plan(state, new, DBL) is not None
    assert np.array_equal(state.heightmap, before[0]) and np.array_equal(state.feasible, before[1])
    assert state.items == before[2] and not state.staging


def test_astar_replaces_unpack_and_pack_by_one_repack():
    """C on A, B beside; N (4 wide) needs A's and B's tops. C's goal is the free floor at x4:
    the MCTS-style plan (unpack C, pack N, pack C) is 3 operations, the shortest is 2
    (repack C to the floor, pack N), and the precedence graph is rewired, not rebuilt."""
    s = BinState(strip_spec())
    a, b, c = Item(0, (2, 2, 1)), Item(1, (2, 2, 1)), Item(2, (2, 2, 1))
    s.place(a, 0, 0, False)
    s.place(b, 2, 0, False)
    s.place(c, 0, 0, False)
    new = Item(9, (4, 2, 1))
    long_plan = [Unpack(c, 0), Pack(new, Placement(9, 0, 0, 1, False)), Pack(c, Placement(2, 4, 0, 0, False), "staging")]
    assert count_violations(s, long_plan) == 0
    short = refine(s, long_plan)
    assert [type(op) for op in short] == [Repack, Pack]
    assert short[0].placement == Placement(2, 4, 0, 0, False)
    g_before, g_mid, g_after = precedence_graph(s), precedence_graph(replay(s, short[:1])), precedence_graph(replay(s, short))
    assert g_before.rests_on[2] == {0} and g_before.blocked_by[0] == {2}
    assert g_mid.rests_on[2] == frozenset() and g_mid.blocked_by[0] == frozenset()  # C rewired to the floor
    assert g_after.rests_on[9] == {0, 1} and g_after.blocked_by[0] == {9} and g_after.blocked_by[1] == {9}
    assert g_after.edges() == precedence_graph(replay(s, long_plan)).edges()


def test_astar_lifts_a_blocker_off_temporarily():
    """D rests on C; the goal moves the stack C, D from x0 to x4. C is blocked, and D's goal
    needs C there first: the shortest plan is unpack D, repack C, pack D (3, not 4)."""
    s = BinState(strip_spec(height=4))
    c, d = Item(0, (2, 2, 1)), Item(1, (2, 2, 1))
    s.place(c, 0, 0, False)
    s.place(d, 0, 0, False)
    goal_c, goal_d = Placement(0, 4, 0, 0, False), Placement(1, 4, 0, 1, False)
    long_plan = [Unpack(d, 0), Unpack(c, 1), Pack(c, goal_c, "staging"), Pack(d, goal_d, "staging")]
    assert count_violations(s, long_plan) == 0
    short = refine(s, long_plan)
    assert [(type(op), op.item.id) for op in short] == [(Unpack, 1), (Repack, 0), (Pack, 1)]
    assert count_violations(s, short) == 0
    assert precedence_graph(replay(s, short)).rests_on[1] == {0}


def test_astar_never_orders_an_unstable_step_first():
    """X (6 wide) bridges S1 and S2; with S2 still staged X would land at its goal height on
    S1 alone, unstable. A* must pack S2 first."""
    s = BinState(strip_spec())
    s1, s2, x = Item(0, (2, 2, 1)), Item(1, (2, 2, 1)), Item(2, (6, 2, 1))
    s.place(s1, 0, 0, False)
    s.stage(s2)
    good = [Pack(s2, Placement(1, 4, 0, 0, False), "staging"), Pack(x, Placement(2, 0, 0, 1, False))]
    bad = good[::-1]
    assert count_violations(s, good) == 0
    assert count_violations(s, bad) == 2  # the unstable pack and everything after it
    with pytest.raises(ValueError, match="not LBCP-stable"):
        replay(s, bad)
    assert refine(s, good) == good  # the equally short reversed order is never returned


def test_mcts_fails_cleanly_when_nothing_helps():
    """Two staging slots: the new item needs the whole floor, i.e. all three items unpacked."""
    s = BinState(strip_spec(staging=2))
    for n, x in enumerate((0, 2, 4)):
        s.place(Item(n, (2, 2, 1)), x, 0, False)
    new = Item(9, (6, 2, 3))
    res = mcts_search(s, new, DBL, MCTSConfig(), np.random.default_rng(0))
    assert not res.success and res.plan is None
    assert res.nodes == 7  # root + every unpack set of size <= 2: exhausted, not cut by the budget
    roomy = BinState(strip_spec(staging=3))
    for n, x in enumerate((0, 2, 4)):
        roomy.place(Item(n, (2, 2, 1)), x, 0, False)
    res = mcts_search(roomy, new, DBL, MCTSConfig(), np.random.default_rng(0))
    assert res.success and sum(isinstance(op, Unpack) for op in res.plan) == 3


def test_cpu_budget_stops_the_search_before_the_node_budget(one_blocker):
    state, new = one_blocker
    unbounded = mcts_search(state, new, DBL, MCTSConfig(), np.random.default_rng(0))
    assert unbounded.plan is not None and unbounded.nodes > 1  # the root alone does not succeed
    starved = mcts_search(state, new, DBL, MCTSConfig(cpu_budget_s=1e-9), np.random.default_rng(0))
    assert starved.plan is None and starved.nodes == 1
    with pytest.raises(ValueError, match="cpu_budget_s"):
        MCTSConfig(cpu_budget_s=0.0)
