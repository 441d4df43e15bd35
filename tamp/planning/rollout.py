"""Packing a set of items with a policy: critic-ranked order, policy placement, LBCP mask.

The critic ranks the items (``policy.rank_items(state, items)`` when the policy has one,
otherwise ``policy.value(state, item)`` per item, ties broken by larger volume first, then
smaller id); the best-ranked item that has a stable candidate is placed by
``policy.select`` among its LBCP-stable EMS candidates; repeat until every item is in or
none fits. A policy with ``select_among`` (the learned one) does the ranking and the choice of
placement in one call, from one batched forward pass.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tamp.packing.ems import DEFAULT_K, candidates, stable_mask, stable_rows_of
from tamp.packing.spec import Item
from tamp.packing.state import BinState, Placement


def rank_items(policy, state: BinState, items: list[Item]) -> list[Item]:
    """``items`` best first by the policy's critic (see module docstring)."""
    if len(items) <= 1:
        return list(items)
    ranker = getattr(policy, "rank_items", None)
    if ranker is not None:
        return _as_order(ranker(state, list(items)), items)
    scores = [float(policy.value(state, it)) for it in items]
    order = sorted(range(len(items)), key=lambda n: (-scores[n], -items[n].volume, items[n].id))
    return [items[n] for n in order]


def _as_order(ranked, items: list[Item]) -> list[Item]:
    """Accept a ranking as Items best first, as indices best first, or as scores (higher = better)."""
    ranked = list(ranked)
    if len(ranked) != len(items):
        raise ValueError(f"rank_items returned {len(ranked)} entries for {len(items)} items")
    if all(isinstance(r, Item) for r in ranked):
        return ranked
    arr = np.asarray(ranked)
    if np.issubdtype(arr.dtype, np.integer) and sorted(arr.tolist()) == list(range(len(items))):
        return [items[int(n)] for n in arr]
    order = sorted(range(len(items)), key=lambda n: (-float(arr[n]), items[n].id))
    return [items[n] for n in order]


def place_with_policy(state: BinState, item: Item, policy, k: int = DEFAULT_K, choice: int = 0) -> Placement | None:
    """Place ``item`` (in place) where the policy picks among its stable candidates; None if none.

    ``choice`` n > 0 takes the policy's (n+1)-th preference (its pick with the first n picks masked).
    """
    cands = candidates(state, item, k)
    mask = stable_mask(state, item, cands)
    for _ in range(choice + 1):
        if not mask.any():
            return None
        a = _selected(policy, state, item, cands, mask)
        mask = mask.copy()
        mask[a] = False
    return _place_at(state, item, cands, a)


def _selected(policy, state: BinState, item: Item, cands, mask: np.ndarray) -> int:
    """The policy's action among the stable candidates; ValueError if it picks a masked one."""
    a = int(policy.select(state, item, cands, mask))
    if not mask[a]:
        raise ValueError(f"policy {getattr(policy, 'name', policy)!r} chose masked action {a} for item {item.id}")
    return a


def _place_at(state: BinState, item: Item, cands, a: int) -> Placement:
    """Place ``item`` (in place) at candidate ``a`` (checked stable by the caller's mask)."""
    return state.place(item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]), check=False).placement


class PlacedBy:
    """A policy with the critic of ``critic`` (its item ranking and ``value``) and the placements
    of ``placer``; ``order="volume"`` ranks the items largest volume first (then smaller id)
    instead of by the critic. SRP's fallback rollout (``MCTSConfig.fallback``)."""

    def __init__(self, critic, placer, order: str = "critic"):
        if order not in ("critic", "volume"):
            raise ValueError(f"unknown rollout order {order!r}; use 'critic' or 'volume'")
        self.critic, self.placer, self.order = critic, placer, order
        self.name = f"{getattr(critic, 'name', 'critic')}+{getattr(placer, 'name', 'placer')}"

    def rank_items(self, state: BinState, items: list[Item]) -> list[Item]:
        if self.order == "volume":
            return sorted(items, key=lambda it: (-it.volume, it.id))
        return rank_items(self.critic, state, items)

    def value(self, state: BinState, item: Item | None) -> float:
        return self.critic.value(state, item)

    def select(self, state: BinState, item: Item, cands, mask: np.ndarray) -> int:
        return self.placer.select(state, item, cands, mask)


@dataclass
class RolloutResult:
    """What a rollout did: ``packed`` (item, placement) in order, ``remaining`` items left out."""

    packed: list[tuple[Item, Placement]]
    remaining: list[Item]

    def has_packed(self, item_id: int) -> bool:
        return any(it.id == item_id for it, _ in self.packed)


def pack_items(state: BinState, items: list[Item], policy, k: int = DEFAULT_K,
               first: Item | None = None, first_choice: int = 0) -> RolloutResult:
    """Pack ``items`` into ``state`` (in place) in critic order while any of them fits.

    ``first`` (one of ``items``), when given, is tried before all others, at the policy's
    ``first_choice``-th next-best placement.
    """
    remaining = list(items)
    packed: list[tuple[Item, Placement]] = []
    if first is not None:
        placement = place_with_policy(state, first, policy, k, first_choice)
        if placement is not None:
            packed.append((first, placement))
            remaining.remove(first)
    choose = getattr(policy, "select_among", None)  # rank and place in one network call
    while remaining:
        if choose is not None:
            pick = choose(state, remaining, k)
            if pick is None:
                break
            j, c, _, a = pick
            item = remaining.pop(j)
            packed.append((item, _place_at(state, item, c, a)))
            continue
        ranked = rank_items(policy, state, remaining)
        rows, _ = stable_rows_of(state, ranked, k)  # what place_with_policy computes, for all at once
        if not rows:
            break
        cands, item, mask = rows[0]  # the best-ranked item that has a stable candidate
        packed.append((item, _place_at(state, item, cands, _selected(policy, state, item, cands, mask))))
        remaining.remove(item)
    return RolloutResult(packed, remaining)
