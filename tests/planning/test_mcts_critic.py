"""The MCTS rollout reward sees the learned critic of the final bin (founding paper Sec. III-D.1)."""
import pytest
import torch

from tamp.packing import BinState, preset
from tamp.packing.sequences import generate_sequence
from tamp.planning import mcts
from tamp.planning.mcts import MCTSConfig, mcts_search
from tamp.planning.rollout import place_with_policy
from tamp.policy import LearnedPolicy
from tamp.policy.checkpoint import save_policy
from tamp.policy.model import ModelConfig, PackingTransformer

RS64 = preset("rs64")
W_V = 5.0


@pytest.fixture
def policy(tmp_path):
    """An untrained network whose critic expects about 0.1 more utilisation to come."""
    torch.manual_seed(0)
    model = PackingTransformer(ModelConfig(embed=32, blocks=1))
    with torch.no_grad():
        model.critic[-1].bias.fill_(0.1)
    save_policy(tmp_path / "pol", model, {"preset": "rs64", "k": 32})
    return LearnedPolicy.load(tmp_path / "pol")


def first_trigger(policy, seed: int):
    """The bin and the item at the first arrival of sequence ``seed`` with no stable placement."""
    state = BinState(RS64)
    for item in generate_sequence(RS64, 150, seed):
        if place_with_policy(state, item, policy, policy.k) is None:
            return state, item
    raise AssertionError(f"sequence {seed} never blocked")


def test_root_reward_is_the_critic_of_the_blocked_bin_not_the_utilisation(policy):
    state, item = first_trigger(policy, 3)
    res = mcts_search(state, item, policy, MCTSConfig(max_nodes=1, w_v=W_V, k=policy.k))
    assert not res.success
    u = state.utilization  # the root rollout packs nothing: the new item is the blocked last item
    assert res.best_reward == pytest.approx(W_V * policy.terminal_value(state, item) + u, abs=1e-9)
    assert abs(res.best_reward - (W_V + 1) * u) > 1e-3


def test_every_backed_up_reward_carries_a_critic_term_that_is_not_the_utilisation(policy, monkeypatch):
    backed: list[float] = []
    terminal: list[tuple[float, float]] = []  # (utilisation, critic) of each rollout's final bin
    monkeypatch.setattr(mcts, "_backprop", lambda path, r, inner=mcts._backprop: (backed.append(r), inner(path, r)))
    value = policy.value

    def recorded(state, item):
        v = value(state, item)
        terminal.append((state.utilization, v))
        return v

    monkeypatch.setattr(policy, "value", recorded)
    state, item = first_trigger(policy, 5)
    res = mcts_search(state, item, policy, MCTSConfig(max_nodes=12, w_v=W_V, k=policy.k))
    assert len(backed) >= 6 and len(terminal) >= len(backed)
    rewards = [W_V * v + u for u, v in terminal]
    for r in backed:
        u, v = min(terminal, key=lambda t: abs(W_V * t[1] + t[0] - r))
        assert r == pytest.approx(W_V * v + u, abs=1e-9)
        assert abs(r - (W_V + 1) * u) > 1e-3, "the critic term collapsed to the utilisation"
    assert res.success or res.best_reward == pytest.approx(max(rewards), abs=1e-9)
