"""Monte Carlo Tree Search over unpack sets (founding paper Sec. III-D.1).

A node is (the ordered items unpacked so far, the reduced bin); an edge unpacks one directly
unpackable item, whose LBCP leaves the bin with it (``BinState.remove`` restores the maps
exactly). Selection is UCB1 (``eta``); expansion unpacks a random directly unpackable item
(at most ``max_children`` children a node, never two nodes with the same unpacked set, depth
at most ``min(max_depth, free staging slots)``); the rollout packs the staged, unpacked and
new items in critic order with the policy (and, if that fails, with the new item first: the
rollout returns the better packing order); the reward is ``w_v * critic + utilisation``.

The search stops at the first successful rollout: every item packed, or the new item packed
and the utilisation at least ``t_uti`` and higher than before (the unpacked items that did
not fit stay staged: a replacement, which must raise the utilisation). With
``replacement_nodes`` it searches on after the first replacement and keeps the best one.
It fails after ``max_nodes`` nodes (the root included).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tamp.packing.ems import DEFAULT_K
from tamp.packing.spec import Item
from tamp.packing.state import BinState

from .heuristics import POLICY_NAMES, heuristic_policy
from .operations import Pack, Unpack, assign_slots
from .rollout import PlacedBy, RolloutResult, pack_items

# fallback rollouts measured to raise MCTS success (docs/results/srp.md); MCTSConfig's own
# default stays the paper's search, callers opt in (tamp eval srp, the cell's episodes)
DEFAULT_FALLBACK = "dbl-gap:volume,hm:volume"


@dataclass(frozen=True)
class MCTSConfig:
    """Search settings; the paper's budget (100 nodes, 3 children, depth 6, eta 1, T_uti 0.8).

    ``w_v`` weighs the critic in the rollout reward. Both critics used here are on the
    utilisation scale (the heuristic value is the utilisation, the learned one the expected
    final utilisation, for the final bin of a failed rollout ``LearnedPolicy.terminal_value``);
    there 50 beats the paper's 5 for both (docs/results/srp.md: with eta = 1, a larger weight
    makes UCB1 exploit good unpack sets and search deeper). ``new_item_first`` = n: when the critic-ordered
    rollout of a node fails, also roll out with the new item packed first, at each of the
    policy's n best placements in turn, and keep the best (0 = the paper's single rollout).
    ``cpu_budget_s``: give up (no plan) once the search has used that much process CPU time
    (None = only the node budget); a robot cell waiting on the planner sets it.
    ``replacement_nodes`` = n: after the first replacement (a success that leaves unpacked items
    staged), search up to n more nodes (within ``max_nodes``) and return the replacement with the
    highest utilisation, or a rollout that packs every item if one turns up (0 = the paper: stop
    at the first success).
    ``fallback`` = "PLACER[:ORDER][,PLACER[:ORDER]...]" (e.g. ``"dbl-gap:volume"``): when every
    rollout of a node above fails, roll out once more with the placements of that heuristic
    (``tamp.planning.heuristics``), the items ranked by the policy's critic (``critic``, the
    default) or largest volume first (``volume``), then with the next one while none succeeds;
    the reward keeps the policy's critic ("" = off).
    ``refill``: when a node's rollout is a replacement (unpacked items left staged), also run the
    node's other rollouts (new item first, the fallback) and keep the best success: one that packs
    every item, else the fullest (False = stop at the first successful rollout).
    ``fixed``: ids of packed items the search must not unpack (e.g. ones the robot could not pick:
    the cell's feedback from grounding a plan).
    """

    max_nodes: int = 100
    max_children: int = 3
    max_depth: int = 6
    eta: float = 1.0
    w_v: float = 50.0
    t_uti: float = 0.8
    k: int = DEFAULT_K
    new_item_first: int = 1
    cpu_budget_s: float | None = None
    replacement_nodes: int = 0
    fallback: str = ""
    refill: bool = False
    fixed: frozenset = frozenset()

    def __post_init__(self):
        for name in ("max_nodes", "max_children", "k"):
            if getattr(self, name) < 1:
                raise ValueError(f"MCTS {name} must be >= 1, got {getattr(self, name)}")
        if self.max_depth < 0:
            raise ValueError(f"MCTS max_depth must be >= 0, got {self.max_depth}")
        if self.replacement_nodes < 0:
            raise ValueError(f"MCTS replacement_nodes must be >= 0, got {self.replacement_nodes}")
        if not 0 < self.t_uti <= 1:
            raise ValueError(f"MCTS t_uti must be in (0, 1], got {self.t_uti}")
        if self.cpu_budget_s is not None and not self.cpu_budget_s > 0:
            raise ValueError(f"MCTS cpu_budget_s must be > 0 or None, got {self.cpu_budget_s}")
        fallback_parts(self.fallback)  # raises on a bad one


def fallback_parts(fallback: str) -> list[tuple[str, str]]:
    """``(placer, order)`` of each part of ``MCTSConfig.fallback`` (order "critic" when not
    given); ValueError naming the string if a part is not PLACER[:ORDER]."""
    out = []
    for part in fallback.split(",") if fallback else ():
        placer, _, order = part.partition(":")
        if placer not in POLICY_NAMES or order not in ("", "critic", "volume"):
            raise ValueError(f"MCTS fallback {fallback!r}: use PLACER[:ORDER][,...], PLACER one of "
                             f"{', '.join(POLICY_NAMES)}, ORDER critic or volume")
        out.append((placer, order or "critic"))
    return out


class _Node:
    __slots__ = ("unpacked", "state", "children", "untried", "visits", "reward_sum", "depth", "dead")

    def __init__(self, unpacked: tuple[Item, ...], state: BinState):
        self.unpacked = unpacked
        self.state = state
        self.children: list[_Node] = []
        self.untried: list[int] | None = None
        self.visits = 0
        self.reward_sum = 0.0
        self.depth = len(unpacked)
        self.dead = False


@dataclass
class MCTSResult:
    """``plan``: the operations (None on failure); ``nodes``: tree size when the search stopped;
    ``unpacked``: the unpack set of the winning node; ``rollout``: its rollout."""

    plan: list | None
    nodes: int
    unpacked: tuple[Item, ...] = ()
    rollout: RolloutResult | None = None
    best_reward: float = field(default=-math.inf)

    @property
    def success(self) -> bool:
        return self.plan is not None


def mcts_search(state: BinState, new_item: Item, policy, config: MCTSConfig = MCTSConfig(),
                rng: np.random.Generator | None = None) -> MCTSResult:
    """Search for unpack operations after which ``new_item`` (and the unpacked items) fit.

    ``state`` is not modified. Items already in ``state.staging`` join every rollout.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    cpu_deadline = math.inf if config.cpu_budget_s is None else time.process_time() + config.cpu_budget_s
    depth_limit = min(config.max_depth, state.spec.staging_capacity - len(state.staging))
    root = _Node((), state.copy())
    seen: set[frozenset[int]] = {frozenset()}
    nodes = 1
    best = -math.inf
    u_before = state.utilization

    fallbacks = [PlacedBy(policy, heuristic_policy(placer), order) for placer, order in fallback_parts(config.fallback)]

    def rollout(node: _Node, first: Item | None, choice: int = 0,
                packer=policy) -> tuple[float, RolloutResult, bool, float]:
        s = node.state.copy()
        items = list(state.staging) + list(node.unpacked) + [new_item]
        res = pack_items(s, items, packer, config.k, first, choice)
        new_in = res.has_packed(new_item.id)
        success = new_in and (not res.remaining or (s.utilization >= config.t_uti and s.utilization > u_before))
        last = res.remaining[0] if res.remaining else res.packed[-1][0]
        reward = config.w_v * float(policy.value(s, last)) + s.utilization
        return reward, res, success, s.utilization

    def done(out) -> bool:
        return out[2] and (not config.refill or not out[1].remaining)

    def evaluate(node: _Node) -> tuple[float, RolloutResult, bool, float]:
        out = rollout(node, None)
        led = bool(out[1].packed) and out[1].packed[0][0].id == new_item.id
        for choice in range(config.new_item_first if node.unpacked else 0):
            if done(out):
                break
            if choice == 0 and led:
                continue  # the critic's order already packed the new item first, at this choice
            out = _better(rollout(node, new_item, choice), out)
        for fallback in fallbacks if node.unpacked or state.staging else ():
            if done(out):
                break
            out = _better(rollout(node, None, packer=fallback), out)
        return out

    kept: tuple | None = None  # the best replacement so far: (utilisation, node, rollout, reward)
    node_limit = config.max_nodes

    def finish(node: _Node, res: RolloutResult, reward: float) -> MCTSResult:
        return MCTSResult(_plan_of(state, node, res), nodes, node.unpacked, res, reward)

    reward, res, ok, u = evaluate(root)
    if ok and (not res.remaining or config.replacement_nodes == 0):
        return finish(root, res, reward)
    if ok:
        kept, node_limit = (u, root, res, reward), min(node_limit, nodes + config.replacement_nodes)
    _backprop([root], reward)
    best = max(best, reward)

    budgeted = config.cpu_budget_s is not None  # process_time is a system call: only when it is needed
    while nodes < node_limit and not (budgeted and time.process_time() >= cpu_deadline):
        path = [root]
        node = root
        while True:
            node.untried = _child_candidates(node, seen, depth_limit, rng, config.fixed)
            if node.untried and len(node.children) < config.max_children:
                break
            live = [c for c in node.children if not c.dead]
            if not live:
                node.dead = True
                break
            log_n = math.log(max(node.visits, 1))
            node = max(live, key=lambda c: c.reward_sum / c.visits + config.eta * math.sqrt(log_n / c.visits))
            path.append(node)
        if node.dead:
            if root.dead:
                break
            continue
        item_id = node.untried.pop()
        child_state = node.state.copy()
        rec = child_state.remove(item_id)
        child = _Node(node.unpacked + (rec.item,), child_state)
        seen.add(frozenset(it.id for it in child.unpacked))
        node.children.append(child)
        path.append(child)
        nodes += 1
        reward, res, ok, u = evaluate(child)
        if ok and (not res.remaining or config.replacement_nodes == 0):
            return finish(child, res, reward)
        if ok:
            if kept is None:
                node_limit = min(node_limit, nodes + config.replacement_nodes)
            if kept is None or u > kept[0]:
                kept = (u, child, res, reward)
        best = max(best, reward)
        _backprop(path, reward)
    if kept is not None:
        return finish(kept[1], kept[2], kept[3])
    return MCTSResult(None, nodes, best_reward=best)


def _better(new: tuple, old: tuple) -> tuple:
    """Of two rollouts ``(reward, result, success, utilisation)``: a success over a failure; of two
    successes the one that packs every item, else the fuller; of two failures the higher reward
    (``old`` on ties)."""
    if new[2] != old[2]:
        return new if new[2] else old
    if new[2]:
        if (not new[1].remaining) != (not old[1].remaining):
            return new if not new[1].remaining else old
        return new if new[3] > old[3] else old
    return new if new[0] > old[0] else old


def _child_candidates(node: _Node, seen: set, depth_limit: int, rng, fixed: frozenset = frozenset()) -> list[int]:
    """Unpackable items (not ``fixed``) whose unpack set is still new, in random order (popped
    from the end)."""
    if node.depth >= depth_limit:
        return []
    base = frozenset(it.id for it in node.unpacked)
    if node.untried is None:
        ids = node.state.unpackable()
        if fixed:
            ids = [i for i in ids if i not in fixed]
        rng.shuffle(ids)
    else:
        ids = node.untried
    return [i for i in ids if base | {i} not in seen]


def _backprop(path: list[_Node], reward: float) -> None:
    for n in path:
        n.visits += 1
        n.reward_sum += reward


def _plan_of(state: BinState, node: _Node, res: RolloutResult) -> list:
    """Unpack the node's items in tree order, then pack the rollout's items in its order."""
    staged = {it.id for it in state.staging} | {it.id for it in node.unpacked}
    ops: list = [Unpack(it, -1) for it in node.unpacked]
    for item, placement in res.packed:
        ops.append(Pack(item, placement, "staging" if item.id in staged else "conveyor"))
    return assign_slots(state, ops)
