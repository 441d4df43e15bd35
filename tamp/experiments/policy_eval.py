"""``tamp eval policy``: a packing policy on the fixed test set, with the LBCP mask.

The test set is ``test_sequences(spec, n, length)``: sequence ``i`` holds ``length`` (default
150) items drawn uniformly with replacement from the preset's types with seed
``TEST_SEED + i``. 150 items overfill any ``rs64`` bin, so every episode ends at the first
moment no visible item has a stable EMS candidate.

``--lookahead K``: the next ``K`` items of the sequence are visible; the policy's critic
(``value``) chooses which of them to pack first, and the visible set is refilled from the
sequence. The heuristics' ``value`` is the current utilisation, the same for every item, so
they pack the first visible item that has a stable candidate. Decision time is wall time per
packed item: candidates + mask for the visible items, critic ranking, and the action choice
(``decision_ms_median``: the median over sequences of each sequence's median wall time;
``decision_cpu_ms_median`` the same in process CPU time, which a loaded machine inflates less).

``--search M,R,T``: the learned policy decides with rollouts of its own actor over sampled
futures (``tamp.policy.search.RolloutSearch``); still lookahead 1, at a larger decision time.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from tamp.experiments.runner import add_pool_arguments, journal_path, run_jobs
from tamp.packing.ems import DEFAULT_K, candidates, stable_mask
from tamp.packing.policies import HEURISTICS, heuristic
from tamp.packing.sequences import (DEFAULT_LENGTH, ORDER_FITS, TEST_SEED, job_fields, job_sequence, order_figures,
                                   order_volume)
from tamp.packing.spec import BinSpec, Item, spec_from_args, spec_of
from tamp.packing.state import BinState
from tamp.policy.search import parse_search

POLICIES = ["learned", *sorted(HEURISTICS)]
_POLICY_CACHE: dict = {}


def configure(p):
    p.add_argument("--policy", default="learned", choices=POLICIES, help="the policy to evaluate")
    p.add_argument("--sequences", type=int, default=2000, help="test sequences (the first N of the fixed set)")
    p.add_argument("--length", type=int, default=DEFAULT_LENGTH, help="items per test sequence")
    p.add_argument("--orders", action="store_true", help="evaluate whole case-pick orders of the preset "
                   "(tamp.packing.sequences.generate_order), reporting orders_completed")
    p.add_argument("--items", type=Path, default=None, help="evaluate the sequences of this file instead of the "
                   "test set (JSON or CSV, sizes in mm, m or cells; see tamp.packing.sequences)")
    p.add_argument("--lookahead", type=int, default=1, help="visible items K; the critic picks which to pack")
    p.add_argument("--checkpoint", default=None, help="learned policy (weights + model card; default: "
                   "tamp.policy.registry's rule: policies/gopt_PRESET, else policies/gopt_rs64)")
    p.add_argument("--k", type=int, default=DEFAULT_K, help="EMS candidates per item")
    p.add_argument("--sample", action="store_true", help="learned policy samples instead of acting greedily")
    p.add_argument("--search", default=None, metavar="M,R,T",
                   help="learned policy with decision-time rollouts: the actor's top M actions, R sampled "
                        "futures of T items each (tamp.policy.search)")
    p.add_argument("--record-in-card", action="store_true",
                   help="write this result into the learned checkpoint's model card (test_evaluation)")
    add_pool_arguments(p)


def pack_with_lookahead(spec: BinSpec, items: list[Item], policy, lookahead: int, k: int) -> dict:
    """Pack ``items`` with ``lookahead`` visible at a time; returns utilisation, count, times."""
    state = BinState(spec)
    visible = list(items[:lookahead])
    nxt = len(visible)
    times, cpu_times = [], []
    critic_choice = getattr(policy, "select_among", None) if lookahead > 1 else None
    while visible:
        t0, c0 = time.perf_counter(), time.process_time()
        if critic_choice is not None:  # the critic ranks the visible items, one batched forward pass
            found = critic_choice(state, visible)
            if found is None:
                break
            chosen, cands, mask, a = found
            item = visible[chosen]
        else:
            chosen = None
            for j, item in enumerate(visible):
                cands = candidates(state, item, k)
                mask = stable_mask(state, item, cands)
                if mask.any():
                    chosen = j
                    break
            if chosen is None:
                break
            a = policy.select(state, item, cands, mask)
        times.append(1e3 * (time.perf_counter() - t0))
        cpu_times.append(1e3 * (time.process_time() - c0))
        if not mask[a]:
            raise ValueError(f"policy {policy.name} chose action {a}, which the LBCP mask forbids")
        state.place(item, int(cands.x[a]), int(cands.y[a]), bool(cands.rotated[a]), check=False)
        visible.pop(chosen)
        if nxt < len(items):
            visible.append(items[nxt])
            nxt += 1
    return {"utilization": state.utilization, "items": len(state.items), "decision_ms": times,
            "decision_cpu_ms": cpu_times}


def _policy(job: dict):
    key = (job["policy"], job["checkpoint"], job["sample"], job["seed"], str(job["search"]))
    if key not in _POLICY_CACHE:
        if job["policy"] == "learned":
            from tamp.policy.learned import LearnedPolicy

            policy = LearnedPolicy.load(job["checkpoint"], sample=job["sample"], seed=job["seed"], k=job["k"])
            if job["search"] is not None:
                from tamp.policy.search import RolloutSearch

                policy = RolloutSearch(policy, *job["search"], seed=job["seed"])
            _POLICY_CACHE[key] = policy
        else:
            _POLICY_CACHE[key] = heuristic(job["policy"], job["seed"])
    return _POLICY_CACHE[key]


def evaluate_sequence(job: dict) -> dict:
    """One test sequence (``job["index"]``); module level so that a process pool can run it."""
    spec = spec_of(job.get("bin") or job["preset"])
    items = job_sequence(job, spec)  # test_sequences(...)[index] unless the job carries a file's items
    policy = _policy(job)
    if job["policy"] == "random" or job["search"] is not None:  # a stream per sequence: job order is moot
        policy.rng = np.random.default_rng([job["seed"], job["index"]])
    r = pack_with_lookahead(spec, items, policy, job["lookahead"], job["k"])
    return {"utilization": r["utilization"], "items": r["items"], "items_packed": r["items"],
            "items_total": len(items), "order_volume": order_volume(items, spec),
            "decision_ms_median": float(np.median(r["decision_ms"])) if r["decision_ms"] else float("nan"),
            "decision_cpu_ms_median": float(np.median(r["decision_cpu_ms"])) if r["decision_cpu_ms"] else float("nan")}


def run(args) -> dict:
    for name in ("sequences", "length", "lookahead", "k"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be >= 1, got {getattr(args, name)}")
    spec = spec_from_args(args)
    n_file, extra, per_job = job_fields(spec, getattr(args, "items", None), getattr(args, "bin", None) is not None)
    if per_job and args.record_in_card:
        raise ValueError("--record-in-card records the fixed test set, not --items")
    search = parse_search(args.search)
    if search is not None and (args.policy != "learned" or args.sample):
        raise ValueError("--search needs --policy learned, acting greedily (no --sample)")
    if search is not None and (args.lookahead > 1 or args.record_in_card):
        raise ValueError("--search is a lookahead-1 decision (no --lookahead > 1, no --record-in-card)")
    checkpoint = None
    if args.policy == "learned":
        from tamp.policy.registry import checkpoint_for, describe

        checkpoint = str(args.checkpoint or checkpoint_for(spec.name))
        print(f"policy: {describe(checkpoint)}")
    card = {}
    if checkpoint is not None:
        from tamp.policy.learned import LearnedPolicy

        card = LearnedPolicy.load(checkpoint).card  # fails here, with the file named, if it is bad
    if args.orders:
        if per_job or args.record_in_card:
            raise ValueError("--orders evaluates the preset's generated orders (not --items, not --record-in-card)")
        extra["orders"] = True
    config = {"policy": args.policy, "preset": spec.name, "length": args.length, "lookahead": args.lookahead,
              "k": args.k, "checkpoint": checkpoint, "sample": bool(args.sample), "seed": args.seed,
              "search": None if search is None else list(search), "checkpoint_steps": card.get("env_steps"), **extra}
    jobs = [{"key": str(i), "index": i, **config, **(per_job[i] if per_job else {})}
            for i in range(n_file or args.sequences)]
    tag = f"{args.policy}-k{args.lookahead}" + ("" if search is None else "-search{}_{}_{}".format(*search))
    results = run_jobs(evaluate_sequence, jobs, journal=journal_path(args.out, tag), workers=args.workers,
                       backend=args.backend, desc=f"eval {tag}", config=dict(config, spec=spec.to_dict()))
    util = np.array([r["utilization"] for r in results])
    items = np.array([r["items"] for r in results])
    dms = np.array([r["decision_ms_median"] for r in results])
    cpu_ms = np.array([r.get("decision_cpu_ms_median", np.nan) for r in results])
    out = {"policy": args.policy, "preset": spec.name, "sequences": len(results),
           "utilization_mean": round(float(util.mean()), 4), "utilization_std": round(float(util.std()), 4),
           "items_mean": round(float(items.mean()), 2),
           "decision_ms_median": round(float(np.nanmedian(dms)), 3) if np.isfinite(dms).any() else float("nan"),
           "decision_cpu_ms_median": round(float(np.nanmedian(cpu_ms)), 3) if np.isfinite(cpu_ms).any() else float("nan"),
           "lookahead": args.lookahead, "length": args.length, "k": args.k, "cell_m": spec.cell_m,
           "test_seed": TEST_SEED, "checkpoint": checkpoint, "checkpoint_steps": card.get("env_steps"),
           "sample": bool(args.sample), "search": None if search is None else list(search)}
    if args.orders:
        out.update(order_figures(results))
    if args.record_in_card:
        if checkpoint is None:
            raise ValueError("--record-in-card needs --policy learned")
        from tamp.policy.checkpoint import card_path

        path = card_path(checkpoint)
        card = json.loads(path.read_text()) if path.exists() else {}
        card.setdefault("test_evaluation", {})[f"lookahead_{args.lookahead}"] = {
            key: out[key] for key in ("sequences", "length", "utilization_mean", "utilization_std", "items_mean",
                                      "decision_ms_median", "decision_cpu_ms_median", "k", "cell_m", "test_seed")}
        path.write_text(json.dumps(card, indent=2) + "\n")
    name = args.policy if search is None else "{} + search {},{},{}".format(args.policy, *search)
    print(f"{name} (lookahead {args.lookahead}) on {len(results)} {spec.name} sequences: "
          f"utilisation {out['utilization_mean']:.4f} +- {out['utilization_std']:.4f}, "
          f"{out['items_mean']:.1f} items, {out['decision_ms_median']:.2f} ms per decision")
    if args.orders:
        done = "n/a" if out["orders_completed"] is None else f"{out['orders_completed']:.3f}"
        print(f"orders completed {done} of the {out['orders_fitting']} that fit {ORDER_FITS} of the bin; "
              f"{out['cases_packed_fraction']:.3f} of all cases packed")
    return out
