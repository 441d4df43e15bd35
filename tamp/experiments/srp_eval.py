"""``tamp eval srp``: rearrangement planning on the fixed test set, four arms on the same sequences.

Episode rule (every arm): items arrive in sequence order; each is placed by the policy among
its LBCP-stable EMS candidates (1 operation). When an item has no stable placement:

* ``none``: the episode ends.
* ``unpack_heuristic``: the greedy unpack baseline plans; its operations are executed and the
  staged items that do not fit stay staged (after every later arrival the staged items that
  fit are packed back, 1 operation each). The episode ends when the baseline finds no plan.
* ``srp_mcts`` / ``srp``: SRP plans (MCTS only / MCTS + A*). A plan either packs every item
  (the new one and all it unpacked), or packs the new item and leaves some unpacked items
  staged, which it may only when the utilisation reaches ``T_uti`` and rises (a replacement).
  The episode ends when SRP finds no plan, or after a replacement (the bin is closed; the
  staged items go to the next bin and are not counted). With ``--stop-at-target`` an item
  that does not fit once the bin holds ``T_uti`` ends the episode without SRP.

Utilisation is the packed volume in the bin when the episode ends (staged items excluded).
Operations = 1 per arriving item packed directly + every operation of every executed plan
(its unpacks, repacks and packs, the new item's pack included). Every executed plan is
replayed through ``BinState`` first; a step that is not executable or LBCP-stable counts as
a stability violation.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from tamp.packing.ems import DEFAULT_K
from tamp.packing.sequences import DEFAULT_LENGTH, job_fields, job_sequence, order_figures, order_volume
from tamp.packing.spec import spec_from_args, spec_of
from tamp.packing.state import BinState
from tamp.planning.heuristics import POLICY_NAMES, heuristic_policy
from tamp.planning.mcts import DEFAULT_FALLBACK

from .runner import add_pool_arguments, journal_path, run_jobs

ARMS = ("none", "unpack_heuristic", "srp_mcts", "srp")
BUCKET = 0.05


def configure(p):
    p.add_argument("--sequences", type=int, default=200, help="test sequences (the fixed test set, from the first)")
    p.add_argument("--length", type=int, default=DEFAULT_LENGTH, help="items per sequence")
    p.add_argument("--orders", action="store_true", help="evaluate whole case-pick orders of the preset "
                   "(tamp.packing.sequences.generate_order), reporting orders_completed per arm")
    p.add_argument("--items", type=Path, default=None, help="evaluate the sequences of this file instead of the "
                   "test set (JSON or CSV, sizes in mm, m or cells; see tamp.packing.sequences)")
    p.add_argument("--policy", default=None, choices=POLICY_NAMES + ["learned", "auto"],
                   help="placement policy and critic (learned = tamp.policy.registry's checkpoint; default dbl, "
                   "with --ground auto: the preset's best by measurement, as tamp demo)")
    p.add_argument("--checkpoint", type=Path, default=None, help="learned policy checkpoint (default: "
                   "tamp.policy.registry's rule: policies/gopt_PRESET, else policies/gopt_rs64)")
    p.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated subset of {', '.join(ARMS)}")
    p.add_argument("--w-v", type=float, default=50.0, help="critic weight in the rollout reward "
                   "(critics on the utilisation scale; see docs/results/srp.md)")
    p.add_argument("--terminal-critic", default="arrivals", help="learned policy: the critic of a rollout's final "
                   "bin, whose last item has no stable candidate: arrivals, fit-mean, unmasked or utilization "
                   "(tamp.policy.learned.LearnedPolicy.terminal_value)")
    p.add_argument("--t-uti", type=float, default=0.8, help="target utilisation T_uti")
    p.add_argument("--max-nodes", type=int, default=100, help="MCTS node budget")
    p.add_argument("--new-item-first", type=int, default=1, help="when the critic-ordered rollout fails, also "
                   "roll out with the new item first at each of the policy's N best placements (0 = off)")
    p.add_argument("--replacement-nodes", type=int, default=15, help="after the first replacement, search up to N "
                   "more nodes (within --max-nodes) for one with a higher utilisation, or a plan that packs every "
                   "item (0 = stop at the first success, as the paper; docs/results/srp.md)")
    p.add_argument("--fallback", default=DEFAULT_FALLBACK, metavar="PLACER[:ORDER][,...]", help="when a node's "
                   "rollouts fail, roll out once more with this heuristic's placements, items in critic or volume "
                   "order, then with the next one (tamp.planning.mcts.MCTSConfig.fallback; empty = off)")
    p.add_argument("--refill", type=int, default=1, choices=(0, 1), help="1: when a node's rollout is a replacement, "
                   "also run its other rollouts (new item first, --fallback) and keep the best success "
                   "(tamp.planning.mcts.MCTSConfig.refill; 0 = stop at the first successful rollout)")
    p.add_argument("--stop-at-target", action="store_true", help="end an episode at the first item that does not "
                   "fit once the bin holds T_uti, instead of letting SRP try a replacement that raises it")
    p.add_argument("--plot", type=Path, default=None, help="joint ops/utilisation figure (default: beside --out)")
    p.add_argument("--search", default=None, metavar="M,R,T", help="with --ground: place arriving cartons with "
                   "rollout search over the learned policy (tamp.policy.search)")
    p.add_argument("--ground", action="store_true", help="run the cell's closed loop instead, grounding every "
                   "operation with tamp.motion (tamp/experiments/grounded_eval.py): grounding success, recoveries, "
                   "robot time")
    p.add_argument("--buffer-cells", type=int, default=None, help="with --ground: the belief's buffer space in "
                   "cells (default: the preset's)")
    p.add_argument("--shrink-cells", type=int, default=None, help="with --ground: the belief's shrunk-window "
                   "offset in cells (default: the preset's)")
    add_pool_arguments(p)


def load_policy(name: str, spec, seed: int = 0, checkpoint: Path | None = None, terminal: str = "arrivals"):
    """A heuristic by name, or ``"learned"``: the trained policy with ``terminal`` as its terminal
    critic (imports torch lazily)."""
    if name != "learned":
        return heuristic_policy(name, seed)
    try:
        import tamp.policy as learned
    except ImportError as e:
        raise ValueError(f"--policy learned: the learned policy package cannot be imported ({e})") from None
    if not hasattr(learned, "LearnedPolicy"):
        raise ValueError("--policy learned: tamp.policy provides no LearnedPolicy yet; use a heuristic policy")
    if checkpoint is None:
        from tamp.policy.registry import checkpoint_for

        checkpoint = checkpoint_for(spec.name)
    if not (Path(checkpoint).exists() or Path(checkpoint).with_suffix(".safetensors").exists()):
        raise ValueError(f"--checkpoint {str(checkpoint)!r} does not exist")
    return learned.LearnedPolicy.load(checkpoint, terminal=terminal)


def _trigger_record(state: BinState, res, violations: int) -> dict:
    return {"utilization": state.utilization, "success": res.plan is not None, "nodes": res.nodes,
            "len_mcts": len(res.mcts_plan) if res.mcts_plan is not None else None,
            "len_final": len(res.plan) if res.plan is not None else None,
            "time_s": res.time_s, "cpu_s": res.cpu_s, "violations": violations}


def run_arm(arm: str, spec, items, policy, srp_config, seed: int = 0, beyond_target: bool = True) -> dict:
    """One episode of ``arm`` on ``items``: utilisation, operations and the SRP triggers."""
    from tamp.planning.operations import count_violations, replay
    from tamp.planning.rollout import place_with_policy
    from tamp.planning.srp import plan_detailed
    from tamp.planning.unpack_heuristic import staged_back, unpack_heuristic_plan

    k = srp_config.mcts.k
    t_uti = srp_config.mcts.t_uti
    state = BinState(spec)
    ops = 0
    violations = 0
    triggers: list[dict] = []
    for item in items:
        if place_with_policy(state, item, policy, k) is not None:
            ops += 1
            if arm == "unpack_heuristic":
                ops += len(staged_back(state, policy, k))
            continue
        if arm == "none":
            break
        if arm == "unpack_heuristic":
            plan = unpack_heuristic_plan(state, item, policy, k)
            if plan is None:
                break
            bad = count_violations(state, plan)
            violations += bad
            if bad:
                break
            state = replay(state, plan)
            ops += len(plan)
            continue
        if state.utilization >= t_uti and not beyond_target:
            break
        rng = np.random.default_rng([seed, item.id])
        res = plan_detailed(state, item, policy, srp_config, rng)
        bad = count_violations(state, res.plan) if res.plan is not None else 0
        triggers.append(_trigger_record(state, res, bad))
        violations += bad
        if res.plan is None or bad:
            break
        state = replay(state, res.plan)
        ops += len(res.plan)
        if state.staging:
            break
    return {"utilization": state.utilization, "ops": ops, "items_packed": len(state.items),
            "violations": violations, "triggers": triggers}


_LEARNED: dict = {}  # learned policies already loaded in this process


def evaluate_sequence(job: dict) -> dict:
    """All requested arms on test sequence ``job["index"]`` (a runner job)."""
    from tamp.planning.mcts import MCTSConfig
    from tamp.planning.srp import SRPConfig

    spec = spec_of(job.get("bin") or job["preset"])
    items = job_sequence(job, spec)
    key = (job["policy"], job["checkpoint"], job["seed"], job["terminal_critic"])
    policy = _LEARNED.get(key)
    if policy is None:
        policy = load_policy(job["policy"], spec, job["seed"], Path(job["checkpoint"]) if job["checkpoint"] else None,
                             job["terminal_critic"])
        if job["policy"] == "learned":  # greedy, so stateless: one load per worker
            _LEARNED[key] = policy
    if job["policy"] == "learned" and job.get("items") is not None and not spec.has_item_set:
        policy.use_arrivals(items)  # the critic's next arrivals: the order's own cartons
    mcts = MCTSConfig(max_nodes=job["max_nodes"], w_v=job["w_v"], t_uti=job["t_uti"],
                      new_item_first=job["new_item_first"], replacement_nodes=job.get("replacement_nodes", 0),
                      fallback=job.get("fallback", ""), refill=bool(job.get("refill", 0)),
                      k=getattr(policy, "k", DEFAULT_K))
    out = {}
    for arm in job["arms"]:
        t0 = time.perf_counter()
        cfg = SRPConfig(mcts=mcts, refine=(arm == "srp"))
        out[arm] = run_arm(arm, spec, items, policy, cfg, seed=job["seed"], beyond_target=job["beyond_target"])
        out[arm].update(wall_s=time.perf_counter() - t0, items_total=len(items), order_volume=order_volume(items, spec))
    return out


def summarize(rows: list[dict], arms: list[str]) -> dict:
    """The result JSON (keys as in the issue) from the per-sequence rows."""
    result = {"arms": {a: {"utilization_mean": float(np.mean([r[a]["utilization"] for r in rows])),
                           "ops_mean": float(np.mean([r[a]["ops"] for r in rows]))} for a in arms}}
    main_arm = "srp" if "srp" in arms else ("srp_mcts" if "srp_mcts" in arms else None)
    trig = [t for r in rows for t in r[main_arm]["triggers"]] if main_arm else []
    ok = [t for t in trig if t["success"]]
    buckets: dict[str, list[bool]] = {}
    for t in trig:
        lo = np.floor(t["utilization"] / BUCKET) * BUCKET
        buckets.setdefault(f"{lo:.2f}-{lo + BUCKET:.2f}", []).append(t["success"])
    len_mcts = float(np.mean([t["len_mcts"] for t in ok])) if ok else float("nan")
    len_final = float(np.mean([t["len_final"] for t in ok])) if ok else float("nan")
    result.update({
        "mcts_success_rate": float(np.mean([t["success"] for t in trig])) if trig else float("nan"),
        "mcts_success_by_utilization": {b: float(np.mean(v)) for b, v in sorted(buckets.items())},
        "plan_len_mcts_mean": len_mcts,
        "plan_len_astar_mean": len_final if main_arm == "srp" else float("nan"),
        "astar_reduction": 1.0 - len_final / len_mcts if ok and main_arm == "srp" else float("nan"),
        "stability_violations": int(sum(r[a]["violations"] for r in rows for a in arms)),
        "plan_time_s_median": float(np.median([t["time_s"] for t in trig])) if trig else float("nan"),
    })
    # strict JSON: an undefined figure (no trigger at all) is null, not NaN
    return {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in result.items()}


def details(rows: list[dict], arms: list[str], job0: dict) -> dict:
    """Extra figures written beside the result JSON (spreads, counts, settings)."""
    keys = ("preset", "policy", "length", "w_v", "terminal_critic", "t_uti", "max_nodes", "new_item_first",
            "replacement_nodes", "fallback", "refill", "beyond_target", "seed")
    out = {"settings": {k: job0.get(k) for k in keys},
           "sequences": len(rows), "arms": {}}
    for a in arms:
        u = [r[a]["utilization"] for r in rows]
        o = [r[a]["ops"] for r in rows]
        trig = [t for r in rows for t in r[a]["triggers"]]
        out["arms"][a] = {"utilization_std": float(np.std(u)), "ops_std": float(np.std(o)),
                          "items_packed_mean": float(np.mean([r[a]["items_packed"] for r in rows])),
                          "wall_s_mean": float(np.mean([r[a]["wall_s"] for r in rows]))}
        if a in ("srp", "srp_mcts"):
            out["arms"][a]["triggers_mean"] = float(np.mean([len(r[a]["triggers"]) for r in rows]))
        if trig:
            times = [t["time_s"] for t in trig]
            ok = [t for t in trig if t["success"]]
            if all("cpu_s" in t for t in trig):  # journals written before it was recorded lack it
                out["arms"][a]["plan_cpu_s_median"] = float(np.median([t["cpu_s"] for t in trig]))
            out["arms"][a].update({
                "success_rate": float(np.mean([t["success"] for t in trig])),
                "plan_time_s_p90": float(np.percentile(times, 90)), "plan_time_s_max": float(np.max(times)),
                "plan_len_mcts_std": float(np.std([t["len_mcts"] for t in ok])) if ok else float("nan"),
                "plan_len_final_std": float(np.std([t["len_final"] for t in ok])) if ok else float("nan"),
                "nodes_median": float(np.median([t["nodes"] for t in trig]))})
    return out


def plot_joint(rows: list[dict], arms: list[str], path: Path) -> None:
    """Scatter of (operations, utilisation) per sequence and arm, with marginal histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7, 6))
    grid = fig.add_gridspec(4, 4, hspace=0.05, wspace=0.05)
    ax = fig.add_subplot(grid[1:, :3])
    top = fig.add_subplot(grid[0, :3], sharex=ax)
    right = fig.add_subplot(grid[1:, 3], sharey=ax)
    for a in arms:
        o = np.array([r[a]["ops"] for r in rows])
        u = np.array([r[a]["utilization"] for r in rows])
        sc = ax.scatter(o, u, s=10, alpha=0.5, label=f"{a} (U={u.mean():.3f}, ops={o.mean():.1f})")
        colour = sc.get_facecolor()[0][:3]
        top.hist(o, bins=30, alpha=0.4, color=colour)
        right.hist(u, bins=30, alpha=0.4, color=colour, orientation="horizontal")
    ax.set_xlabel("operations per episode")
    ax.set_ylabel("bin utilisation")
    ax.legend(loc="lower right", fontsize=8)
    top.tick_params(labelbottom=False)
    right.tick_params(labelleft=False)
    top.set_title("Joint distribution of operations and utilisation")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def run(args) -> dict:
    if getattr(args, "search", None) is not None and not getattr(args, "ground", False):
        raise ValueError(f"--search {args.search}: the symbolic SRP evaluation has no cell placement to search; "
                         "add --ground")
    if getattr(args, "ground", False):
        from .grounded_eval import run_grounded

        return run_grounded(args)
    if args.sequences < 1:
        raise ValueError(f"--sequences must be >= 1, got {args.sequences}")
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    bad = [a for a in arms if a not in ARMS]
    if bad or not arms:
        raise ValueError(f"--arms {args.arms!r}: unknown arm(s) {bad}; choose from {', '.join(ARMS)}")
    spec = spec_from_args(args)
    n_file, extra, per_job = job_fields(spec, getattr(args, "items", None), getattr(args, "bin", None) is not None)
    if args.orders:
        if per_job:
            raise ValueError("--orders evaluates the preset's generated orders, not --items")
        extra["orders"] = True
    # fail fast (a clear message) before spawning workers
    if args.policy == "auto":
        raise ValueError("--policy auto is the cell's choice (with --ground); the symbolic evaluation takes a "
                         "heuristic or learned")
    args.policy = args.policy or "dbl"
    load_policy(args.policy, spec, args.seed, args.checkpoint, args.terminal_critic)
    if args.policy == "learned":
        from tamp.policy.registry import checkpoint_for, describe

        print(f"policy: {describe(args.checkpoint or checkpoint_for(spec.name))}")
    if args.new_item_first < 0:
        raise ValueError(f"--new-item-first must be >= 0, got {args.new_item_first}")
    if args.replacement_nodes < 0:
        raise ValueError(f"--replacement-nodes must be >= 0, got {args.replacement_nodes}")
    w_v = args.w_v
    base = {"preset": spec.name, "policy": args.policy, "length": args.length, "w_v": w_v,
            "terminal_critic": args.terminal_critic, "t_uti": args.t_uti,
            "max_nodes": args.max_nodes, "new_item_first": args.new_item_first,
            "replacement_nodes": args.replacement_nodes, "fallback": args.fallback,
            "refill": args.refill,
            "beyond_target": not args.stop_at_target, "seed": args.seed, "arms": arms,
            "checkpoint": str(args.checkpoint) if args.checkpoint else None, **extra}
    jobs = [dict(base, key=f"seq{i}", index=i, **(per_job[i] if per_job else {}))
            for i in range(n_file or args.sequences)]
    rows = run_jobs(evaluate_sequence, jobs, journal=journal_path(args.out, "srp"), workers=args.workers,
                    backend=args.backend, desc="srp eval", config=dict(base, spec=spec.to_dict()))
    result = summarize(rows, arms)
    if args.orders:
        for a in arms:
            result["arms"][a].update(order_figures([r[a] for r in rows]))
    plot = args.plot or (args.out.with_suffix(".png") if args.out else Path("runs/srp_eval.png"))
    plot_joint(rows, arms, plot)
    if args.out:
        from tamp.cli import write_json

        write_json(details(rows, arms, base), args.out.with_name(f"{args.out.stem}.details.json"))
    for a in arms:
        r = result["arms"][a]
        done = "" if not args.orders else (f"  orders completed {r['orders_completed']:.3f} of {r['orders_fitting']} "
                                           if r["orders_completed"] is not None else "  no order fits ")
        print(f"{a:>16}: utilisation {r['utilization_mean']:.3f}  ops {r['ops_mean']:.1f}{done}")
    fig = {k: "n/a" if result[k] is None else f"{result[k]:.3f}"  # None: no SRP arm or no trigger
           for k in ("mcts_success_rate", "plan_len_mcts_mean", "plan_len_astar_mean", "astar_reduction",
                     "plan_time_s_median")}
    print(f"MCTS success {fig['mcts_success_rate']}, plan length {fig['plan_len_mcts_mean']} -> "
          f"{fig['plan_len_astar_mean']} (A* reduction {fig['astar_reduction']}), "
          f"violations {result['stability_violations']}, plan time median {fig['plan_time_s_median']} s; "
          f"figure {plot}")
    return result
