"""The stability rules behind one interface: geometric thresholds, ordering between rules, and the
stacking tree's bookkeeping."""
import numpy as np
import pytest

from packing_builders import hand_spec, preset, put, random_loading, reference_geometric, with_
from tamp.packing import BinState, Item, candidates
from tamp.packing.stability import ASSUMED_DENSITY_KG_M3, RULES, StackingTree, carton_mass_kg, rule_mask


def _geometric_case(boxes):
    state = BinState(hand_spec())
    for n, (dims, x, y) in enumerate(boxes):
        put(state, n, dims, x, y)
    return state


LID = Item(99, (10, 10, 2))
POSTS = [((1, 1, 5), 0, 9), ((1, 1, 5), 9, 9)]


@pytest.mark.parametrize("boxes, supported, corners, stable", [
    ([((10, 5, 5), 0, 0), *POSTS, ((9, 1, 5), 0, 5)], 61, 4, True),
    ([((10, 5, 5), 0, 0), *POSTS, ((8, 1, 5), 1, 5)], 60, 4, False),      # 60 % is not > 60 %
    ([((10, 8, 5), 0, 0), POSTS[0]], 81, 3, True),
    ([((10, 7, 5), 0, 0), ((9, 1, 5), 1, 7), POSTS[0]], 80, 3, False),   # 80 % with 3 corners
    ([((10, 9, 5), 0, 0), ((8, 1, 5), 1, 9)], 98, 2, True),               # > 95 %, any corners
    ([((10, 9, 5), 0, 0), ((4, 1, 5), 3, 9)], 94, 2, False),
])
def test_geometric_thresholds(boxes, supported, corners, stable):
    state = _geometric_case(boxes)
    win = state.heightmap[0:10, 0:10] == 5
    assert win.sum() == supported
    assert sum(int(win[i, j]) for i in (0, 9) for j in (0, 9)) == corners
    assert rule_mask("geometric", state, LID, [0], [0], [False])[0] is np.bool_(stable)
    assert reference_geometric(state, LID, 0, 0, False) is stable


def test_rules_nest_on_random_states():
    """Fewer admissible contacts, smaller hull: LBCP accepts a subset of the plain support polygon,
    and every rule a subset of "none"; with delta_cog = 0 the tree's own-CoG test is the plain
    support polygon's, so its mask is a subset of that too."""
    for spec in (preset("rs64"), with_(preset("rs64"), delta_cog=0.0)):
        counts = dict.fromkeys(RULES, 0)
        rng = np.random.default_rng(2)
        for seed in range(3):
            state = random_loading(spec, 40 + 20 * seed, seed)
            tree = StackingTree.from_state(state)
            for dims in spec.types()[::4]:
                item = Item(1000, dims)
                c = candidates(state, item, mode="all")
                sub = rng.choice(c.x.size, min(150, c.x.size), replace=False)
                m = {r: rule_mask(r, state, item, c.x[sub], c.y[sub], c.rotated[sub], tree=tree) for r in RULES}
                assert not (m["lbcp"] & ~m["support_polygon"]).any()
                for r in RULES:
                    assert not (m[r] & ~m["none"]).any(), r
                    counts[r] += int(m[r].sum())
                if spec.delta_cog == 0:
                    assert not (m["stacking_tree"] & ~m["support_polygon"]).any()
        assert 0 < counts["lbcp"] < counts["support_polygon"] < counts["none"]
        assert 0 < counts["geometric"] < counts["none"] and 0 < counts["stacking_tree"] < counts["none"]


def _loads(tree):
    return {i: (n.load_f, *n.load_m, *n.passed_f) for i, n in tree.nodes.items()}


def test_incremental_tree_equals_rebuilt_tree():
    for name in ("rs64", "rs64-same-height"):
        state = random_loading(preset(name), 150, 5)
        built = StackingTree()
        replay = BinState(state.spec)
        for rec in state.items.values():
            replay.place(rec.item, rec.placement.x, rec.placement.y, rec.placement.rotated)
            assert built.update(replay, rec.item.id)   # LBCP-stable loading stays tree-stable
        rebuilt = StackingTree.from_state(state)
        a, b = _loads(built), _loads(rebuilt)
        assert a.keys() == b.keys() and len(a) >= 15
        for i in a:
            assert np.allclose(a[i], b[i])
        # force balance: the floor carries every item's weight
        floor = sum(n.mass + n.load_f for n in built.nodes.values() if not n.supporters)
        assert floor == pytest.approx(sum(carton_mass_kg(rec.item, state.spec) for rec in state.items.values()))


