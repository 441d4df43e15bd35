"""The packing transformer (GOPT, Xiong et al. RA-L 2024): an actor-critic over EMS candidates.

Inputs (batch ``B``, ``k`` EMS candidates; see ``tamp.packing.env``):
    ems:  (B, k, 8) float slot features (EMS box as fractions of the bin, corner flags);
          all-zero rows are padding.
    item: (B, 2, 3) float item extents, unrotated and rotated, as fractions of the bin.
    mask: (B, 2k) bool LBCP action mask, action ``a = 2 * i + rotated``.

The EMS tokens also see their two mask bits, so the critic knows which placements are stable.
Nothing depends on ``k``: the same weights score any number of candidates.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from numba import njit
from torch import nn
from torch.nn import functional as F

from tamp.packing.env import SLOT_FEATURES

MASKED_LOGIT = -1e9  # large negative, not -inf: softmax and its gradient stay finite


@dataclass(frozen=True)
class ModelConfig:
    embed: int = 64
    blocks: int = 2
    heads: int = 4
    ff_mult: int = 2

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        fields = {f: d[f] for f in ("embed", "blocks", "heads", "ff_mult") if f in d}
        cfg = cls(**{f: int(v) for f, v in fields.items()})
        if cfg.embed % cfg.heads:
            raise ValueError(f"embed {cfg.embed} is not divisible by heads {cfg.heads}")
        return cfg


def attend(mha: nn.MultiheadAttention, query: torch.Tensor, source: torch.Tensor,
           pad: torch.Tensor | None = None) -> torch.Tensor:
    """``mha(query, source, source, key_padding_mask=pad)`` (batch first) on its own weights, through
    ``scaled_dot_product_attention``: the same numbers with far less per-call Python overhead."""
    B, Lq, d = query.shape
    h = mha.num_heads
    w, b = mha.in_proj_weight, mha.in_proj_bias
    if query is source:
        q, k, v = F.linear(query, w, b).chunk(3, -1)
    else:
        q = F.linear(query, w[:d], b[:d])
        k, v = F.linear(source, w[d:], b[d:]).chunk(2, -1)
    q = q.view(B, Lq, h, d // h).transpose(1, 2)
    k = k.view(B, -1, h, d // h).transpose(1, 2)
    v = v.view(B, -1, h, d // h).transpose(1, 2)
    mask = None if pad is None else ~pad[:, None, None, :]  # True = attend
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    return F.linear(out.transpose(1, 2).reshape(B, Lq, d), mha.out_proj.weight, mha.out_proj.bias)


def _mlp(d_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d), nn.ReLU(), nn.Linear(d, d))


class _FeedForward(nn.Sequential):
    def __init__(self, d: int, mult: int):
        super().__init__(nn.LayerNorm(d), nn.Linear(d, mult * d), nn.ReLU(), nn.Linear(mult * d, d))


class PackingBlock(nn.Module):
    """Self-attention within EMS and within item tokens, then cross-attention both ways (pre-norm)."""

    def __init__(self, d: int, heads: int, ff_mult: int):
        super().__init__()
        self.norm_e = nn.LayerNorm(d)
        self.norm_i = nn.LayerNorm(d)
        self.self_e = nn.MultiheadAttention(d, heads, batch_first=True)
        self.self_i = nn.MultiheadAttention(d, heads, batch_first=True)
        self.norm_e2 = nn.LayerNorm(d)
        self.norm_i2 = nn.LayerNorm(d)
        self.cross_e = nn.MultiheadAttention(d, heads, batch_first=True)  # EMS queries items
        self.cross_i = nn.MultiheadAttention(d, heads, batch_first=True)  # items query EMS
        self.ff_e = _FeedForward(d, ff_mult)
        self.ff_i = _FeedForward(d, ff_mult)

    def forward(self, e, it, pad):
        x = self.norm_e(e)
        e = e + attend(self.self_e, x, x, pad)
        y = self.norm_i(it)
        it = it + attend(self.self_i, y, y)
        x, y = self.norm_e2(e), self.norm_i2(it)
        e2 = e + attend(self.cross_e, x, y)
        it2 = it + attend(self.cross_i, y, x, pad)
        return e2 + self.ff_e(e2), it2 + self.ff_i(it2)


class PackingTransformer(nn.Module):
    """Actor (bilinear item x EMS logits over 2k actions, masked) and critic (scalar value)."""

    def __init__(self, config: ModelConfig = ModelConfig()):
        super().__init__()
        d = config.embed
        self.config = config
        self.ems_in = _mlp(SLOT_FEATURES + 2, d)
        self.item_in = _mlp(3, d)
        self.blocks = nn.ModuleList(PackingBlock(d, config.heads, config.ff_mult) for _ in range(config.blocks))
        self.norm_e = nn.LayerNorm(d)
        self.norm_i = nn.LayerNorm(d)
        self.actor_ems = nn.Linear(d, d)
        self.actor_item = nn.Linear(d, d)
        self.critic = nn.Sequential(nn.Linear(2 * d, d), nn.ReLU(), nn.Linear(d, 1))

    def forward(self, ems: torch.Tensor, item: torch.Tensor, mask: torch.Tensor):
        """Returns ``(logits (B, 2k) with masked actions at MASKED_LOGIT, value (B,))``."""
        B, k, _ = ems.shape
        mask = mask.bool()
        pad = ems.abs().sum(-1) == 0
        pad[:, 0] &= ~pad.all(1)  # a row of only padding would make attention NaN
        e = self.ems_in(torch.cat([ems, mask.view(B, k, 2).to(ems.dtype)], -1))
        it = self.item_in(item)
        for block in self.blocks:
            e, it = block(e, it, pad)
        e, it = self.norm_e(e), self.norm_i(it)
        logits = torch.einsum("bkd,brd->bkr", self.actor_ems(e), self.actor_item(it)).reshape(B, 2 * k)
        logits = (logits / math.sqrt(e.shape[-1])).masked_fill(~mask, MASKED_LOGIT)
        keep = (~pad).unsqueeze(-1).to(e.dtype)
        pooled = (e * keep).sum(1) / keep.sum(1).clamp_min(1.0)
        value = self.critic(torch.cat([pooled, it.mean(1)], -1)).squeeze(-1)
        return logits, value


def masked_log_probs(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Log-probabilities with masked actions set to 0 (so ``p * log p`` is exactly 0 there)."""
    return torch.log_softmax(logits, -1).masked_fill(~mask.bool(), 0.0)


