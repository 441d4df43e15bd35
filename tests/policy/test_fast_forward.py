"""FastForward (the numba-compiled forward pass the learned policy runs) equals the torch model."""
import numpy as np
import pytest
import torch

from tamp.packing import BinState, preset
from tamp.packing.ems import stable_rows_of
from tamp.packing.sequences import generate_sequence
from tamp.planning.rollout import place_with_policy
from tamp.policy import LearnedPolicy
from tamp.policy.learned import DEFAULT_POLICY
from tamp.policy.model import MASKED_LOGIT, FastForward, ModelConfig, PackingTransformer

RS64 = preset("rs64")


def random_inputs(rng, B, k, live):
    """B rows of ``k`` slots, the first ``live[b]`` of row b live (the rest zero padding)."""
    ems = np.zeros((B, k, 8), np.float32)
    mask = np.zeros((B, 2 * k), np.bool_)
    for b, n in enumerate(live):
        ems[b, :n, :6] = rng.uniform(0.05, 1.0, (n, 6))
        ems[b, :n, 6:] = rng.integers(0, 2, (n, 2))
        mask[b, :2 * n] = rng.random(2 * n) < 0.5
    item = rng.uniform(0.05, 0.5, (B, 2, 3)).astype(np.float32)
    return ems, item, mask


def assert_equal_to_torch(model, ems, item, mask):
    with torch.inference_mode():
        lt, vt = model(torch.from_numpy(ems), torch.from_numpy(item), torch.from_numpy(mask))
    ln, vn = FastForward(model)(ems, item, mask)
    lt, vt = lt.numpy(), vt.numpy()
    assert ln.shape == lt.shape and vn.shape == vt.shape
    np.testing.assert_array_equal(ln[~mask], MASKED_LOGIT)
    scale = max(1.0, float(np.abs(lt[mask]).max(initial=0)))  # logits to 1e-5 of their scale
    np.testing.assert_allclose(ln[mask], lt[mask], rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(vn, vt, rtol=0, atol=1e-5)


@pytest.mark.parametrize("cfg", [ModelConfig(embed=32, blocks=1, heads=4), ModelConfig(embed=64, blocks=2, heads=4),
                                 ModelConfig(embed=48, blocks=3, heads=2, ff_mult=3)])
def test_fast_forward_equals_the_torch_forward_pass(cfg):
    torch.manual_seed(1)
    model = PackingTransformer(cfg).eval()
    rng = np.random.default_rng(0)
    for B, k, live in ((1, 1, [1]), (1, 5, [3]), (3, 7, [7, 1, 4]), (17, 12, rng.integers(1, 13, 17)),
                       (2, 4, [0, 2])):  # a row of only padding too
        assert_equal_to_torch(model, *random_inputs(rng, B, k, live))


def test_fast_forward_equals_torch_on_the_shipped_policy_along_an_episode():
    policy = LearnedPolicy.load(DEFAULT_POLICY)
    types, _ = policy._arrival_types(RS64)
    state = BinState(RS64)
    checked = 0
    for n, item in enumerate(generate_sequence(RS64, 150, 11)):
        if n % 3 == 0:
            rows, _ = stable_rows_of(state, types, policy.k)
            if rows:
                assert_equal_to_torch(policy.model, *policy._arrays(RS64, rows))
                assert_equal_to_torch(policy.model, *policy._arrays(RS64, rows[:1]))
                checked += 1
        if place_with_policy(state, item, policy, policy.k) is None:
            break
    assert checked >= 4


def test_fast_forward_rebuilds_on_clear_cache_and_rejects_bad_shapes():
    torch.manual_seed(2)
    model = PackingTransformer(ModelConfig(embed=32, blocks=1))
    policy = LearnedPolicy(model)
    ems, item, mask = random_inputs(np.random.default_rng(3), 2, 3, [3, 2])
    before = policy.forward(ems, item, mask)[1]
    with torch.no_grad():
        model.critic[2].bias += 1.0
    policy.clear_cache()
    np.testing.assert_allclose(policy.forward(ems, item, mask)[1], before + 1.0, atol=1e-5)
    with pytest.raises(ValueError, match="bad input shapes"):
        FastForward(model)(ems, item[:1], mask)


def test_the_torch_path_gives_the_same_decisions():
    fast, slow = LearnedPolicy.load(DEFAULT_POLICY), LearnedPolicy.load(DEFAULT_POLICY, fast=False)
    a, b = BinState(RS64), BinState(RS64)
    for item in generate_sequence(RS64, 40, 4):
        pa = place_with_policy(a, item, fast, fast.k)
        pb = place_with_policy(b, item, slow, slow.k)
        assert pa == pb
        if pa is None:
            break
    assert len(a.items) >= 10


def test_batched_network_inputs_equal_the_row_by_row_ones():
    policy = LearnedPolicy.load(DEFAULT_POLICY)
    types, _ = policy._arrival_types(RS64)
    state = BinState(RS64)
    checked = 0
    for n, item in enumerate(generate_sequence(RS64, 150, 12)):
        rows, _ = stable_rows_of(state, types, policy.k)
        for batch in (rows, rows[:1], rows[::-1][:3]):
            if batch:
                for a, b in zip(policy._arrays(RS64, batch), policy._arrays_by_row(RS64, batch)):
                    assert a.dtype == b.dtype and np.array_equal(a, b)
                checked += 1
        if place_with_policy(state, item, policy, policy.k) is None:
            break
    assert checked >= 20