def test_tree_remove_restores_the_loads():
    state = random_loading(preset("rs64-same-height"), 150, 1)
    tree = StackingTree.from_state(state)
    removed = 0
    while state.items and removed < 12:
        victim = max(state.unpackable(), key=lambda i: state.items[i].placement.z)
        state.remove(victim)
        tree.remove(victim)
        fresh = StackingTree.from_state(state)
        a, b = _loads(tree), _loads(fresh)
        assert a.keys() == b.keys()
        for i in a:
            assert np.allclose(a[i], b[i], atol=1e-6)
        removed += 1
    assert removed == 12


def test_tree_refuses_to_drop_a_loaded_item():
    state = BinState(hand_spec())
    put(state, 0, (10, 10, 5), 0, 0)
    put(state, 1, (4, 4, 4), 0, 0)
    tree = StackingTree.from_state(state)
    with pytest.raises(ValueError, match="item 0 still carries a load of 0.0096 kg"):  # 64 cm^3 at 150 kg/m^3
        tree.remove(0)


def test_rule_mask_builds_a_tree_when_none_is_given():
    state = random_loading(preset("rs64"), 60, 3)
    item = Item(1000, (18, 24, 12))
    c = candidates(state, item)
    idx = np.flatnonzero(c.fits)
    own = rule_mask("stacking_tree", state, item, c.x[idx], c.y[idx], c.rotated[idx])
    kept = StackingTree.from_state(state).validate(state, item, c.x[idx], c.y[idx], c.rotated[idx])
    assert np.array_equal(own, kept)


def test_force_distribution_cases():
    from tamp.packing.stability import _distribute

    f, m = _distribute(np.array([[3.0, 4.0]]), 50.0, np.array([2.5, 4.5]))
    assert f.tolist() == [50.0] and m.tolist() == [[125.0, 225.0]]   # one supporter, at the point
    f, _ = _distribute(np.array([[0.0, 0.0], [10.0, 0.0]]), 100.0, np.array([3.0, 7.0]))
    assert f == pytest.approx([70.0, 30.0])                           # lever rule on the projection
    f, _ = _distribute(np.array([[0.0, 0.0], [10.0, 0.0]]), 100.0, np.array([12.0, 0.0]))
    assert f == pytest.approx([0.0, 100.0])                           # clipped to the segment
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    f, m = _distribute(tri, 100.0, np.array([2.0, 3.0]))
    assert f.sum() == pytest.approx(100.0) and m.sum(axis=0) == pytest.approx([200.0, 300.0]) and f.min() >= 0
    f, _ = _distribute(tri, 100.0, np.array([12.0, 1.0]))             # outside the centroids' hull
    assert f.min() >= 0 and f.sum() == pytest.approx(100.0, rel=1e-5)


def test_stacking_tree_uses_the_known_masses():
    # T (22 cells long) overhangs its support S (x in [0, 12]); a small box Q on T's overhang
    def tree_verdict(mass_t, mass_q):
        state = BinState(hand_spec((40, 40, 40)))
        put(state, 0, (12, 10, 10), 0, 0)
        state.place(Item(1, (22, 10, 2), mass_kg=mass_t), 0, 0, False, check=False)
        tree = StackingTree.from_state(state)
        q = Item(2, (2, 10, 2), mass_kg=mass_q)
        return bool(tree.validate(state, q, [19], [0], [False])[0]), tree
    # by volume (uniform density) T's resultant stays over S: (440 * 11 + 40 * 20) / 480 = 11.75 <= 12
    ok, tree = tree_verdict(None, None)
    assert ok and tree.nodes[1].mass == pytest.approx(22 * 10 * 2 * 1e-6 * ASSUMED_DENSITY_KG_M3)
    assert tree_verdict(1.0, None)[0]  # a light T with a light (unknown-mass) Q: still over S
    ok, tree = tree_verdict(1.0, 10.0)  # 10 kg on a 1 kg lever: (11 + 200) / 11 = 19.2 > 12
    assert not ok and tree.nodes[1].mass == 1.0
