"""``tamp train``: masked PPO for the packing transformer, resumable, with CSV logs and periodic
greedy evaluation.

Training runs on the preset at ``--train-cell`` metres per cell (default 0.06: ``rs64`` becomes
the 10 x 10 x 10 RS set). Observations are fractions of the bin, and every ``rs64`` item side is
a multiple of 60 mm, so the 10 mm and 60 mm bins see identical observations and masks: the
policy trained at 60 mm is evaluated unchanged at 10 mm.

Files in ``--run-dir``: ``log.csv`` (one row per update), ``train_state.pt`` (weights, optimiser,
counters; loaded with ``weights_only=True``), ``best.safetensors``/``best.json`` (the best
validating policy so far, also written to ``--policy-out``) and ``last.safetensors``/``last.json``
(the weights when the run stopped; their card's validation figure is the last one this run
measured, or null).
"""
from __future__ import annotations

import csv
import datetime as dt
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tamp.packing.env import DEFAULT_ENV_K
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import preset

VALIDATION_SEED = 7_000_000  # disjoint from the test set's seeds
LOG_FIELDS = ["update", "env_steps", "wall_s", "cpu_s", "steps_per_s", "episodes", "train_utilization",
              "policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac", "val_utilization"]


def configure(p):
    p.add_argument("--total-steps", type=int, default=3_000_000, help="environment steps to train for")
    p.add_argument("--time-limit", type=float, default=0.0, help="stop (checkpointed) after this many wall seconds; 0 = none")
    p.add_argument("--envs", type=int, default=64, help="bins stepped together per forward pass")
    p.add_argument("--horizon", type=int, default=32, help="steps per bin per PPO update")
    p.add_argument("--epochs", type=int, default=3, help="PPO epochs per update")
    p.add_argument("--minibatch", type=int, default=512, help="PPO minibatch size")
    p.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate")
    p.add_argument("--lr-final", type=float, default=None,
                   help="decay the learning rate linearly to this value at --total-steps (default: constant)")
    p.add_argument("--entropy-coef", type=float, default=0.01, help="entropy bonus weight")
    p.add_argument("--clip", type=float, default=0.2, help="PPO ratio and value clip")
    p.add_argument("--gae-lambda", type=float, default=0.95, help="GAE lambda")
    p.add_argument("--embed", type=int, default=64, help="transformer width")
    p.add_argument("--blocks", type=int, default=2, help="attention blocks")
    p.add_argument("--heads", type=int, default=4, help="attention heads")
    p.add_argument("--k", type=int, default=DEFAULT_ENV_K, help="EMS candidates per item (2k actions)")
    p.add_argument("--train-cell", type=float, default=0.06, help="metres per cell of the training grid")
    p.add_argument("--run-dir", type=Path, default=None, help="logs and training state (default runs/train_PRESET)")
    p.add_argument("--policy-out", type=Path, default=None, help="best policy (default policies/gopt_PRESET)")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/train_state.pt")
    p.add_argument("--init-from", type=Path, default=None,
                   help="start a new run from these policy weights (e.g. the committed policies/gopt_PRESET)")
    p.add_argument("--eval-every", type=int, default=10, help="updates between greedy evaluations")
    p.add_argument("--eval-sequences", type=int, default=64, help="validation sequences per evaluation")
    p.add_argument("--checkpoint-every", type=int, default=5, help="updates between training-state checkpoints")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _stop_on_signal(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _stop_cleanly_on_signals() -> None:
    """SIGTERM/SIGINT end training through ``finally`` (state saved); a background job ignores
    SIGINT by default, so it is re-armed here."""
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, _stop_on_signal)


def _check_args(args) -> None:
    for name in ("total_steps", "envs", "horizon", "epochs", "minibatch", "embed", "blocks", "heads", "k",
                 "eval_every", "eval_sequences", "checkpoint_every", "threads"):
        v = getattr(args, name)
        if v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if args.embed % args.heads:
        raise ValueError(f"--embed {args.embed} is not divisible by --heads {args.heads}")
    if not args.lr > 0:
        raise ValueError(f"--lr must be > 0, got {args.lr}")
    if args.lr_final is not None and not 0 <= args.lr_final <= args.lr:
        raise ValueError(f"--lr-final must be in [0, --lr {args.lr}], got {args.lr_final}")
    if not 0 < args.clip < 1:
        raise ValueError(f"--clip must be in (0, 1), got {args.clip}")
    if not 0 <= args.gae_lambda <= 1:
        raise ValueError(f"--gae-lambda must be in [0, 1], got {args.gae_lambda}")


