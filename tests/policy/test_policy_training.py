"""A few-hundred-step PPO run through ``tamp train``: weights change, losses finite, resume works."""
import argparse
import csv
import math
from pathlib import Path

import pytest
import torch

from tamp.policy import train
from tamp.policy.checkpoint import load_policy_model
from tamp.policy.model import ModelConfig, PackingTransformer


def _args(tmp_path, **over):
    p = argparse.ArgumentParser()
    p.add_argument("--preset", default="rs64")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    train.configure(p)
    argv = ["--total-steps", "256", "--envs", "8", "--horizon", "16", "--epochs", "2", "--minibatch", "64",
            "--embed", "32", "--blocks", "1", "--eval-every", "1", "--eval-sequences", "4",
            "--checkpoint-every", "1", "--run-dir", str(tmp_path / "run"), "--policy-out", str(tmp_path / "pol")]
    for k, v in over.items():
        argv += [f"--{k.replace('_', '-')}", str(v)] if v is not True else [f"--{k.replace('_', '-')}"]
    return p.parse_args(argv)


def test_short_training_run_changes_weights_logs_finite_losses_and_resumes(tmp_path):
    result = train.run(_args(tmp_path))
    assert result["env_steps"] == 256 and result["updates"] == 2
    rows = list(csv.DictReader(open(tmp_path / "run" / "log.csv")))
    assert len(rows) == 2
    for r in rows:
        for key in ("policy_loss", "value_loss", "entropy", "approx_kl"):
            assert math.isfinite(float(r[key])), (key, r)
        assert 0.0 < float(r["val_utilization"]) <= 1.0
    torch.manual_seed(0)
    init = PackingTransformer(ModelConfig(embed=32, blocks=1))  # train.run seeds torch with --seed 0
    trained, card = load_policy_model(tmp_path / "pol")
    changed = [k for k, v in init.state_dict().items() if not torch.equal(v, trained.state_dict()[k])]
    assert len(changed) >= len(init.state_dict()) // 2
    assert card["preset"] == "rs64" and card["env_steps"] >= 128 and card["cpu_s"] > 0
    assert card["eval_cell_m"] == 0.01 and card["train_cell_m"] == 0.06

    # a second run in the same folder must resume, not overwrite
    with pytest.raises(ValueError, match="--resume"):
        train.run(_args(tmp_path))
    resumed = train.run(_args(tmp_path, total_steps=512, resume=True))
    assert resumed["env_steps"] == 512 and resumed["updates_this_run"] == 2
    assert len(list(csv.DictReader(open(tmp_path / "run" / "log.csv")))) == 4
    last, last_card = load_policy_model(tmp_path / "run" / "last")  # the weights where the run stopped
    saved = torch.load(tmp_path / "run" / "train_state.pt", weights_only=True)["model"]
    assert all(torch.equal(v, saved[k]) for k, v in last.state_dict().items())
    assert last_card["env_steps"] == 512
    with pytest.raises(ValueError, match="another setup"):
        train.run(_args(tmp_path, total_steps=768, resume=True, lr=1e-3))


def test_corrupted_training_state_is_refused(tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "train_state.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="train_state.pt is corrupted"):
        train.run(_args(tmp_path, resume=True))


def test_learning_rate_decays_linearly_to_lr_final(tmp_path):
    train.run(_args(tmp_path, lr=1e-3, lr_final=0))  # 2 updates of 128 steps towards 256
    saved = torch.load(tmp_path / "run" / "train_state.pt", weights_only=True)
    assert saved["optim"]["param_groups"][0]["lr"] == pytest.approx(0.5e-3)  # set before the last update
    with pytest.raises(ValueError, match="another setup"):  # the schedule is part of the setup
        train.run(_args(tmp_path, total_steps=384, lr=1e-3, resume=True))


@pytest.mark.parametrize("flag, value", [("lr_final", 2e-3), ("clip", 1.5), ("gae_lambda", -0.1)])
def test_bad_ppo_settings_are_refused_with_their_value(tmp_path, flag, value):
    with pytest.raises(ValueError, match=f"--{flag.replace('_', '-')} .*{value}"):
        train.run(_args(tmp_path, lr=1e-3, **{flag: value}))
