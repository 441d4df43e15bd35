"""``tamp distill``: expert iteration, the rollout search teaches the actor it searches with.

PPO plateaued at 0.69 validation utilisation; the decision-time search over the same network
(``tamp.policy.search``) packs better, so its choices are a better target than the actor's.
Two phases, both resumable:

1. **labels**: episodes on fresh random sequences (seed ``DISTILL_SEED + i``, disjoint from
   the validation and test sets) packed by ``RolloutSearch(policy, M, R, T)`` on the training
   grid. Each decision is kept: the observation (EMS slots, item, LBCP mask), the search's
   action, and the utilisation the episode still gained from there (the critic's target).
   Episodes run in chunks on a process pool, one ``.npz`` shard a chunk under
   ``RUN_DIR/labels/``; the journal ``RUN_DIR/labels.jsonl`` makes a rerun skip finished chunks.
2. **fit**: from the same weights, ``--epochs`` passes of cross-entropy on the search's
   actions (masked logits) plus ``--value-coef`` x the critic's squared error; greedy
   validation on 512 sequences after each epoch, the best epoch written to ``--policy-out``
   (and ``RUN_DIR/best``) with a model card that carries the lineage and the CPU-hours of both
   phases.
"""
from __future__ import annotations

import datetime as dt
import json
import sys
import time
from pathlib import Path

import numpy as np

from tamp.packing.env import DEFAULT_ENV_K, SLOT_FEATURES, ems_features, item_features
from tamp.packing.sequences import generate_sequence
from tamp.packing.spec import preset

from .search import parse_search

DISTILL_SEED = 8_000_000  # label episodes; validation is 7,000,000 + i, the test set 20,250,000 + i
VALIDATION_SEQUENCES = 512
LABEL_FIELDS = ("ems", "item", "mask", "action", "togo", "compared", "score")


def configure(p):
    p.add_argument("--init-from", type=Path, default=Path("policies/gopt_rs64"), help="teacher and starting weights")
    p.add_argument("--search", default="6,12,3", metavar="M,R,T", help="the teacher: RolloutSearch(M, R, T)")
    p.add_argument("--episodes", type=int, default=4000, help="label episodes")
    p.add_argument("--chunk", type=int, default=10, help="episodes per label job (one shard each)")
    p.add_argument("--phase", choices=["labels", "fit", "all"], default="all", help="which phases to run")
    p.add_argument("--epochs", type=int, default=6, help="fitting passes over the labels")
    p.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate of the fit")
    p.add_argument("--minibatch", type=int, default=256, help="fit minibatch size")
    p.add_argument("--value-coef", type=float, default=0.5, help="weight of the critic's loss")
    p.add_argument("--temperature", type=float, default=0.0,
                   help="fit soft targets softmax(search score / T) over the compared actions; 0 = the chosen action")
    p.add_argument("--train-cell", type=float, default=0.06, help="metres per cell of the label grid")
    p.add_argument("--run-dir", type=Path, default=Path("runs/distill"), help="labels, journal and snapshots")
    p.add_argument("--policy-out", type=Path, default=None, help="best policy (default RUN_DIR/policy)")
    p.add_argument("--workers", type=int, default=1, help="label processes")


def label_chunk(job: dict) -> dict:
    """Pack episodes ``job["first"] ..`` with the search; write their decisions to one shard."""
    import torch

    from tamp.packing.ems import candidates, stable_mask
    from tamp.packing.state import BinState

    from .learned import LearnedPolicy
    from .search import RolloutSearch

    torch.set_num_threads(1)
    t0 = time.process_time()
    spec = preset(job["preset"]).with_cell(job["train_cell"])
    k = job["k"]
    rows = {"ems": [], "item": [], "mask": [], "action": [], "togo": [], "compared": [], "score": []}
    M = job["search"][0]
    utils = []
    search = RolloutSearch(LearnedPolicy.load(job["init_from"], k=k), *job["search"])
    for e in range(job["first"], job["first"] + job["count"]):
        search.rng = np.random.default_rng(DISTILL_SEED + e)
        state, before = BinState(spec), []
        for item in generate_sequence(spec, 150, DISTILL_SEED + e):
            c = candidates(state, item, k)
            m = stable_mask(state, item, c)
            if not m.any():
                break
            a = search.select(state, item, c, m)
            rows["ems"].append(ems_features(spec, c.ems, c.corner))
            rows["item"].append(item_features(spec, item))
            rows["mask"].append(m)
            rows["action"].append(a)
            top, mean = search.last
            rows["compared"].append(np.pad(top, (0, M - top.size), constant_values=-1))
            rows["score"].append(np.pad(mean - mean.max(), (0, M - top.size), constant_values=-np.inf))
            before.append(state.utilization)
            state.place(item, int(c.x[a]), int(c.y[a]), bool(c.rotated[a]), check=False)
        rows["togo"] += [state.utilization - u for u in before]
        utils.append(state.utilization)
    shard = Path(job["shard"])
    shard.parent.mkdir(parents=True, exist_ok=True)
    tmp = shard.with_name(shard.stem + ".tmp.npz")
    np.savez_compressed(tmp, ems=np.array(rows["ems"], np.float32).reshape(-1, k, SLOT_FEATURES),
                        item=np.array(rows["item"], np.float32).reshape(-1, 2, 3),
                        mask=np.array(rows["mask"], np.bool_).reshape(-1, 2 * k),
                        action=np.array(rows["action"], np.int64), togo=np.array(rows["togo"], np.float32),
                        compared=np.array(rows["compared"], np.int64).reshape(-1, M),
                        score=np.array(rows["score"], np.float32).reshape(-1, M))
    tmp.replace(shard)
    return {"shard": str(shard), "decisions": len(rows["action"]), "utilization_mean": float(np.mean(utils)),
            "cpu_s": time.process_time() - t0}


