"""``tamp pack``: pack one item sequence symbolically and save the final bin state."""
from __future__ import annotations

from pathlib import Path

from tamp.packing.ems import DEFAULT_K
from tamp.packing.episode import median_or_nan, pack_sequence
from tamp.packing.policies import HEURISTICS, heuristic
from tamp.packing.sequences import DEFAULT_LENGTH, generate_sequence, read_sequence
from tamp.packing.spec import spec_from_args


def configure(p):
    p.add_argument("--policy", default="dbl", choices=["learned", *sorted(HEURISTICS)],
                   help="a heuristic, or learned: the trained checkpoint")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="learned policy checkpoint (default: tamp.policy.registry's rule: policies/gopt_PRESET, "
                   "else policies/gopt_rs64)")
    p.add_argument("--items", type=Path, default=None,
                   help="carton sequence file (JSON or CSV, sizes in mm, m or cells; see tamp.packing.sequences)")
    p.add_argument("--length", type=int, default=DEFAULT_LENGTH, help="generated sequence length")
    p.add_argument("--state-out", type=Path, default=None, help="write the final bin state JSON here")


def run(args) -> dict:
    spec = spec_from_args(args)
    items = read_sequence(args.items, spec) if args.items else generate_sequence(spec, args.length, args.seed)
    res = pack_sequence(spec, items, _policy(args, spec.name))
    if args.state_out:
        args.state_out.parent.mkdir(parents=True, exist_ok=True)
        res.state.save(args.state_out)
    out = {"preset": spec.name, "policy": args.policy, "items_arrived": len(items), "items_packed": res.items_packed,
           "utilization": round(res.utilization, 4), "decision_ms_median": median_or_nan(res.decision_ms)}
    print(f"{spec.name}: packed {res.items_packed}/{len(items)} items with {args.policy}, "
          f"utilisation {res.utilization:.3f}, {out['decision_ms_median']:.3f} ms per decision")
    return out


def _policy(args, preset_name: str):
    if args.policy != "learned":
        return heuristic(args.policy, args.seed)
    from tamp.policy.learned import LearnedPolicy  # torch only for the learned policy
    from tamp.policy.registry import checkpoint_for, describe

    checkpoint = args.checkpoint or checkpoint_for(preset_name)
    print(f"policy: {describe(checkpoint)}")
    # k as in `tamp eval policy`, so one sequence packs as it does there
    return LearnedPolicy.load(checkpoint, k=DEFAULT_K)
