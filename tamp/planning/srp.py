"""Stable Rearrangement Planning: MCTS finds a plan, A* shortens it (founding paper Sec. III-D).

The entry point for the closed loop is ``plan(state, new_item, policy)``: called when
``new_item`` has no LBCP-stable placement in ``state``, it returns the operations to execute
in order (the last ones pack the new item and the staged items back), or ``None`` when no
plan was found. Every returned plan has been replayed through ``BinState``: each operation
is executable and each intermediate state LBCP-stable. ``state`` is never modified.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from tamp.packing.spec import Item
from tamp.packing.state import BinState

from .astar import refine
from .mcts import MCTSConfig, mcts_search
from .operations import count_violations


@dataclass(frozen=True)
class SRPConfig:
    """``mcts``: search settings; ``refine``: run A* after MCTS; ``astar_max_expansions``: A*'s budget."""

    mcts: MCTSConfig = field(default_factory=MCTSConfig)
    refine: bool = True
    astar_max_expansions: int = 20000


@dataclass
class SRPResult:
    """``plan``: what to execute (None = no plan); ``mcts_plan``: MCTS's plan before refinement;
    ``nodes``: MCTS tree size; times in seconds (``cpu_s``: the process CPU time of the whole plan,
    which load from other processes does not inflate)."""

    plan: list | None
    mcts_plan: list | None
    nodes: int
    mcts_time_s: float
    astar_time_s: float
    cpu_s: float

    @property
    def success(self) -> bool:
        return self.plan is not None

    @property
    def time_s(self) -> float:
        return self.mcts_time_s + self.astar_time_s


def plan_detailed(state: BinState, new_item: Item, policy, config: SRPConfig = SRPConfig(),
                  rng: np.random.Generator | None = None) -> SRPResult:
    """MCTS (+ A* when ``config.refine``) for ``new_item``; see the module docstring."""
    if new_item.id in state.items or any(it.id == new_item.id for it in state.staging):
        raise ValueError(f"new item {new_item.id} is already in the bin or staged")
    t0, c0 = time.perf_counter(), time.process_time()
    res = mcts_search(state, new_item, policy, config.mcts, rng)
    mcts_plan = res.plan if res.plan is not None and count_violations(state, res.plan) == 0 else None
    t1 = time.perf_counter()
    final = mcts_plan
    if mcts_plan is not None and config.refine:
        shorter = refine(state, mcts_plan, config.astar_max_expansions)
        if shorter is not None and len(shorter) < len(mcts_plan) and count_violations(state, shorter) == 0:
            final = shorter
    return SRPResult(final, mcts_plan, res.nodes, t1 - t0, time.perf_counter() - t1, time.process_time() - c0)


def plan(state: BinState, new_item: Item, policy, config: SRPConfig = SRPConfig(),
         rng: np.random.Generator | None = None) -> list | None:
    """The rearrangement plan for ``new_item`` (list of Pack/Unpack/Repack), or None."""
    return plan_detailed(state, new_item, policy, config, rng).plan