def load_labels(shards: list[Path]) -> dict:
    """All shards concatenated; ValueError naming a shard that is unreadable or inconsistent."""
    parts = []
    for s in shards:
        try:
            with np.load(s, allow_pickle=False) as z:
                part = {key: z[key] for key in LABEL_FIELDS}
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"label shard {s} is unreadable: {e}; delete it and its journal line to redo it") from None
        n = part["action"].shape[0]
        if any(v.shape[0] != n for v in part.values()) or not part["mask"][np.arange(n), part["action"]].all():
            raise ValueError(f"label shard {s} is inconsistent (lengths differ or an action leaves its mask)")
        parts.append(part)
    if not parts:
        raise ValueError("no label shards: run the labels phase first")
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def fit(model, labels: dict, *, epochs: int, lr: float, minibatch: int, value_coef: float, validate, seed: int,
        temperature: float = 0.0, on_epoch=None) -> list[dict]:
    """Cross-entropy on the search's choices + critic regression; ``validate(model) -> float``
    after each epoch; ``on_epoch(epoch, model, val)`` is called with each result. With
    ``temperature > 0`` the target is ``softmax(score / temperature)`` over the actions the
    search compared (scores are utilisation, so 0.005 spreads weight over 0.5 % differences)."""
    import torch
    from torch import nn
    from torch.nn import functional as F

    from .ppo import trim_padding

    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr, eps=1e-5)
    ems, item = torch.from_numpy(labels["ems"]), torch.from_numpy(labels["item"])
    mask, action = torch.from_numpy(labels["mask"]), torch.from_numpy(labels["action"])
    togo = torch.from_numpy(labels["togo"])
    compared, score = torch.from_numpy(labels["compared"]), torch.from_numpy(labels["score"])
    history = []
    for epoch in range(1, epochs + 1):
        model.train()
        perm = torch.randperm(action.shape[0], generator=gen)
        ce_sum = vl_sum = agree = 0.0
        for start in range(0, perm.shape[0], minibatch):
            idx = perm[start:start + minibatch]
            logits, value = model(*trim_padding(ems[idx], item[idx], mask[idx]))
            if temperature > 0:
                comp = compared[idx]
                valid = comp >= 0
                target = torch.softmax((score[idx] / temperature).masked_fill(~valid, -torch.inf), -1)
                logp = torch.log_softmax(logits, -1).gather(-1, comp.clamp_min(0))
                ce = -(target * logp).masked_fill(~valid, 0.0).sum(-1).mean()
            else:
                ce = F.cross_entropy(logits, action[idx])
            vl = F.mse_loss(value, togo[idx])
            loss = ce + value_coef * vl
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 0.5)
            opt.step()
            ce_sum += float(ce.detach()) * idx.shape[0]
            vl_sum += float(vl.detach()) * idx.shape[0]
            agree += float((logits.argmax(-1) == action[idx]).sum())
        model.eval()
        n = perm.shape[0]
        row = {"epoch": epoch, "cross_entropy": round(ce_sum / n, 5), "value_loss": round(vl_sum / n, 6),
               "agreement": round(agree / n, 4), "val_utilization": round(float(validate(model)), 4)}
        history.append(row)
        if on_epoch is not None:
            on_epoch(epoch, model, row["val_utilization"])
    return history