def run(args) -> dict:
    import torch
    from tqdm import tqdm

    from tamp.packing.env import BatchPackingEnv

    from .checkpoint import load_state_checked, save_policy
    from .learned import greedy_utilization
    from .model import ModelConfig, PackingTransformer
    from .ppo import PPOConfig, collect, update

    _check_args(args)
    torch.set_num_threads(args.threads)
    _stop_cleanly_on_signals()
    base = preset(args.preset)
    spec = base.with_cell(args.train_cell)
    run_dir = args.run_dir or Path("runs") / f"train_{base.name}"
    policy_out = args.policy_out or Path("policies") / f"gopt_{base.name}"
    run_dir.mkdir(parents=True, exist_ok=True)
    state_file = run_dir / "train_state.pt"
    log_file = run_dir / "log.csv"

    model_cfg = ModelConfig(embed=args.embed, blocks=args.blocks, heads=args.heads)
    ppo_cfg = PPOConfig(envs=args.envs, horizon=args.horizon, epochs=args.epochs, minibatch=args.minibatch,
                        lr=args.lr, entropy_coef=args.entropy_coef, clip=args.clip, gae_lambda=args.gae_lambda)
    lr_final = args.lr if args.lr_final is None else args.lr_final
    setup = {"preset": base.name, "train_cell_m": spec.cell_m, "k": args.k, "model": model_cfg.to_dict(),
             "ppo": ppo_cfg.to_dict(), "seed": args.seed}
    if lr_final != args.lr:  # only then, so that the setup of constant-rate runs stays resumable
        setup["lr_final"] = lr_final
    torch.manual_seed(args.seed)
    model = PackingTransformer(model_cfg)
    opt = torch.optim.Adam(model.parameters(), lr=ppo_cfg.lr, eps=1e-5)
    counters = {"update": 0, "env_steps": 0, "wall_s": 0.0, "cpu_s": 0.0, "best_val": -1.0, "episodes": 0,
                "start_steps": 0}
    if args.resume:
        if not state_file.exists():
            raise ValueError(f"--resume: no training state {state_file}")
        try:
            saved = torch.load(state_file, map_location="cpu", weights_only=True)
            saved_setup = json.loads(saved["setup"])
        except Exception as e:  # any unpickling/format failure is a bad file, reported by name
            raise ValueError(f"training state {state_file} is corrupted: {e}") from None
        if saved_setup != setup:
            raise ValueError(f"training state {state_file} was made with another setup {saved_setup}; "
                             f"this run asks for {setup}")
        load_state_checked(model, saved["model"], state_file)
        opt.load_state_dict(saved["optim"])
        counters.update(json.loads(saved["counters"]))
    elif state_file.exists():
        raise ValueError(f"{state_file} exists: pass --resume to continue it, or choose another --run-dir")
    elif args.init_from is not None:
        from .checkpoint import load_policy_model

        init, init_card = load_policy_model(args.init_from)
        if init.config != model_cfg:
            raise ValueError(f"--init-from {args.init_from}: model {init.config} differs from the requested {model_cfg}")
        model.load_state_dict(init.state_dict())
        for key in ("env_steps", "wall_s", "cpu_s"):  # the card's totals carry over
            counters[key] = float(init_card.get(key, 0)) if key != "env_steps" else int(init_card.get(key, 0))
        counters["cpu_s"] = counters["cpu_s"] or 3600.0 * float(init_card.get("cpu_hours", 0.0))
        counters["start_steps"] = counters["env_steps"]
    if not args.resume and log_file.exists():
        log_file.unlink()
    if args.resume and log_file.exists():  # drop rows logged after the saved state (an interrupted tail)
        with open(log_file, newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["update"]) <= counters["update"]]
        with open(log_file, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            w.writerows(rows)

    gen = torch.Generator().manual_seed(args.seed * 1_000_003 + counters["update"])
    env = BatchPackingEnv(spec, ppo_cfg.envs, args.k, seed=args.seed * 1_000_003 + counters["update"])
    val_seqs = [generate_sequence(spec, 150, VALIDATION_SEED + i) for i in range(args.eval_sequences)]
    steps_per_update = ppo_cfg.envs * ppo_cfg.horizon
    wall0, cpu0 = time.time() - counters["wall_s"], time.process_time() - counters["cpu_s"]
    start_update = counters["update"]

    def save_state():
        counters["wall_s"], counters["cpu_s"] = time.time() - wall0, time.process_time() - cpu0
        tmp = state_file.with_name(state_file.name + ".tmp")
        torch.save({"model": model.state_dict(), "optim": opt.state_dict(), "setup": json.dumps(setup),
                    "counters": json.dumps(counters)}, tmp)
        tmp.replace(state_file)

    def card(val: float) -> dict:
        return {"name": policy_out.name, "preset": base.name, "train_cell_m": spec.cell_m,
                "eval_cell_m": base.cell_m, "k": args.k, "model": model_cfg.to_dict(), "ppo": ppo_cfg.to_dict(),
                "parameters": sum(p.numel() for p in model.parameters()),
                "env_steps": counters["env_steps"], "updates": counters["update"],
                "wall_s": round(time.time() - wall0, 1),
                "cpu_s": round(time.process_time() - cpu0, 1),
                "cpu_hours": round((time.process_time() - cpu0) / 3600.0, 4),
                "validation_utilization": round(val, 4) if np.isfinite(val) else None,
                "validation_sequences": args.eval_sequences,
                "validation_seed": VALIDATION_SEED, "seed": args.seed, "git_revision": git_revision(),
                "created_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "command": "tamp train " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else "tamp train"}

    new_log = not log_file.exists()
    log = open(log_file, "a", newline="")
    writer = csv.DictWriter(log, fieldnames=LOG_FIELDS)
    if new_log:
        writer.writeheader()
    bar = tqdm(total=args.total_steps, initial=min(counters["env_steps"], args.total_steps), unit="step",
               desc="train", disable=None, smoothing=0.05)
    last_val = float("nan")
    interrupted = False
    t_session = time.time()
    try:
        while counters["env_steps"] < args.total_steps:
            if args.time_limit and time.time() - t_session > args.time_limit:
                break
            t0 = time.time()
            span = max(args.total_steps - counters.get("start_steps", 0), 1)
            done = min(max(counters["env_steps"] - counters.get("start_steps", 0), 0) / span, 1.0)
            for group in opt.param_groups:  # linear decay from --lr to --lr-final over this run's steps
                group["lr"] = args.lr + (lr_final - args.lr) * done
            buf = collect(model, env, ppo_cfg.horizon, gen)
            stats = update(model, opt, buf, ppo_cfg, gen)
            counters["update"] += 1
            counters["env_steps"] += steps_per_update
            counters["episodes"] += len(buf.finished)
            row = {"update": counters["update"], "env_steps": counters["env_steps"],
                   "wall_s": round(time.time() - wall0, 1), "cpu_s": round(time.process_time() - cpu0, 1),
                   "steps_per_s": round(steps_per_update / max(time.time() - t0, 1e-9), 1),
                   "episodes": len(buf.finished),
                   "train_utilization": round(float(np.mean([u for u, _ in buf.finished])), 4) if buf.finished else "",
                   **{k: round(v, 5) for k, v in stats.items()}, "val_utilization": ""}
            if not all(np.isfinite(v) for v in stats.values()):
                raise ValueError(f"update {counters['update']}: non-finite PPO statistics {stats}")
            if counters["update"] % args.eval_every == 0 or counters["env_steps"] >= args.total_steps:
                last_val = float(greedy_utilization(model, spec, val_seqs, args.k).mean())
                row["val_utilization"] = round(last_val, 4)
                if last_val > counters["best_val"]:
                    counters["best_val"] = last_val
                    save_policy(run_dir / "best", model, card(last_val))
                    save_policy(policy_out, model, card(last_val))
            writer.writerow(row)
            log.flush()
            if counters["update"] % args.checkpoint_every == 0:
                save_state()
            bar.update(steps_per_update)
            bar.set_postfix(util=row["train_utilization"], val=f"{last_val:.3f}", best=f"{counters['best_val']:.3f}")
    except KeyboardInterrupt:  # SIGTERM/SIGINT: stop here, state saved below, summary returned
        interrupted = True
    finally:
        save_state()
        save_policy(run_dir / "last", model, card(last_val))  # no validation this run: None
        log.close()
        bar.close()
    updates = counters["update"] - start_update
    return {"preset": base.name, "train_cell_m": spec.cell_m, "env_steps": counters["env_steps"],
            "updates": counters["update"], "updates_this_run": updates, "wall_s": round(counters["wall_s"], 1),
            "cpu_hours": round(counters["cpu_s"] / 3600.0, 3), "best_validation_utilization": counters["best_val"],
            "last_validation_utilization": last_val, "policy": str(policy_out), "run_dir": str(run_dir),
            "interrupted": interrupted}
