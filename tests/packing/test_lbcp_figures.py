"""Hand-built cases from the paper's figures: a bridge over two supports, a load over a gap."""
import numpy as np
import pytest

from packing_builders import hand_spec, put
from tamp.packing import BinState, Item
from tamp.packing.stability import ASSUMED_DENSITY_KG_M3, StackingTree, rule_mask

KG = 0.01 ** 3 * ASSUMED_DENSITY_KG_M3  # the mass of a cell^3 of carton of unknown mass (10 mm cells)


def _two_towers():
    """Towers A = x[0,4) and B = x[10,14), both y[0,10), 5 cells high, a floor gap between."""
    state = BinState(hand_spec())
    put(state, 0, (4, 10, 5), 0, 0)
    put(state, 1, (4, 10, 5), 10, 0)
    return state


def _hull_x_interval(x, length):
    """The contact hull's x extent for a window [x, x+length) over the towers (None: no contact)."""
    lo = x if x < 4 else (10 if x + length > 10 else None)
    hi = min(14, x + length) if x + length > 10 else (4 if x < 4 else None)
    return lo, hi


def test_bridge_is_stable_exactly_when_the_cog_box_lies_in_the_hull():
    state = _two_towers()
    bridge = Item(2, (12, 10, 3))
    xs = np.arange(0, 9)
    got, z = state.validate(bridge, xs, np.zeros_like(xs), np.zeros(xs.size, bool))
    expected = []
    for x in xs:
        lo, hi = _hull_x_interval(int(x), 12)
        centre, half = x + 6, 0.1 * 12
        expected.append(lo is not None and lo <= centre - half and centre + half <= hi)
    # x 0..3 bridge both towers; x = 6 rests on B alone with the box inside B's top
    assert got.tolist() == expected == [True] * 4 + [False, False, True, False, False]
    assert z.tolist() == [5] * 9
    # the plain support polygon agrees here: every contact is on a load-bearing top face
    raw = rule_mask("support_polygon", state, bridge, xs, np.zeros_like(xs), np.zeros(xs.size, bool))
    assert raw.tolist() == expected


def test_bridge_top_is_load_bearing_over_the_gap():
    state = _two_towers()
    rec = put(state, 2, (14, 10, 3), 0, 0)
    # its support polygon spans both towers, so its whole top face is an LBCP
    xs, ys = rec.lbcp[:, 0], rec.lbcp[:, 1]
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (0, 14, 0, 10)
    assert state.feasible[0:14, 0:10].all()
    # a box in the middle of the bridge, over the gap, is LBCP-stable
    assert state.is_stable(Item(3, (4, 4, 2)), 5, 3, False)


def _overhang():
    """C (16 x 10 x 2) rests on A (10 x 10 x 5) and overhangs the floor gap x in [10, 16)."""
    state = BinState(hand_spec())
    put(state, 0, (10, 10, 5), 0, 0)
    put(state, 1, (16, 10, 2), 0, 0)
    return state


def test_overhang_top_is_not_load_bearing():
    state = _overhang()
    assert state.feasible[0:10, 0:10].all()
    assert not state.feasible[10:16, 0:10].any()
    heavy, light = Item(2, (6, 10, 12)), Item(3, (6, 10, 1))
    for item in (heavy, light):
        args = (state, item, [10], [0], [False])
        # LBCP: every contact lies over the gap, none on a load-bearing polygon -> rejected
        assert not rule_mask("lbcp", *args)[0]
        # the plain support polygon sees a full contact under the box -> accepted
        assert rule_mask("support_polygon", *args)[0]
    # the same box on C's load-bearing part is LBCP-stable
    assert rule_mask("lbcp", state, light, [2], [0], [False])[0]


def test_stacking_tree_on_the_overhang_weighs_the_load():
    """Known masses: C's resultant = (320 * 8 + m * 13) / (320 + m) must stay in A's top [0, 10]."""
    state = _overhang()
    tree = StackingTree.from_state(state)
    heavy, light = Item(2, (6, 10, 12)), Item(3, (6, 10, 1))   # 720 and 60 cells^3
    assert (320 * 8 + 720 * 13) / 1040 > 10 > (320 * 8 + 60 * 13) / 380
    assert tree.validate(state, heavy, [10], [0], [False]).tolist() == [False]
    assert tree.validate(state, light, [10], [0], [False]).tolist() == [True]
    put(state, 3, light.dims, 10, 0, check=False)
    tree.update(state, 3)
    total, point = tree.resultant(1)
    assert total == pytest.approx(380 * KG)
    assert point[0] == pytest.approx((320 * 8 + 60 * 13) / 380)


def test_stacking_tree_lever_rule_on_a_bridge():
    state = _two_towers()
    put(state, 2, (14, 10, 3), 0, 0)    # 420 cells^3 centred at x = 7, contacts centred at 2 and 12
    tree = StackingTree.from_state(state)
    assert tree.nodes[0].load_f == pytest.approx(210 * KG)
    assert tree.nodes[1].load_f == pytest.approx(210 * KG)
    # a 4 x 10 x 2 box (80) at x [10, 14) moves load to B by the lever rule: B gets 80 * (12 - 2) / 10 more
    put(state, 3, (4, 10, 2), 10, 0)
    tree.update(state, 3)
    assert tree.nodes[1].load_f == pytest.approx((210 + 80) * KG)
    assert tree.nodes[0].load_f == pytest.approx(210 * KG)
    # a third supporter level: least squares keeps force and moment balance
    state2 = BinState(hand_spec())
    for n, x in enumerate((0, 7, 14)):
        put(state2, n, (4, 10, 5), x, 0)
    put(state2, 3, (18, 10, 2), 0, 0)      # 360, centre x = 9, on three towers
    tree2 = StackingTree.from_state(state2)
    loads = np.array([tree2.nodes[i].load_f for i in range(3)])
    centroids = np.array([2.0, 9.0, 16.0])
    assert loads.sum() == pytest.approx(360 * KG)
    assert (loads * centroids).sum() == pytest.approx(360 * 9 * KG)
    assert loads.min() >= 0