def run(args) -> dict:
    from tamp.experiments.runner import run_jobs

    from .train import VALIDATION_SEED, git_revision

    search = parse_search(args.search)
    for name in ("episodes", "chunk", "epochs", "minibatch", "workers"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not args.lr > 0 or args.value_coef < 0 or args.temperature < 0:
        raise ValueError(f"--lr must be > 0, --value-coef and --temperature >= 0; got {args.lr}, "
                         f"{args.value_coef}, {args.temperature}")
    import torch

    from .checkpoint import load_policy_model, save_policy
    from .learned import greedy_utilization

    torch.set_num_threads(1)
    base = preset(args.preset)
    spec = base.with_cell(args.train_cell)
    model, init_card = load_policy_model(args.init_from)  # fails here, naming the file, if it is bad
    k = int(init_card.get("k", DEFAULT_ENV_K))
    run_dir, policy_out = args.run_dir, args.policy_out or args.run_dir / "policy"
    config = {"preset": base.name, "train_cell": spec.cell_m, "k": k, "init_from": str(args.init_from),
              "search": list(search)}
    jobs = [{"key": str(first), "first": first, "count": min(args.chunk, args.episodes - first),
             "shard": str(run_dir / "labels" / f"episodes_{first:06d}.npz"), **config}
            for first in range(0, args.episodes, args.chunk)]
    out = {"preset": base.name, "search": list(search), "episodes": args.episodes, "run_dir": str(run_dir)}
    if args.phase in ("labels", "all"):
        done = run_jobs(label_chunk, jobs, journal=run_dir / "labels.jsonl", workers=args.workers,
                        desc="search labels", config=config)
        out.update(decisions=sum(r["decisions"] for r in done), label_cpu_hours=sum(r["cpu_s"] for r in done) / 3600,
                   search_utilization=float(np.mean([r["utilization_mean"] for r in done])))
    if args.phase in ("fit", "all"):
        from tamp.experiments.runner import load_journal

        journal = load_journal(run_dir / "labels.jsonl")
        finished = [journal[j["key"]] for j in jobs if j["key"] in journal]
        labels = load_labels([Path(r["shard"]) for r in finished])
        label_cpu_h = sum(r["cpu_s"] for r in finished) / 3600
        val_seqs = [generate_sequence(spec, 150, VALIDATION_SEED + i) for i in range(VALIDATION_SEQUENCES)]
        validate = lambda m: greedy_utilization(m, spec, val_seqs, k).mean()  # noqa: E731
        start_val = float(validate(model))
        best = {"val": start_val, "epoch": 0}
        t0, c0 = time.time(), time.process_time()

        def card(val: float, epoch: int) -> dict:
            fit_cpu_h = (time.process_time() - c0) / 3600
            prior = float(init_card.get("cpu_hours", 0.0))
            return {**{key: init_card[key] for key in ("preset", "train_cell_m", "eval_cell_m", "k", "model", "ppo",
                                                        "parameters", "env_steps") if key in init_card},
                    "name": policy_out.name, "cpu_hours": round(prior + label_cpu_h + fit_cpu_h, 4),
                    "validation_utilization": round(val, 4), "validation_sequences": VALIDATION_SEQUENCES,
                    "validation_seed": VALIDATION_SEED, "git_revision": git_revision(),
                    "created_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                    "distillation": {"init_from": str(args.init_from), "init_cpu_hours": prior,
                                     "search": list(search),
                                     "episodes": sum(j["count"] for j in jobs if j["key"] in journal),
                                     "decisions": int(labels["action"].shape[0]), "epoch": epoch,
                                     "epochs": args.epochs, "lr": args.lr, "temperature": args.temperature,
                                     "label_cpu_hours": round(label_cpu_h, 4),
                                     "fit_cpu_hours": round(fit_cpu_h, 4), "fit_wall_s": round(time.time() - t0, 1),
                                     "init_validation_utilization": round(start_val, 4)},
                    "command": "tamp distill " + " ".join(sys.argv[2:])}

        def on_epoch(epoch, m, val):
            if val > best["val"]:
                best.update(val=val, epoch=epoch)
                save_policy(run_dir / "best", m, card(val, epoch))
                save_policy(policy_out, m, card(val, epoch))

        history = fit(model, labels, epochs=args.epochs, lr=args.lr, minibatch=args.minibatch,
                      value_coef=args.value_coef, validate=validate, seed=args.seed,
                      temperature=args.temperature, on_epoch=on_epoch)
        (run_dir / "fit_log.json").write_text(json.dumps(history, indent=2) + "\n")
        out.update(decisions=int(labels["action"].shape[0]), init_validation_utilization=round(start_val, 4),
                   best_validation_utilization=round(best["val"], 4), best_epoch=best["epoch"], history=history,
                   policy=str(policy_out) if best["epoch"] else None)
        print(f"distilled {labels['action'].shape[0]} search decisions: validation {start_val:.4f} -> "
              f"{best['val']:.4f} (epoch {best['epoch']})" + ("" if best["epoch"] else "; no epoch improved, "
                                                               "nothing written"))
    return out
