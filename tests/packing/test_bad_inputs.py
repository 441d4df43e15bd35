"""Every bad input raises ValueError naming the bad value."""
import math

import numpy as np
import pytest

from packing_builders import hand_spec, preset, put
from tamp.packing import BinSpec, BinState, Item
from tamp.packing.stability import StackingTree, rule_mask


@pytest.mark.parametrize("dims, needle", [
    ((0, 12, 12), r"dims\[0\].*0"),
    ((12, -4, 12), r"dims\[1\].*-4"),
    ((12, 12, 2.5), r"dims\[2\].*2\.5"),
    ((math.nan, 12, 12), "nan"),
    ((math.inf, 12, 12), "inf"),
    ((True, 12, 12), "True"),
    (("12", 12, 12), "'12'"),
    ((12, 12), r"\(12, 12\)"),
    (12, "12"),
])
def test_bad_item_dims(dims, needle):
    with pytest.raises(ValueError, match=needle):
        Item(3, dims)


@pytest.mark.parametrize("item_id", [-1, 1.5, "a", True])
def test_bad_item_id(item_id):
    with pytest.raises(ValueError, match="item id"):
        Item(item_id, (1, 1, 1))


def test_integral_float_dims_are_accepted():
    assert Item(1, (12.0, 18, 24)).dims == (12, 18, 24)


@pytest.mark.parametrize("dims, needle", [((61, 12, 12), "item 7.*61x12"), ((12, 12, 61), "height 61"),
                                          ((61, 61, 1), "61x61")])
def test_oversized_items(dims, needle):
    with pytest.raises(ValueError, match=needle):
        preset("rs64").check_item(Item(7, dims))
    with pytest.raises(ValueError, match="item 7"):
        BinState(preset("rs64")).place(Item(7, dims), 0, 0, False)


def test_item_that_fits_only_rotated_is_accepted():
    spec = BinSpec("narrow", (40, 20, 20), 0.01)
    assert spec.check_item(Item(1, (10, 30, 5))).id == 1


@pytest.mark.parametrize("kwargs, needle", [
    (dict(size_cells=(0, 10, 10)), r"size_cells\[0\].*0"),
    (dict(size_cells=(10, 10)), r"\(10, 10\)"),
    (dict(size_cells=(10, 10.5, 10)), "10.5"),
    (dict(size_cells=(1025, 10, 10)), "1024"),
    (dict(cell_m=0.0), "cell_m.*0.0"),
    (dict(cell_m=math.nan), "cell_m.*nan"),
    (dict(cell_m=-0.01), "-0.01"),
    (dict(delta_cog=0.5), "delta_cog.*0.5"),
    (dict(delta_cog=-0.1), "-0.1"),
    (dict(margin_cells=-1.0), "margin_cells.*-1.0"),
    (dict(staging_capacity=-1), "staging_capacity.*-1"),
    (dict(buffer_cells=1.5), "buffer_cells.*1.5"),
    (dict(shrink_cells=-2), "shrink_cells.*-2"),
    (dict(shrink_cells=6, item_sides=(12, 18)), "shrink_cells=6"),
])
def test_bad_bin_specs(kwargs, needle):
    base = dict(name="b", size_cells=(10, 10, 10), cell_m=0.01)
    with pytest.raises(ValueError, match=needle):
        BinSpec(**{**base, **kwargs})


def test_bad_spec_dict():
    with pytest.raises(ValueError, match="'x'.*size_cells.*missing"):
        BinSpec.from_dict({"name": "x"})


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ValueError, match="'rs65'.*rs64"):
        preset("rs65")


def test_bad_transitions():
    state = BinState(hand_spec())
    put(state, 0, (10, 10, 5), 0, 0)
    with pytest.raises(ValueError, match="x=15"):
        state.place(Item(1, (10, 10, 5)), 15, 0, False)     # leaves the bin
    with pytest.raises(ValueError, match="item 0 is already"):
        state.place(Item(0, (2, 2, 2)), 12, 12, False)
    with pytest.raises(ValueError, match="item 2 .*not LBCP-stable"):
        state.place(Item(2, (4, 10, 2)), 8, 0, False)       # overhangs the floor by half
    with pytest.raises(ValueError, match="support height 5"):
        state.place(Item(3, (4, 4, 16)), 0, 0, False)       # top 21 > 20
    put(state, 4, (4, 4, 2), 2, 2)
    with pytest.raises(ValueError, match=r"item 0 is blocked by items \[4\]"):
        state.remove(0)
    with pytest.raises(ValueError, match="item 9 is not in the bin"):
        state.remove(9)
    with pytest.raises(ValueError, match="item 9 is not in the staging"):
        state.unstage(9)
    for k in range(state.spec.staging_capacity):
        state.stage(Item(100 + k, (1, 1, 1)))
    with pytest.raises(ValueError, match="item 200"):
        state.stage(Item(200, (1, 1, 1)))


def test_bad_rule_inputs():
    state = BinState(hand_spec())
    item = Item(1, (4, 4, 4))
    with pytest.raises(ValueError, match="'physics'.*lbcp"):
        rule_mask("physics", state, item, [0], [0], [False])
    with pytest.raises(ValueError, match=r"\(2,\), \(1,\)"):
        rule_mask("lbcp", state, item, [0, 1], [0], [False])
    tree = StackingTree()
    put(state, 0, (4, 4, 4), 0, 0)
    with pytest.raises(ValueError, match="update"):
        tree.validate(state, item, [5], [5], [False])
    with pytest.raises(ValueError, match="item 5 is not in the stacking tree"):
        tree.remove(5)
    # windows off the bin are reported unfit by every rule instead of raising
    for rule in ("lbcp", "geometric", "support_polygon", "stacking_tree", "none"):
        got = rule_mask(rule, state, item, [-1, 17, 4], [0, 0, 4], [False, False, False])
        assert got.tolist() == [False, False, True], rule
    assert np.array_equal(rule_mask("none", state, Item(2, (4, 4, 17)), [0, 4], [0, 4], [False, False]),
                          [False, True])
