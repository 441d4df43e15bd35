"""Throughput of Tianshou's masked PPO against ``tamp.policy.ppo`` on the same model and sizes.

    python -m tamp.policy.tianshou_baseline

Tianshou 2.0.1 (``DummyVectorEnv`` of ``StablePackingEnv`` + ``Collector`` + ``PPO.update``, the
actor returning masked logits) and the batched env + lean PPO, alternating in one process;
prints seconds per 64 x 32 = 2048 environment steps for collection and for 3 PPO epochs.
Tianshou's PPO calls the actor and the critic as separate modules, so the shared transformer
trunk runs twice per minibatch (and again for the buffer's values before the update).

Tianshou is the optional ``tianshou`` extra (``pip install -e ".[tianshou]"``); nothing else
in ``tamp`` uses it.
"""
import time

import torch

from tamp.packing.env import BatchPackingEnv, StablePackingEnv
from tamp.packing.spec import preset
from tamp.policy.model import ModelConfig, PackingTransformer
from tamp.policy.ppo import PPOConfig, collect, trim_padding, update


def inputs(obs):
    return trim_padding(torch.as_tensor(obs.ems), torch.as_tensor(obs.item), torch.as_tensor(obs.mask).bool())


class Actor(torch.nn.Module):
    """Masked logits of the shared transformer (Tianshou's actor signature)."""

    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, obs, state=None, info=None):
        return self.m(*inputs(obs))[0], state


class Critic(torch.nn.Module):
    """Value head of the same transformer."""

    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, obs, **kw):
        return self.m(*inputs(obs))[1][:, None]


def main(rounds: int = 2) -> None:
    try:
        from tianshou.algorithm import PPO
        from tianshou.algorithm.modelfree.reinforce import DiscreteActorPolicy
        from tianshou.algorithm.optim import AdamOptimizerFactory
        from tianshou.data import Collector, VectorReplayBuffer
        from tianshou.env import DummyVectorEnv
        from tianshou.utils.torch_utils import policy_within_training_step, torch_train_mode
    except ImportError as e:
        raise ImportError('the Tianshou comparison needs the tianshou extra: '
                          f'pip install -e ".[tianshou]" ({e})') from None
    torch.set_num_threads(1)
    spec = preset("rs64").with_cell(0.06)
    K, N, T = 32, 64, 32
    model = PackingTransformer(ModelConfig())
    venv = DummyVectorEnv([lambda: StablePackingEnv(spec, k=K) for _ in range(N)])
    venv.seed(list(range(N)))
    policy = DiscreteActorPolicy(actor=Actor(model), action_space=venv.action_space[0])
    algo = PPO(policy=policy, critic=Critic(model), optim=AdamOptimizerFactory(lr=3e-4), gamma=1.0,
               max_grad_norm=0.5, ent_coef=0.01, value_clip=True)
    buf = VectorReplayBuffer(N * T, N)
    col = Collector(algo, venv, buf)
    col.reset()
    benv = BatchPackingEnv(spec, N, K, 0)
    gen = torch.Generator().manual_seed(0)
    opt = torch.optim.Adam(model.parameters(), 3e-4)
    cfg = PPOConfig()
    for _ in range(rounds):
        buf.reset()
        with policy_within_training_step(policy), torch_train_mode(policy, False):
            t = time.time()
            col.collect(n_step=N * T)
            tc = time.time() - t
        with policy_within_training_step(policy), torch_train_mode(policy):
            t = time.time()
            algo.update(buffer=buf, batch_size=512, repeat=3)
            tu = time.time() - t
        print(f"tianshou collect {tc:.2f} s update {tu:.2f} s per {N * T} steps", flush=True)
        t = time.time()
        b = collect(model, benv, T, gen)
        tc = time.time() - t
        t = time.time()
        update(model, opt, b, cfg, gen)
        tu = time.time() - t
        print(f"tamp     collect {tc:.2f} s update {tu:.2f} s per {N * T} steps", flush=True)


if __name__ == "__main__":
    main()