def masked_entropy(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B,) entropy over the admitted actions only."""
    logp = masked_log_probs(logits, mask)
    return -(logp.exp() * logp).masked_fill(~mask.bool(), 0.0).sum(-1)



# -- inference without torch's per-op dispatch --------------------------------------------------
# SRP's rollouts call the network on batches of 1-40 rows of 2-30 EMS tokens. There torch spends
# ~5 ms a call on the dispatch of its ~150 small ops; the same arithmetic compiled with numba
# (BLAS for the token-wise linear layers, loops for attention and norms) is one call.

@njit(cache=True)
def _linear(x, w, b):
    """``x @ w + b`` (w: (in, out), b: (1, out))."""
    y = np.dot(x, w)
    for r in range(y.shape[0]):
        for c in range(y.shape[1]):
            y[r, c] += b[0, c]
    return y


@njit(cache=True)
def _relu(x):
    for r in range(x.shape[0]):
        for c in range(x.shape[1]):
            if x[r, c] < 0:
                x[r, c] = 0
    return x


@njit(cache=True)
def _norm(x, g, b):
    """LayerNorm over the last axis (eps 1e-5, as ``nn.LayerNorm``)."""
    n, d = x.shape
    out = np.empty_like(x)
    for r in range(n):
        mu = 0.0
        for c in range(d):
            mu += x[r, c]
        mu /= d
        var = 0.0
        for c in range(d):
            t = x[r, c] - mu
            var += t * t
        inv = 1.0 / math.sqrt(var / d + 1e-5)
        for c in range(d):
            out[r, c] = (x[r, c] - mu) * inv * g[0, c] + b[0, c]
    return out


@njit(cache=True)
def _attend_nb(query, source, B, Lq, Ls, pad, heads, W, at):
    """Multi-head attention of ``query`` (B*Lq, d) rows over ``source`` (B*Ls, d) rows, keys where
    ``pad`` (B, Ls) is True left out; ``W[at:at+6]`` = W_q, b_q, W_kv, b_kv, W_out, b_out."""
    d = query.shape[1]
    dh = d // heads
    q = _linear(query, W[at], W[at + 1])
    kv = _linear(source, W[at + 2], W[at + 3])
    out = np.zeros((B * Lq, d), np.float32)
    scale = 1.0 / math.sqrt(dh)
    s = np.empty(Ls, np.float64)
    acc_v = np.empty(dh, np.float64)
    for bb in range(B):
        for h in range(heads):
            o = h * dh
            for i in range(Lq):
                qi = bb * Lq + i
                top = -np.inf
                for j in range(Ls):
                    if pad[bb, j]:
                        s[j] = -np.inf
                        continue
                    kj = bb * Ls + j
                    acc = 0.0
                    for t in range(dh):
                        acc += q[qi, o + t] * kv[kj, o + t]
                    s[j] = acc * scale
                    if s[j] > top:
                        top = s[j]
                tot = 0.0
                for j in range(Ls):
                    if pad[bb, j]:
                        s[j] = 0.0
                    else:
                        s[j] = math.exp(s[j] - top)
                        tot += s[j]
                for t in range(dh):
                    acc_v[t] = 0.0
                for j in range(Ls):
                    if s[j] != 0.0:
                        kj = bb * Ls + j
                        for t in range(dh):
                            acc_v[t] += s[j] * kv[kj, d + o + t]
                for t in range(dh):
                    out[qi, o + t] = acc_v[t] / tot
    return _linear(out, W[at + 4], W[at + 5])


@njit(cache=True)
def _feed_forward_nb(x, W, at):
    return _linear(_relu(_linear(_norm(x, W[at], W[at + 1]), W[at + 2], W[at + 3])), W[at + 4], W[at + 5])


@njit(cache=True)
def _forward_nb(ems, item, mask, W, heads, blocks):
    """``PackingTransformer.forward`` on float32 arrays; ``W`` as laid out by ``FastForward``."""
    B, k, f = ems.shape
    d = W[1].shape[1]
    pad = np.zeros((B, k), np.bool_)
    for bb in range(B):
        every = True
        for i in range(k):
            tot = 0.0
            for c in range(f):
                tot += abs(ems[bb, i, c])
            pad[bb, i] = tot == 0
            every = every and pad[bb, i]
        if every:
            pad[bb, 0] = False  # a row of only padding would make attention NaN
    no_pad = np.zeros((B, 2), np.bool_)
    x = np.empty((B * k, f + 2), np.float32)
    for bb in range(B):
        for i in range(k):
            for c in range(f):
                x[bb * k + i, c] = ems[bb, i, c]
            x[bb * k + i, f] = mask[bb, 2 * i]
            x[bb * k + i, f + 1] = mask[bb, 2 * i + 1]
    e = _linear(_relu(_linear(x, W[0], W[1])), W[2], W[3])
    it = _linear(_relu(_linear(item.reshape(B * 2, 3), W[4], W[5])), W[6], W[7])
    for n in range(blocks):
        at = 8 + 44 * n
        xe = _norm(e, W[at], W[at + 1])
        e = e + _attend_nb(xe, xe, B, k, k, pad, heads, W, at + 8)
        yi = _norm(it, W[at + 2], W[at + 3])
        it = it + _attend_nb(yi, yi, B, 2, 2, no_pad, heads, W, at + 14)
        xe, yi = _norm(e, W[at + 4], W[at + 5]), _norm(it, W[at + 6], W[at + 7])
        e2 = e + _attend_nb(xe, yi, B, k, 2, no_pad, heads, W, at + 20)
        it2 = it + _attend_nb(yi, xe, B, 2, k, pad, heads, W, at + 26)
        e = e2 + _feed_forward_nb(e2, W, at + 32)
        it = it2 + _feed_forward_nb(it2, W, at + 38)
    at = 8 + 44 * blocks
    e, it = _norm(e, W[at], W[at + 1]), _norm(it, W[at + 2], W[at + 3])
    ae = _linear(e, W[at + 4], W[at + 5])
    ai = _linear(it, W[at + 6], W[at + 7])
    logits = np.empty((B, 2 * k), np.float32)
    root = math.sqrt(d)
    for bb in range(B):
        for i in range(k):
            for r in range(2):
                if not mask[bb, 2 * i + r]:
                    logits[bb, 2 * i + r] = MASKED_LOGIT
                    continue
                acc = 0.0
                for c in range(d):
                    acc += ae[bb * k + i, c] * ai[bb * 2 + r, c]
                logits[bb, 2 * i + r] = acc / root
    head = np.zeros((B, 2 * d), np.float32)
    for bb in range(B):
        live = 0
        for i in range(k):
            if not pad[bb, i]:
                live += 1
                for c in range(d):
                    head[bb, c] += e[bb * k + i, c]
        for c in range(d):
            head[bb, c] /= max(live, 1)
            head[bb, d + c] = 0.5 * (it[bb * 2, c] + it[bb * 2 + 1, c])
    value = _linear(_relu(_linear(head, W[at + 8], W[at + 9])), W[at + 10], W[at + 11])
    return logits, value[:, 0].copy()


def set_blas_threads(n: int) -> bool:
    """Set the threads of the BLAS that numba's ``np.dot`` calls (scipy's OpenBLAS) to ``n``;
    False if that library is not found (then it keeps its own setting). Like torch's intra-op
    threads, extra BLAS threads only wait on each other on SRP's small batches (on a busy 2-core
    machine a 34-row forward pass took 38 ms with scipy's default threads and 4.7 ms with one)."""
    import ctypes
    from pathlib import Path

    import scipy
    import scipy.linalg.cython_blas  # noqa: F401  (loads the library)

    libs = sorted((Path(scipy.__file__).parent.parent / "scipy.libs").glob("libscipy_openblas*.so*"))
    for lib in libs:
        setter = getattr(ctypes.CDLL(str(lib)), "scipy_openblas_set_num_threads", None)
        if setter is not None:
            setter(int(n))
            return True
    return False


