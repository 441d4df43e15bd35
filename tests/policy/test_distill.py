"""Expert iteration: search labels are admitted actions with the right targets, the fit learns
them, a rerun resumes, and a bad shard is named."""
import argparse
from pathlib import Path

import numpy as np
import pytest

from tamp.policy import distill
from tamp.policy.checkpoint import load_policy_model, save_policy
from tamp.policy.model import ModelConfig, PackingTransformer


@pytest.fixture
def teacher(tmp_path):
    save_policy(tmp_path / "teacher", PackingTransformer(ModelConfig(embed=32, blocks=1)),
                {"preset": "rs64", "k": 32, "env_steps": 1000, "cpu_hours": 0.5})
    return tmp_path / "teacher"


def _args(tmp_path, teacher, *extra):
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    distill.configure(p)
    return p.parse_args(["--init-from", str(teacher), "--search", "2,2,1", "--episodes", "3", "--chunk", "2",
                         "--run-dir", str(tmp_path / "run"), *extra])


def test_labels_then_fit_then_resume(tmp_path, teacher):
    out = distill.run(_args(tmp_path, teacher, "--phase", "labels"))
    shards = sorted((tmp_path / "run" / "labels").glob("*.npz"))
    assert len(shards) == 2 and out["decisions"] > 20
    labels = distill.load_labels(shards)
    n = labels["action"].shape[0]
    assert n == out["decisions"] and labels["mask"][np.arange(n), labels["action"]].all()
    assert (labels["togo"] > 0).all() and labels["togo"].max() < 1  # utilisation still to come
    assert labels["togo"][0] > labels["togo"][1]  # the first decision has more still to come
    # the chosen action is the best-scored of those the search compared (score 0, the rest below)
    best = labels["compared"][np.arange(n), np.argmax(labels["score"], 1)]
    assert (best == labels["action"]).all() and (labels["score"].max(1) == 0).all()

    for temperature in (0.0, 0.01):
        model, _ = load_policy_model(teacher)
        hist = distill.fit(model, labels, epochs=6, lr=3e-3, minibatch=32, value_coef=0.5, validate=lambda m: 0.0,
                           seed=0, temperature=temperature)
        assert hist[-1]["cross_entropy"] < hist[0]["cross_entropy"]
        assert hist[-1]["value_loss"] < hist[0]["value_loss"]

    res = distill.run(_args(tmp_path, teacher, "--epochs", "1"))  # labels come from the journal
    assert res["decisions"] == n and "best_validation_utilization" in res
    if res["policy"] is not None:
        _, card = load_policy_model(res["policy"])
        assert card["distillation"]["decisions"] == n and card["cpu_hours"] > 0.5 and card["env_steps"] == 1000


def test_bad_shard_and_options_are_named(tmp_path, teacher):
    distill.run(_args(tmp_path, teacher, "--phase", "labels"))
    shard = sorted((tmp_path / "run" / "labels").glob("*.npz"))[0]
    shard.write_bytes(b"not a shard")
    with pytest.raises(ValueError, match=shard.name):
        distill.run(_args(tmp_path, teacher, "--phase", "fit"))
    with pytest.raises(ValueError, match="--episodes"):
        distill.run(_args(tmp_path, teacher, "--episodes", "0"))
    with pytest.raises(ValueError, match="three integers"):
        distill.run(_args(tmp_path, teacher, "--search", "2,2"))
    with pytest.raises(ValueError, match="no label shards"):
        distill.load_labels([])
