"""Decision-time search over the learned actor: Monte-Carlo rollouts with common random numbers.

    from tamp.policy import LearnedPolicy
    from tamp.policy.search import RolloutSearch
    policy = RolloutSearch(LearnedPolicy.load(), actions=4, rollouts=8, horizon=3)

``select`` takes the actor's ``actions`` best admitted actions for the arriving item. After
each, it draws ``rollouts`` futures of ``horizon`` items from the preset's arrival model
(uniform over its types, as the sequences are generated) and packs them greedily with the
actor; a future scores the utilisation it reached plus the critic's value of the state it
stopped in (the utilisation alone if no item fitted). The action with the best mean score
wins. Every action sees the same futures (common random numbers), so the comparison is
between the actions rather than between the luck of their draws. All rollout states of one
step go through the network in one batched forward pass: ``horizon + 1`` passes a decision.

Only the current item is known (lookahead ``K = 1``): the futures are samples, not the
sequence. ``value``, ``item_values`` and ``rank_items`` are the wrapped policy's.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from tamp.packing.ems import Candidates, stable_rows
from tamp.packing.spec import Item
from tamp.packing.state import BinState

if TYPE_CHECKING:  # torch is imported on first use, so parsing options does not load it
    from .learned import LearnedPolicy

ROLLOUT_ID_BASE = 2_000_000_000  # ids of imagined items: above any real sequence, inside the int32 owner map


def parse_search(text: str | None) -> tuple[int, int, int] | None:
    """``"M,R,T"`` -> ``(M, R, T)`` (the command-line form); None stays None. ValueError naming
    the text if it is bad."""
    if text is None:
        return None
    try:
        m, r, t = (int(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"--search must be three integers M,R,T (e.g. 4,8,3), got {text!r}") from None
    if m < 1 or r < 1 or t < 0:
        raise ValueError(f"--search {text!r}: M and R must be >= 1 and T >= 0")
    return m, r, t


class RolloutSearch:
    """Args: ``policy`` (a ``LearnedPolicy``, used greedily), ``actions`` (top actor actions
    compared, >= 1; 1 = the actor alone), ``rollouts`` (futures per action, >= 1), ``horizon``
    (imagined items per future, >= 0; 0 = one-step lookahead on the critic), ``seed``."""

    def __init__(self, policy: LearnedPolicy, actions: int = 4, rollouts: int = 8, horizon: int = 3, seed: int = 0):
        for name, v, lo in (("actions", actions, 1), ("rollouts", rollouts, 1), ("horizon", horizon, 0)):
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"rollout search: {name} must be an integer >= {lo}, got {v!r}")
        if not hasattr(policy, "model"):  # it rolls out the actor and bootstraps with the critic
            raise ValueError(f"rollout search needs the learned policy, not {getattr(policy, 'name', policy)!r}")
        self.policy = policy
        self.actions, self.rollouts, self.horizon = actions, rollouts, horizon
        self.rng = np.random.default_rng(seed)
        self.name = f"learned+search({actions},{rollouts},{horizon})"

    def value(self, state: BinState, item: Item | None) -> float:
        return self.policy.value(state, item)

    def item_values(self, state: BinState, items: list[Item]) -> np.ndarray:
        return self.policy.item_values(state, items)

    def rank_items(self, state: BinState, items: list[Item]) -> list[int]:
        return self.policy.rank_items(state, items)

    def _forward(self, spec, rows):
        import torch

        with torch.inference_mode():
            logits, v = self.policy.model(*self.policy._batch(spec, rows))
        return logits.numpy(), v.numpy()

    def select(self, state: BinState, item: Item, cands: Candidates, mask: np.ndarray) -> int:
        if cands.ems is None:
            raise ValueError("rollout search needs EMS candidates (mode='ems'), not exhaustive positions")
        mask = np.asarray(mask, np.bool_)
        if not mask.any():
            raise ValueError(f"no stable candidate for item {item.id}; nothing to select")
        spec = state.spec
        logits = self._forward(spec, [(cands, item, mask)])[0][0]
        admitted = np.flatnonzero(mask[:logits.shape[0]])
        top = admitted[np.argsort(-logits[admitted], kind="stable")][:self.actions]
        if top.size == 1:
            return int(top[0])
        R, k = self.rollouts, self.policy.k
        types = spec.types()
        futures = self.rng.integers(len(types), size=(R, self.horizon + 1))
        states = []
        for a in top:
            after = state.copy()
            after.place(item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]), check=False)
            states += [after.copy() for _ in range(R)]
        score = np.array([s.utilization for s in states])
        live = list(range(len(states)))
        for t in range(self.horizon + 1):
            imagined = ((i, states[i], Item(ROLLOUT_ID_BASE + t, types[futures[i % R, t]])) for i in live)
            rows, nxt = stable_rows(imagined, k)
            if not rows:
                break
            lg, v = self._forward(spec, rows)
            for (c, it, _), i, row, vi in zip(rows, nxt, lg, v):
                if t == self.horizon:  # bootstrap: what the critic expects from here
                    score[i] = states[i].utilization + vi
                else:
                    a = int(np.argmax(row))
                    states[i].place(it, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]), check=False)
                    score[i] = states[i].utilization
            live = nxt
        return int(top[np.argmax(score.reshape(top.size, R).mean(1))])
