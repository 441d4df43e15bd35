"""``tamp eval srp --backend ray`` on a local Ray instance (loopback only, token authentication
on): the local pool's results exactly, a killed driver's run resumed from its journal, and a
worker that dies mid-sequence retried without losing or duplicating a result."""
from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import pytest

import tamp.experiments.srp_eval as srp_eval
from tamp.cli import main

SEQUENCES = 8
EVAL = ["eval", "srp", "--length", "30", "--policy", "dbl-gap", "--arms", "none,srp", "--max-nodes", "20"]


@pytest.fixture(scope="module")
def ray_address():
    """One local Ray instance for the module: 2 CPUs, every port on 127.0.0.1, a fresh token."""
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    with pytest.MonkeyPatch.context() as env:
        # read when ray is imported: a single-machine instance binds the loopback address
        env.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        env.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))  # recent Ray refuses connections without it
        env.delenv("RAY_ADDRESS", raising=False)
        import ray

        # workers start in the directory the instance was started from, as on a cluster; the
        # jobs' relative paths (policies/) must still mean the driver's directory
        root = os.getcwd()
        os.chdir(temp_dir)
        try:
            context = ray.init(num_cpus=2, include_dashboard=False, object_store_memory=100 * 2**20,
                               _temp_dir=temp_dir, log_to_driver=False)
        finally:
            os.chdir(root)
        address = context.address_info["gcs_address"]
        assert address.startswith("127.0.0.1:")
        try:
            yield address
        finally:
            ray.shutdown()
            shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture(scope="module")
def local_rows(tmp_path_factory):
    """The local pool's per-sequence rows and summary on the first SEQUENCES test sequences."""
    out = tmp_path_factory.mktemp("local") / "srp.json"
    assert main(EVAL + ["--sequences", str(SEQUENCES), "--workers", "2", "--out", str(out)]) == 0
    return _journal_rows(out), json.loads(out.read_text())


def _journal_rows(out) -> dict[str, dict]:
    """Every result row of ``out``'s journal by key, timings left out; a duplicated key fails."""
    rows: dict[str, dict] = {}
    for line in (out.with_name(f"{out.stem}.srp.jsonl")).read_text().splitlines():
        row = json.loads(line)
        if row["key"] == "__config__":
            continue
        assert row["key"] not in rows, f"{row['key']} recorded twice"
        rows[row["key"]] = _without_timing(row["result"])
    return rows


def _is_timing(key: str) -> bool:
    """Wall or CPU times (``wall_s``, ``plan_time_s_median``, ``decision_ms_median``): the only
    figures allowed to differ."""
    return re.search(r"_m?s(_|$)", key) is not None


def _without_timing(value):
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if not _is_timing(k)}
    if isinstance(value, list):
        return [_without_timing(v) for v in value]
    return value


def _keys(n: int) -> list[str]:
    return [f"seq{i}" for i in range(n)]


def test_ray_backend_gives_the_local_pools_results_exactly(local_rows, ray_address, tmp_path):
    rows, summary = local_rows
    assert sum(len(r["srp"]["triggers"]) for r in rows.values()) >= SEQUENCES  # SRP planned on these
    out = tmp_path / "srp.json"
    assert main(EVAL + ["--sequences", str(SEQUENCES), "--backend", "ray", "--out", str(out)]) == 0
    assert _journal_rows(out) == rows
    assert _without_timing(json.loads(out.read_text())) == _without_timing(summary)


def test_killed_ray_run_resumes_from_its_journal(local_rows, ray_address, tmp_path):
    rows, _ = local_rows
    out = tmp_path / "srp.json"
    journal = out.with_name("srp.srp.jsonl")
    argv = EVAL + ["--sequences", str(SEQUENCES), "--backend", "ray", "--out", str(out)]
    # a second driver, connected to the running instance through RAY_ADDRESS as a user's would be
    driver = subprocess.Popen([sys.executable, "-c", "import sys; from tamp.cli import main; sys.exit(main())",
                               *argv], env=dict(os.environ, RAY_ADDRESS=ray_address),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and driver.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 2:  # config + one sequence
            break
        time.sleep(0.02)
    assert driver.poll() is None, "the driver ended before it could be killed"
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    before = journal.read_text().splitlines()
    finished = set(_journal_rows(out))
    assert 1 <= len(finished) < SEQUENCES

    assert main(argv) == 0
    after = journal.read_text().splitlines()
    assert after[:len(before)] == before  # finished sequences are kept, not planned again
    assert _journal_rows(out) == rows  # and each sequence is in the journal once


def test_worker_that_dies_mid_sequence_is_retried_once_and_recorded_once(local_rows, ray_address, tmp_path,
                                                                           monkeypatch):
    rows, _ = local_rows
    attempts = tmp_path / "attempts"
    attempts.mkdir()
    evaluate = srp_eval.evaluate_sequence

    def dies_after_planning_seq1_once(job):  # pickled by value into the Ray workers
        result = evaluate(job)
        marker = attempts / f"{job['key']}.{len(list(attempts.glob(job['key'] + '.*')))}"
        marker.touch()
        if job["key"] == "seq1" and marker.suffix == ".0":
            os._exit(1)  # the worker process dies before it can return seq1
        return result

    monkeypatch.setattr(srp_eval, "evaluate_sequence", dies_after_planning_seq1_once)
    out = tmp_path / "srp.json"
    assert main(EVAL + ["--sequences", "4", "--backend", "ray", "--out", str(out)]) == 0
    assert sorted(p.name for p in attempts.iterdir()) == ["seq0.0", "seq1.0", "seq1.1", "seq2.0", "seq3.0"]
    assert _journal_rows(out) == {k: rows[k] for k in _keys(4)}


def test_learned_policy_evaluation_on_ray_equals_the_local_one(ray_address, tmp_path):
    argv = ["eval", "policy", "--policy", "learned", "--sequences", "2"]  # its checkpoint: policies/, relative
    assert main(argv + ["--out", str(tmp_path / "local.json")]) == 0
    assert main(argv + ["--backend", "ray", "--out", str(tmp_path / "ray.json")]) == 0
    rows = {}
    for name in ("local", "ray"):
        journal = (tmp_path / f"{name}.learned-k1.jsonl").read_text().splitlines()
        rows[name] = sorted((_without_timing(json.loads(line)) for line in journal), key=lambda r: r["key"])
    assert rows["ray"] == rows["local"] and len(rows["ray"]) == 3  # journals hold completion order

