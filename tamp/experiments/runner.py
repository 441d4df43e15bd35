"""Resumable experiment runs over many sequences, on a local process pool or a Ray cluster.

Results are appended one JSON line per finished job to a ``.jsonl`` file beside the final
output, flushed and fsynced, so an interrupted run keeps everything finished so far and a
rerun with the same file skips those jobs. A truncated last line (a kill mid-write) is
ignored and its job redone. With ``backend="ray"`` the jobs run as Ray tasks (the ``ray``
extra) on the cluster at ``RAY_ADDRESS``; every job must be a pure function of its dict.
"""
from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Callable

from tqdm import tqdm

RAY_RETRIES = 3  # attempts after the first when a Ray worker process dies mid-job


def journal_path(out: Path | None, tag: str) -> Path | None:
    """The journal of an experiment whose final JSON goes to ``out`` (None: no journal)."""
    return None if out is None else out.with_name(f"{out.stem}.{tag}.jsonl")


def load_journal(path: Path | None) -> dict[str, dict]:
    done: dict[str, dict] = {}
    if path is None or not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
            done[row["key"]] = row["result"]
        except (json.JSONDecodeError, KeyError, TypeError):
            continue
    return done


def run_jobs(fn: Callable[[dict], dict], jobs: list[dict], *, journal: Path | None = None, workers: int = 1,
             backend: str = "local", desc: str = "jobs", config: dict | None = None) -> list[dict]:
    """Run ``fn(job)`` for each job (each has a unique ``"key"``); returns results in job order.

    ``config`` is stored in the journal's first line; a journal written with another config is
    refused (so a rerun never mixes results of different settings).
    """
    keys = [j["key"] for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("job keys must be unique")
    done = load_journal(journal)
    header_key = "__config__"
    if journal is not None:
        if header_key in done and done[header_key] != (config or {}):
            raise ValueError(f"journal {journal} was written with another configuration {done[header_key]}; "
                             f"delete it or use another --out")
        journal.parent.mkdir(parents=True, exist_ok=True)
        if header_key not in done:
            _append(journal, header_key, config or {})
    todo = [j for j in jobs if j["key"] not in done]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=desc, disable=None)

    def record(key, result):
        done[key] = result
        if journal is not None:
            _append(journal, key, result)
        bar.update(1)

    if backend == "ray":
        ray = _connect_ray()
        # a job whose worker process dies is run again (a job is a pure function of its dict),
        # and only the attempt that returns is recorded, so nothing is lost or counted twice
        remote = ray.remote(max_retries=RAY_RETRIES)(_run_in)
        pending = {remote.remote(os.getcwd(), fn, j): j["key"] for j in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for r in ready:
                record(pending.pop(r), ray.get(r))
    elif backend != "local":
        raise ValueError(f"unknown backend {backend!r}; use 'local' or 'ray'")
    elif workers <= 1:
        for j in todo:
            record(j["key"], fn(j))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = {pool.submit(fn, j): j["key"] for j in todo}
            for f in as_completed(futs):
                record(futs[f], f.result())
    bar.close()
    return [done[k] for k in keys]


def _run_in(directory: str, fn: Callable[[dict], dict], job: dict) -> dict:
    """``fn(job)`` run from the driver's ``directory`` where this node has it: a Ray worker starts
    where its cluster was started, and a job's relative paths (``policies/``) are the driver's."""
    if os.path.isdir(directory):
        os.chdir(directory)
    return fn(job)


def _connect_ray():
    """The ``ray`` module, connected: to the instance this process already started, else to the
    cluster at ``RAY_ADDRESS`` (default ``auto``: one started with ``ray start`` on this machine)."""
    try:
        import ray
    except ImportError:
        raise ValueError('--backend ray needs the ray extra: pip install -e ".[ray]"') from None
    if not ray.is_initialized():
        address = os.environ.get("RAY_ADDRESS", "auto")
        try:
            ray.init(address=address)
        except ConnectionError as e:
            raise ValueError(f"--backend ray: no Ray cluster at RAY_ADDRESS={address!r} ({e}); start one with "
                             "`ray start --head` or set RAY_ADDRESS to the head node's address") from None
    return ray


def _append(path: Path, key: str, result: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps({"key": key, "result": result}) + "\n")
        f.flush()
        os.fsync(f.fileno())


def add_pool_arguments(parser) -> None:
    parser.add_argument("--workers", type=int, default=1, help="processes in the local pool")
    parser.add_argument("--backend", choices=["local", "ray"], default="local",
                        help="local process pool, or an existing Ray cluster (RAY_ADDRESS)")
