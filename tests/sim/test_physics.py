"""The physics judge and the static-equilibrium LP on hand-built and random stacks."""
import numpy as np
import pytest

from tamp.packing.ems import candidates, stable_mask
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import Item, preset
from tamp.packing.state import BinState
from tamp.sim.physics import JudgeConfig, judge
from tamp.sim.physics_lp import equilibrium_feasible, worst_case_equilibrium
from tamp.sim.physics_model import BoxLoads, box_layout, sample_loads

SPEC = preset("rs64")


def overhang() -> BinState:
    """A 300 mm box on a 120 mm one, its centre 90 mm past the support's edge."""
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 12)), 20, 20, False)
    s.place(Item(1, (30, 12, 12)), 23, 20, False, check=False)
    return s


def stable_stack() -> BinState:
    """A bridge over two columns, a box on the bridge, a centred tower."""
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 24)), 0, 0, False)
    s.place(Item(1, (12, 12, 24)), 18, 0, False)
    s.place(Item(2, (30, 12, 12)), 0, 0, False)
    s.place(Item(3, (12, 12, 18)), 9, 0, False)
    s.place(Item(4, (30, 30, 12)), 30, 30, False)
    s.place(Item(5, (24, 24, 18)), 33, 33, False)
    s.place(Item(6, (18, 18, 12)), 36, 36, False)
    return s


def centred_loads(state, density=250.0) -> BoxLoads:
    lay = box_layout(state)
    return BoxLoads(density * np.prod(lay.size, axis=1), np.zeros((lay.n, 3)))


def test_known_overhang_collapses():
    v = judge(overhang(), centred_loads(overhang()))
    assert v.collapsed and v.moved_ids == [1]
    assert v.rotation_deg[1] > 2.0 or v.displacement_m[1] > 0.01


def test_known_stable_stack_stands():
    s = stable_stack()
    v = judge(s, rng=np.random.default_rng(1))
    assert not v.collapsed and v.settled
    assert v.displacement_m.max() < 0.002 and v.rotation_deg.max() < 0.2


def test_judge_reads_json_and_reports_every_box(tmp_path):
    s = stable_stack()
    path = tmp_path / "state.json"
    s.save(path)
    for source in (s.to_json(), path, str(path)):
        v = judge(source, centred_loads(s))
        assert list(v.ids) == list(s.items) and not v.collapsed


def test_cog_offset_decides_a_tip():
    # 240 mm box on a 120 mm one, its centre right over the support's edge (x = 0.32 m):
    # the CoG offset alone decides.
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 12)), 20, 20, False)
    s.place(Item(1, (24, 12, 12)), 20, 20, False, check=False)
    lay = box_layout(s)
    mass = 250.0 * np.prod(lay.size, axis=1)
    inside = np.zeros((2, 3))
    inside[1, 0] = -0.03         # CoG 30 mm inside the edge
    outside = np.zeros((2, 3))
    outside[1, 0] = 0.03         # 30 mm beyond it
    assert equilibrium_feasible(lay, BoxLoads(mass, inside))
    assert not equilibrium_feasible(lay, BoxLoads(mass, outside))
    assert not judge(s, BoxLoads(mass, inside)).collapsed
    assert judge(s, BoxLoads(mass, outside)).collapsed


def test_a_millimetre_decides_on_a_column():
    # A heavy 240 mm box half over a light two-box column (support edge at x = 0.32 m).
    # With gravity loaded at once, the ringing of the compliant contacts tipped it with its
    # CoG 1 mm inside the edge; ramped in, a millimetre either side decides, as in a rigid stack.
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 24)), 20, 20, False)
    s.place(Item(1, (12, 12, 12)), 20, 20, False)
    s.place(Item(2, (24, 12, 18)), 20, 20, False, check=False)
    lay = box_layout(s)
    mass = np.array([1.0, 1.0, 500.0 * np.prod(lay.size[2])])
    cog = np.zeros((3, 3))
    cog[2, 0] = -0.001
    assert equilibrium_feasible(lay, BoxLoads(mass, cog))
    v = judge(s, BoxLoads(mass, cog))
    assert not v.collapsed and v.settled
    cog[2, 0] = 0.001
    assert not equilibrium_feasible(lay, BoxLoads(mass, cog))
    assert judge(s, BoxLoads(mass, cog)).collapsed


