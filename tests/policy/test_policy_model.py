"""The packing transformer: masking, finite gradients, and independence from k."""
import numpy as np
import torch

from tamp.packing.env import BatchPackingEnv
from tamp.packing.spec import preset
from tamp.policy.model import MASKED_LOGIT, ModelConfig, PackingTransformer, masked_entropy, masked_log_probs
from tamp.policy.ppo import trim_padding

RS60 = preset("rs64").with_cell(0.06)


def _batch(n=16, k=32, seed=0):
    env = BatchPackingEnv(RS60, n=n, k=k, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(5):  # some items in the bins, so masks differ from row to row
        env.step(np.array([rng.choice(np.flatnonzero(m)) for m in env.mask]))
    return torch.from_numpy(env.ems.copy()), torch.from_numpy(env.item.copy()), torch.from_numpy(env.mask.copy())


def test_masked_actions_get_zero_probability_and_finite_gradients():
    model = PackingTransformer(ModelConfig(embed=32, blocks=2))
    ems, item, mask = _batch()
    logits, value = model(ems, item, mask)
    assert logits.shape == mask.shape and value.shape == (16,)
    assert torch.all(logits[~mask] == MASKED_LOGIT)
    p = torch.softmax(logits, -1)
    assert torch.all(p[~mask] == 0) and torch.allclose(p.sum(-1), torch.ones(16))
    ent = masked_entropy(logits, mask)
    assert torch.all(ent >= 0) and torch.all(ent <= torch.log(mask.sum(-1).float()) + 1e-5)
    logp = masked_log_probs(logits, mask)
    assert torch.all(logp[~mask] == 0)
    (ent.mean() - value.mean() + logp[mask].mean()).backward()
    grads = [q.grad for q in model.parameters() if q.grad is not None]
    assert len(grads) == len(list(model.parameters()))
    assert all(torch.isfinite(g).all() for g in grads)


def test_scores_do_not_depend_on_padding():
    """The same weights score any number of candidates: padding slots change nothing."""
    model = PackingTransformer(ModelConfig(embed=32, blocks=2)).eval()
    ems, item, mask = _batch(k=32)
    t_ems, t_item, t_mask = trim_padding(ems, item, mask)
    assert t_ems.shape[1] < 32
    with torch.no_grad():
        l_full, v_full = model(ems, item, mask)
        l_trim, v_trim = model(t_ems, t_item, t_mask)
    torch.testing.assert_close(l_full[:, :t_mask.shape[1]], l_trim, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(v_full, v_trim, atol=1e-5, rtol=1e-5)
