"""``LearnedPolicy``: the trained packing transformer behind the ``Policy`` protocol (CPU).

    from tamp.policy import LearnedPolicy
    policy = LearnedPolicy.load("policies/gopt_rs64")    # greedy; sample=True to sample

``select`` scores any number of EMS candidates (the weights do not depend on ``k``);
``value(state, item)`` is the current utilisation plus the critic's estimate of the
utilisation still to come with ``item`` arriving next; ``rank_items`` orders lookahead items
by that value. For an item with no stable candidate (the end of an SRP rollout) ``value`` is
the bin's value for what comes next, ``terminal_value`` (one of ``TERMINAL_CRITICS``).
The network runs through ``FastForward`` (the compiled forward pass of the same weights) unless
``fast=False``.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
import torch
from numba import njit

from tamp.packing.ems import Candidates, candidates, stable_rows, stable_rows_of
from tamp.packing.env import DEFAULT_ENV_K, SLOT_FEATURES, ems_features, item_features
from tamp.packing.spec import PRESETS, BinSpec, Item
from tamp.packing.state import BinState

from .checkpoint import load_policy_model
from .model import FastForward, PackingTransformer, set_blas_threads

DEFAULT_POLICY = "policies/gopt_rs64"
# the value of a bin whose last item has no stable candidate (see LearnedPolicy.terminal_value)
TERMINAL_CRITICS = ("arrivals", "fit-mean", "unmasked", "utilization")
ARRIVAL_SAMPLE = 48     # cartons of a real-sized spec's generator that stand for its next arrival
ARRIVAL_SEED = 4_242    # ... drawn once, from this seed (not a test sequence's)
# states a policy remembers the network's outputs for (SRP's rollouts revisit bins: on three
# test-set sequences 82 distinct final bins among 250 failed rollouts, 351 of 718 decisions)
CACHE_STATES = 4096


def state_key(state: BinState) -> tuple:
    """What the network's inputs for ``state`` depend on: its spec and surface maps (heightmap,
    fine heights, feasibility), the maps as a 128-bit digest (two independent 64-bit lanes)."""
    if not state.heightmap.shape == state.height_q.shape == state.feasible.shape:
        raise ValueError(f"bin maps of different shapes: {state.heightmap.shape}, {state.height_q.shape}, "
                         f"{state.feasible.shape}")
    return state.spec, _digest(np.ascontiguousarray(state.heightmap).ravel(),
                               np.ascontiguousarray(state.height_q).ravel(),
                               np.ascontiguousarray(state.feasible).ravel())


_P1, _P2, _P3 = np.uint64(0x9E3779B185EBCA87), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9)


@njit(cache=True, inline="always")
def _mix(h1, h2, v):
    h1 = (h1 ^ v) * _P1
    h1 ^= h1 >> np.uint64(29)
    h2 = h2 + v * _P2
    h2 = ((h2 << np.uint64(31)) | (h2 >> np.uint64(33))) * _P3
    return h1, h2


@njit(cache=True)
def _digest(hm, hq, fm):
    """(lane 1, lane 2) of the three maps of one bin, cell by cell: one word ``hq | hm << 32 |
    fm << 63`` a cell while that is one-to-one (``0 <= hq < 2**32 - 1``, ``0 <= hm < 2**31``), the three
    values in turn otherwise (a cache key's hash, several times faster than hashlib's)."""
    h1, h2 = np.uint64(0x27D4EB2F165667C5), np.uint64(0x85EBCA77C2B2AE63)
    for i in range(hq.shape[0]):
        if 0 <= hq[i] < 4294967295 and 0 <= hm[i] < 2147483648:
            v = np.uint64(hq[i]) | (np.uint64(hm[i]) << np.uint64(32)) | (np.uint64(1 if fm[i] else 0) << np.uint64(63))
            h1, h2 = _mix(h1, h2, v)
        else:
            h1, h2 = _mix(h1, h2, np.uint64(0xFFFFFFFFFFFFFFFF))
            h1, h2 = _mix(h1, h2, np.uint64(hq[i]))
            h1, h2 = _mix(h1, h2, np.uint64(hm[i]))
            h1, h2 = _mix(h1, h2, np.uint64(1 if fm[i] else 0))
    h1, h2 = _mix(h1, h2, np.uint64(hq.shape[0]))
    for _ in range(2):  # avalanche
        h1 ^= h2 >> np.uint64(31)
        h1 *= _P2
        h2 ^= h1 >> np.uint64(29)
        h2 *= _P1
    return h1, h2


class LearnedPolicy:
    """Args: ``model`` (a ``PackingTransformer``), ``sample`` (draw from the masked softmax instead
    of the argmax), ``seed`` (for sampling), ``k`` (EMS candidates used by ``value``/``rank_items``),
    ``terminal`` (the critic of a bin whose item has no stable candidate, one of
    ``TERMINAL_CRITICS``; see ``terminal_value``), ``card`` (the model card, kept for reports),
    ``fast`` (run the network through ``FastForward``, the numba-compiled forward pass, equal
    to the torch one to float32 rounding; False: through torch).

    The policy remembers the network's outputs for the last ``CACHE_STATES`` (state, items)
    pairs and terminal bins, keyed by ``state_key``: the values and decisions are the ones an
    uncached call computes (the same forward pass on the same inputs). Do not change the
    model's weights after construction (make a new policy, or call ``clear_cache``, which also
    takes a new snapshot of the weights for ``FastForward``)."""

    name = "learned"

    def __init__(self, model: PackingTransformer, *, sample: bool = False, seed: int = 0, k: int = DEFAULT_ENV_K,
                 terminal: str = "arrivals", card: dict | None = None, fast: bool = True):
        if terminal not in TERMINAL_CRITICS:
            raise ValueError(f"unknown terminal critic {terminal!r}; choose from {', '.join(TERMINAL_CRITICS)}")
        self.model = model.eval()
        self.sample = sample
        self.k = k
        self.terminal = terminal
        self.card = card or {}
        self._fast = FastForward(self.model) if fast else None
        self.gen = torch.Generator().manual_seed(seed)
        self._arrivals: dict = {}  # spec -> (item types as Items, their arrival probabilities)
        self._arrival_items: list | None = None  # use_arrivals' items
        self._scores: OrderedDict = OrderedDict()  # (state_key, k, items) -> _score_items output
        self._terminal: OrderedDict = OrderedDict()  # (state_key, terminal, k, blocked) -> critic term

    def clear_cache(self) -> None:
        """Forget the remembered network outputs (after changing the model's weights)."""
        self._scores.clear()
        self._terminal.clear()
        if self._fast is not None:
            self._fast = FastForward(self.model)

    def forward(self, ems: np.ndarray, item: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The network on ``_arrays`` inputs: ``(logits (B, 2k), values (B,))`` as float32 arrays."""
        if self._fast is not None:
            return self._fast(ems, item, mask)
        with torch.inference_mode():
            logits, v = self.model(torch.from_numpy(ems), torch.from_numpy(item), torch.from_numpy(mask))
        return logits.numpy(), v.numpy()

    @staticmethod
    def _remember(cache: OrderedDict, key, value):
        cache[key] = value
        if len(cache) > CACHE_STATES:
            cache.popitem(last=False)
        return value

    @classmethod
    def load(cls, path=DEFAULT_POLICY, threads: int | None = 1, **kwargs) -> "LearnedPolicy":
        """Load ``path`` (``NAME``, ``NAME.safetensors`` or ``NAME.json``); ValueError if it is bad.

        ``threads`` sets torch's intra-op threads and those of the BLAS that ``FastForward``
        calls, for the whole process (None: leave them). A decision is a forward pass over a few
        small tensors, where extra threads only add synchronisation: on a busy 2-core machine SRP
        planning with the learned policy ran 60-80x slower with 2 torch threads than with 1."""
        if threads is not None:
            torch.set_num_threads(threads)
            set_blas_threads(threads)
        model, card = load_policy_model(path)
        kwargs.setdefault("k", int(card.get("k", DEFAULT_ENV_K)))
        policy = cls(model, card=card, **kwargs)
        policy.warm_up()
        return policy

    def warm_up(self) -> None:
        """Score one item in an empty bin and forget it: compiles (or loads from numba's cache)
        the kernels of a decision now, not inside the first decision's planning time (a cold
        cache takes tens of seconds)."""
        spec = PRESETS.get(self.card.get("preset"), PRESETS["rs64"])  # the bin it was trained on
        self.item_values(BinState(spec), [Item(0, (1, 1, 1))])
        self.clear_cache()

    @staticmethod
    def _batch(spec: BinSpec, rows: list[tuple[Candidates, Item, np.ndarray]]):
        """``_arrays`` as torch tensors (the model's inputs)."""
        return tuple(torch.from_numpy(a) for a in LearnedPolicy._arrays(spec, rows))

    @staticmethod
    def _arrays(spec: BinSpec, rows: list[tuple[Candidates, Item, np.ndarray]]):
        """Network inputs for ``(candidates, item, mask (2k,))`` rows, cut to the live EMS
        (candidates pad at the end, so dropping trailing padding keeps action indices)."""
        shapes = {c.ems.shape for c, _, _ in rows}
        if len(shapes) > 1:  # candidates of different k: row by row
            return LearnedPolicy._arrays_by_row(spec, rows)
        boxes = np.stack([c.ems for c, _, _ in rows])  # (B, K, 6)
        live = np.flatnonzero(boxes.any(2).any(0))
        k = max(1, int(live[-1]) + 1 if live.size else 1)
        boxes = boxes[:, :k]
        corner = np.stack([c.corner[:k] for c, _, _ in rows])
        L, W, H = spec.size_cells
        ems = np.zeros((len(rows), k, SLOT_FEATURES), np.float32)
        ems[..., :6] = boxes / np.array([L, W, H, L, W, H], np.float64)  # as ems_features, all rows at once
        slot_live = boxes[..., 3] > 0
        ems[..., 6] = (corner & 1) * slot_live
        ems[..., 7] = ((corner >> 1) & 1) * slot_live
        dims = np.array([it.dims for _, it, _ in rows], np.float64)
        item = np.empty((len(rows), 2, 3), np.float32)  # as item_features
        item[:, 0] = dims / (L, W, H)
        item[:, 1] = dims[:, [1, 0, 2]] / (L, W, H)
        mask = np.stack([m[:2 * k] for _, _, m in rows]).astype(np.bool_, copy=False)
        return ems, item, mask

    @staticmethod
    def _arrays_by_row(spec: BinSpec, rows: list[tuple[Candidates, Item, np.ndarray]]):
        """``_arrays`` with ``ems_features`` and ``item_features`` row by row (any mix of k)."""
        k = max(1, max(int(np.flatnonzero(c.ems.any(1))[-1]) + 1 if c.ems.any() else 1 for c, _, _ in rows))
        ems = np.zeros((len(rows), k, SLOT_FEATURES), np.float32)
        item = np.zeros((len(rows), 2, 3), np.float32)
        mask = np.zeros((len(rows), 2 * k), np.bool_)
        for n, (c, it, m) in enumerate(rows):
            live = min(k, c.ems.shape[0])
            ems[n, :live] = ems_features(spec, c.ems[:live], c.corner[:live])
            item[n] = item_features(spec, it)
            mask[n, :2 * live] = m[:2 * live]
        return ems, item, mask

    def _pick(self, logits: np.ndarray, mask: np.ndarray) -> int:
        """The action of one row's ``logits``: the argmax (first on ties), or a draw from the
        softmax when sampling; never a masked one."""
        if self.sample:
            a = int(torch.multinomial(torch.softmax(torch.from_numpy(logits), -1), 1, generator=self.gen))
        else:
            a = int(np.argmax(logits))
        if a >= mask.shape[0] or not mask[a]:  # unreachable unless every admitted logit underflowed; never leave the mask
            a = int(np.flatnonzero(mask)[0])
        return a

    def select(self, state: BinState, item: Item, cands: Candidates, mask: np.ndarray) -> int:
        if cands.ems is None:
            raise ValueError("the learned policy needs EMS candidates (mode='ems'), not exhaustive positions")
        if not np.any(mask):
            raise ValueError(f"no stable candidate for item {item.id}; nothing to select")
        logits, _ = self.forward(*self._arrays(state.spec, [(cands, item, np.asarray(mask, np.bool_))]))
        return self._pick(logits[0], mask)

    def _score_items(self, state: BinState, items: list[Item], k: int | None = None):
        """Candidates (``k`` slots, default the policy's), masks, logits and critic values of the
        items that have a stable candidate (remembered per state and items; callers must not
        modify what it returns)."""
        k = k or self.k
        key = (state_key(state), k, tuple((it.dims, it.size) for it in items))
        hit = self._scores.get(key)
        if hit is not None:
            self._scores.move_to_end(key)
            rows, where, logits, v = hit
            # the remembered rows hold the items of the call that computed them: same sizes, maybe other ids
            return [(c, items[n], m) for (c, _, m), n in zip(rows, where)], where, logits, v
        rows, where = stable_rows_of(state, items, k)
        if not rows:
            return self._remember(self._scores, key, (rows, where, None, None))
        logits, v = self.forward(*self._arrays(state.spec, rows))
        return self._remember(self._scores, key, (rows, where, logits, v))

    def item_values(self, state: BinState, items: list[Item]) -> np.ndarray:
        """(len(items),) critic values ``utilisation + V(state, item)``; -inf where an item has no
        stable candidate. One batched forward pass."""
        _, where, _, v = self._score_items(state, items)
        values = np.full(len(items), -np.inf)
        if where:
            values[where] = state.utilization + v
        return values

    def select_among(self, state: BinState, items: list[Item], k: int | None = None):
        """Lookahead decision in one forward pass: the item with the highest critic value and its
        action. Returns ``(index into items, candidates, mask, action)``, or None if no item has a
        stable candidate."""
        rows, where, logits, v = self._score_items(state, items, k)
        if not rows:
            return None
        j = int(np.argmax(v))
        c, _, m = rows[j]
        return where[j], c, m, self._pick(logits[j], m)

    def value(self, state: BinState, item: Item | None) -> float:
        """Expected final utilisation with ``item`` arriving next; if ``item`` is None or has no
        stable candidate, ``terminal_value(state, item)``."""
        if item is not None:
            v = self.item_values(state, [item])[0]
            if np.isfinite(v):
                return float(v)
        return self.terminal_value(state, item)

    def terminal_value(self, state: BinState, blocked: Item | None = None) -> float:
        """Expected final utilisation of ``state`` when ``blocked`` (None: no item) cannot be placed
        and stays outside the bin, by ``self.terminal``:

        * ``arrivals``: the next arrival is drawn from the preset's item types (uniformly, as the
          sequences are; ``_arrival_types`` says what stands for them with real-sized cartons or
          ``use_arrivals``): utilisation + sum over types of P(type) * V(state, type), where a
          type with no stable candidate adds 0 (the episode would end with it).
        * ``fit-mean``: utilisation + the mean V over the types that have a stable candidate
          (the utilisation if none has).
        * ``unmasked``: utilisation + V(state, blocked) evaluated with the candidates that fit the
          bin geometrically in place of the (empty) LBCP mask; the utilisation if ``blocked`` is None.
        * ``utilization``: the utilisation alone (the critic term then adds nothing UCB1 can use).
        """
        u = state.utilization
        if self.terminal == "utilization" or (self.terminal == "unmasked" and blocked is None):
            return u
        key = (state_key(state), self.terminal, self.k,
               (blocked.dims, blocked.size) if self.terminal == "unmasked" else None)
        term = self._terminal.get(key)
        if term is None:
            term = self._remember(self._terminal, key, self._terminal_term(state, blocked))
        else:
            self._terminal.move_to_end(key)
        return u + term

    def _terminal_term(self, state: BinState, blocked: Item | None) -> float:
        """The critic's part of ``terminal_value`` (what it adds to the utilisation)."""
        if self.terminal == "unmasked":
            c = candidates(state, blocked, self.k)
            _, v = self.forward(*self._arrays(state.spec, [(c, blocked, np.asarray(c.fits, np.bool_))]))
            return float(v[0])
        types, p = self._arrival_types(state.spec)
        rows, where = stable_rows_of(state, types, self.k)
        if not rows:
            return 0.0
        _, v = self.forward(*self._arrays(state.spec, rows))
        w = p[where]
        if self.terminal == "fit-mean":
            return float(np.dot(w, v) / w.sum())
        return float(np.dot(w, v))

    def use_arrivals(self, items: list[Item]) -> None:
        """Take the ``arrivals`` critic's next-arrival distribution from ``items`` (e.g. an items file,
        for a bin without an item set of its own) instead of the spec's item set."""
        if not items:
            raise ValueError("use_arrivals: no items to draw arrivals from")
        self._arrival_items = list(items)
        self._arrivals.clear()
        self._terminal.clear()

    def _arrival_types(self, spec: BinSpec) -> tuple[list[Item], np.ndarray]:
        """The next arrival's sizes up to a swap of l and w (the same placements, so about the same
        value: 40 instead of 64 forward rows on rs64) and their probabilities, summing to 1: the
        items given to ``use_arrivals``, else for a spec of real-sized cartons ``ARRIVAL_SAMPLE`` of
        its generator's (its sizes are too many to enumerate: 137,904 on the pallet), else the
        spec's item types."""
        if spec not in self._arrivals:
            items = self._arrival_items
            if items is None and spec.item_range_mm:
                from tamp.packing.sequences import generate_sequence

                items = generate_sequence(spec, ARRIVAL_SAMPLE, ARRIVAL_SEED)
            if items is None and not spec.has_item_set:
                raise ValueError(f"bin {spec.name!r} defines no item set for the arrivals critic: give the "
                                 f"items (--items), or --terminal-critic utilization")
            dims = spec.types() if items is None else [it.dims for it in items]
            counts: dict[tuple[int, int, int], int] = {}
            for l, w, h in dims:
                key = (min(l, w), max(l, w), h)
                counts[key] = counts.get(key, 0) + 1
            total = sum(counts.values())
            self._arrivals[spec] = ([Item(n, d) for n, d in enumerate(counts)],
                                    np.array([c / total for c in counts.values()]))
        return self._arrivals[spec]

    def rank_items(self, state: BinState, items: list[Item]) -> list[int]:
        """Indices into ``items``, best first by critic value; items with no stable candidate
        come last (in their given order)."""
        values = self.item_values(state, items)
        return [int(i) for i in np.argsort(-values, kind="stable")]


@torch.inference_mode()
def greedy_utilization(model: PackingTransformer, spec: BinSpec, sequences: list[list[Item]],
                       k: int = DEFAULT_ENV_K) -> np.ndarray:
    """Final utilisation of each sequence packed greedily, all sequences batched per forward pass."""
    states = [BinState(spec) for _ in sequences]
    pos = [0] * len(sequences)
    live = list(range(len(sequences)))
    while live:
        rows, nxt = stable_rows(((s, states[s], sequences[s][pos[s]]) for s in live if pos[s] < len(sequences[s])), k)
        if not rows:
            break
        logits, _ = model(*LearnedPolicy._batch(spec, rows))
        actions = torch.argmax(logits, -1).numpy()
        for (c, it, m), s, a in zip(rows, nxt, actions):
            states[s].place(it, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]), check=False)
            pos[s] += 1
        live = nxt
    return np.array([s.utilization for s in states])