def test_lp_on_hand_built_stacks():
    assert equilibrium_feasible(box_layout(stable_stack()), centred_loads(stable_stack()))
    assert not equilibrium_feasible(box_layout(overhang()), centred_loads(overhang()))
    # A box resting on the overhanging end of a lever tips the lever even though the lever's
    # own CoG lies over its support: load transfer, not the single box, decides.
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 12)), 20, 20, False)
    s.place(Item(1, (30, 12, 12)), 14, 20, False, check=False)   # lever: centre over the support
    s.place(Item(2, (12, 12, 30)), 32, 20, False, check=False)   # heavy tower on its free end
    assert not equilibrium_feasible(box_layout(s), centred_loads(s))
    assert judge(s, centred_loads(s)).collapsed


def test_worst_case_search_finds_a_marginal_cog():
    # The upper box's CoG 6 mm inside the edge: safe centred, broken by a 12 mm delta offset.
    s = BinState(SPEC)
    s.place(Item(0, (12, 12, 12)), 20, 20, False)
    s.place(Item(1, (12, 12, 12)), 26, 20, False, check=False)
    lay = box_layout(s)
    assert equilibrium_feasible(lay, centred_loads(s))
    res = worst_case_equilibrium(lay, np.random.default_rng(0), delta_cog=0.1)
    assert not res.stable and res.worst_mode == "worst"


def test_bad_loads_are_rejected():
    with pytest.raises(ValueError, match="positive"):
        BoxLoads(np.array([1.0, -2.0]), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="shape|must be"):
        BoxLoads(np.array([1.0]), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="2 boxes"):
        judge(stable_stack(), BoxLoads(np.ones(2), np.zeros((2, 3))))
    with pytest.raises(ValueError, match="friction"):
        JudgeConfig(friction=-1.0)
    with pytest.raises(ValueError, match="load_ramp_s"):
        JudgeConfig(load_ramp_s=float("nan"))


def random_loading(seed: int, rule_mask) -> list[BinState]:
    """States after each placement of a random loading (uniform among the rule's candidates)."""
    rng = np.random.default_rng(seed)
    state = BinState(SPEC)
    out = []
    for item in generate_sequence(SPEC, 150, seed):
        c = candidates(state, item)
        m = rule_mask(state, item, c)
        if not m.any():
            break
        a = int(rng.choice(np.flatnonzero(m)))
        state.place(item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]), check=False)
        out.append(state.copy())
    return out


def test_lbcp_states_stand_in_physics_and_in_the_lp():
    states = random_loading(5, stable_mask)
    assert len(states) >= 5
    rng = np.random.default_rng(5)
    for s in states[-3:]:
        loads = sample_loads(s, rng)
        assert equilibrium_feasible(box_layout(s), loads)
        assert worst_case_equilibrium(s, rng, delta_cog=SPEC.delta_cog, samples=4).stable
        assert not judge(s, loads).collapsed


def test_judge_agrees_with_lp_on_unchecked_stacks():
    states = random_loading(2, lambda s, it, c: c.fits)
    rng = np.random.default_rng(2)
    verdicts = []
    for s in states[:10]:
        loads = sample_loads(s, rng)
        verdicts.append((equilibrium_feasible(box_layout(s), loads), judge(s, loads).collapsed))
    assert any(not lp for lp, _ in verdicts)                 # the set holds unstable stacks
    assert sum(lp != collapsed for lp, collapsed in verdicts) >= 9
