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

import torch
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
