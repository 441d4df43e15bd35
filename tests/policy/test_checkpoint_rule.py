"""One checkpoint rule for every command (``tamp.policy.registry``) and the arrivals critic's
item distribution where a spec has no item set of its own or too many sizes to enumerate."""
from pathlib import Path

import numpy as np
import pytest

from tamp.packing import BinState, Item
from tamp.packing.spec import BinSpec, preset
from tamp.policy import LearnedPolicy
from tamp.policy.checkpoint import save_policy
from tamp.policy.model import ModelConfig, PackingTransformer
from tamp.policy.registry import SHARED, checkpoint_for, own_checkpoint


def _save(root: Path, name: str) -> Path:
    save_policy(root / name, PackingTransformer(ModelConfig(embed=32, blocks=1)), {"preset": "rs64", "k": 32,
                                                                                 "env_steps": 0})
    return root / name


def test_a_preset_runs_its_own_checkpoint_else_the_shared_one(tmp_path):
    with pytest.raises(ValueError, match="no checkpoint for preset 'pallet'"):
        checkpoint_for("pallet", tmp_path)
    shared = _save(tmp_path, SHARED)
    assert checkpoint_for("pallet", tmp_path) == shared and own_checkpoint("pallet", tmp_path) is None
    own = _save(tmp_path, "gopt_pallet")
    assert checkpoint_for("pallet", tmp_path) == own == own_checkpoint("pallet", tmp_path)
    assert checkpoint_for("rs64", tmp_path) == shared


def test_every_command_resolves_the_shipped_checkpoint_on_the_pallet():
    from tamp.sim.run_folder import resolve_policy

    assert checkpoint_for("pallet").name == SHARED  # no pallet checkpoint is shipped
    _, description = resolve_policy("learned", "pallet")
    assert description == f"learned ({SHARED})"


def test_the_arrivals_critic_of_a_bin_without_an_item_set_takes_the_given_items(tmp_path):
    policy = LearnedPolicy.load(_save(tmp_path, "pol"))
    spec = BinSpec("user", (60, 50, 40), 0.01)
    state = BinState(spec)
    state.place(Item(0, (20, 20, 10)), 0, 0, False)
    with pytest.raises(ValueError, match="--items"):
        policy.terminal_value(state)
    policy.use_arrivals([Item(i, (20, 20, 10)) for i in range(3)] + [Item(3, (30, 10, 10))])
    types, p = policy._arrival_types(spec)
    assert [t.dims for t in types] == [(20, 20, 10), (10, 30, 10)] and np.allclose(p, [0.75, 0.25])
    assert np.isfinite(policy.terminal_value(state))


def test_the_arrivals_of_real_sized_cartons_are_a_sample_of_the_generator(tmp_path):
    policy = LearnedPolicy.load(_save(tmp_path, "pol"))
    spec = preset("pallet")
    types, p = policy._arrival_types(spec)
    assert len(types) <= 48 < len(spec.types()) and p.sum() == pytest.approx(1.0)
