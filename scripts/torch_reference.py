#!/usr/bin/env python3
"""PyTorch peer of `genflow bench rl`'s update rows: one DrQ-v2 update on
vector observations (the critic step with the n-step TD target of the
soft-updated target critic, the actor step through min(Q1, Q2), the soft
update), at the shapes genflow measures. Optional; never part of the tests.

Install its one dependency in a throwaway virtual environment:

    python3 -m venv /tmp/torch-venv
    /tmp/torch-venv/bin/pip install torch numpy
    /tmp/torch-venv/bin/python scripts/torch_reference.py --threads 2

(PyPI's Linux wheel pulls in about 3 GB of CUDA libraries, which `import
torch` loads even on a CPU-only machine; the measurement uses the CPU.) Run
it right beside `genflow bench rl` on the same machine, alternating a few
rounds: only the ratio of the two means anything.
"""
import argparse
import time

import torch
from torch import nn


class Trunk(nn.Module):
    def __init__(self, d_in, feature):
        super().__init__()
        self.linear = nn.Linear(d_in, feature)
        self.norm = nn.LayerNorm(feature)

    def forward(self, x):
        return torch.tanh(self.norm(self.linear(x)))


def mlp(d_in, hidden, d_out):
    return nn.Sequential(nn.Linear(d_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, d_out))


class Actor(nn.Module):
    def __init__(self, obs, act, feature, hidden):
        super().__init__()
        self.trunk = Trunk(obs, feature)
        self.policy = mlp(feature, hidden, act)

    def forward(self, x):
        return torch.tanh(self.policy(self.trunk(x)))


class Critic(nn.Module):
    def __init__(self, obs, act, feature, hidden):
        super().__init__()
        self.trunk = Trunk(obs, feature)
        self.q1 = mlp(feature + act, hidden, 1)
        self.q2 = mlp(feature + act, hidden, 1)

    def forward(self, x, a):
        h = torch.cat([self.trunk(x), a], dim=1)
        return self.q1(h), self.q2(h)


def clipped(mu, std, clip):
    eps = (torch.randn_like(mu) * std).clamp(-clip, clip)
    x = mu + eps
    # straight-through clamp, as genflow and DrQ-v2's TruncatedNormal
    return x - x.detach() + x.clamp(-1 + 1e-6, 1 - 1e-6).detach()


def bench(hidden, batch, seconds, obs_dim=40, act_dim=7, feature=50, lr=3e-4, tau=0.01, std=0.2, clip=0.3):
    actor, critic, target = Actor(obs_dim, act_dim, feature, hidden), Critic(obs_dim, act_dim, feature, hidden), Critic(obs_dim, act_dim, feature, hidden)
    target.load_state_dict(critic.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=lr)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=lr)
    obs, next_obs = torch.randn(batch, obs_dim), torch.randn(batch, obs_dim)
    action, reward, discount = torch.rand(batch, act_dim) * 2 - 1, torch.rand(batch, 1), torch.full((batch, 1), 0.99**3)

    def update():
        with torch.no_grad():
            next_a = clipped(actor(next_obs), std, clip)
            t1, t2 = target(next_obs, next_a)
            y = reward + discount * torch.min(t1, t2)
        q1, q2 = critic(obs, action)
        critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        critic_opt.step()
        a = clipped(actor(obs), std, clip)
        q1, q2 = critic(obs, a)
        actor_loss = -torch.min(q1, q2).mean()
        actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        actor_opt.step()
        with torch.no_grad():
            for p, tp in zip(critic.parameters(), target.parameters()):
                tp.lerp_(p, tau)

    for _ in range(3):
        update()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 2:
        update()
        n += 1
    return n / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--hidden", type=int, nargs="+", default=[256, 1024])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    for h in args.hidden:
        rate = bench(h, args.batch, args.seconds)
        print(f"{'pytorch ' + torch.__version__ + f' update (vector obs, hidden {h}, batch {args.batch}, {args.threads} threads)':<72} {rate:>10.1f} updates/s", flush=True)


if __name__ == "__main__":
    main()