class FastForward:
    """``PackingTransformer.forward`` for inference, compiled with numba on a float32 snapshot of
    the model's weights: same inputs and outputs (as numpy arrays), equal to the torch forward
    pass to float32 rounding (``tests/policy/test_fast_forward.py``), ~5-30x faster on the few-row
    batches of SRP's rollouts. Rebuild it after changing the model's weights."""

    def __init__(self, model: PackingTransformer):
        from numba.typed import List

        cfg = model.config
        self.heads, self.blocks = cfg.heads, cfg.blocks
        p = {n: t.detach().cpu().to(torch.float32).numpy() for n, t in model.state_dict().items()}
        d = cfg.embed
        flat: list[np.ndarray] = []

        def lin(name, w=None, b=None):
            w = p[name + ".weight"] if w is None else w
            b = p[name + ".bias"] if b is None else b
            flat.extend((np.ascontiguousarray(w.T), b.reshape(1, -1).copy()))

        def norm(name):
            flat.extend((p[name + ".weight"].reshape(1, -1).copy(), p[name + ".bias"].reshape(1, -1).copy()))

        def mha(name):
            w, b = p[name + ".in_proj_weight"], p[name + ".in_proj_bias"]
            lin(name, w[:d], b[:d])
            lin(name, w[d:], b[d:])
            lin(name + ".out_proj")

        for name in ("ems_in.0", "ems_in.2", "item_in.0", "item_in.2"):
            lin(name)
        for n in range(cfg.blocks):
            b = f"blocks.{n}."
            for name in ("norm_e", "norm_i", "norm_e2", "norm_i2"):
                norm(b + name)
            for name in ("self_e", "self_i", "cross_e", "cross_i"):
                mha(b + name)
            for name in ("ff_e", "ff_i"):
                norm(b + name + ".0")
                lin(b + name + ".1")
                lin(b + name + ".3")
        norm("norm_e")
        norm("norm_i")
        for name in ("actor_ems", "actor_item", "critic.0", "critic.2"):
            lin(name)
        self.weights = List(flat)

    def __call__(self, ems: np.ndarray, item: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(logits (B, 2k), value (B,))`` of ``ems (B, k, 8)``, ``item (B, 2, 3)`` and bool
        ``mask (B, 2k)``, as ``PackingTransformer.forward``."""
        ems = np.ascontiguousarray(ems, np.float32)
        item = np.ascontiguousarray(item, np.float32)
        mask = np.ascontiguousarray(mask, np.bool_)
        if ems.ndim != 3 or item.shape != (ems.shape[0], 2, 3) or mask.shape != (ems.shape[0], 2 * ems.shape[1]):
            raise ValueError(f"bad input shapes: ems {ems.shape}, item {item.shape}, mask {mask.shape}")
        return _forward_nb(ems, item, mask, self.weights, self.heads, self.blocks)
