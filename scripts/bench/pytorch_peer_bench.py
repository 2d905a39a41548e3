#!/usr/bin/env python3
"""The PyTorch peer of `medirl bench train-step` and `medirl bench mdp`.

What a user would write instead of medirl, in PyTorch eager: the same MS-FCN
(docs/network.md: trunk 5x5x32, fine 5x5x32 + 3x3x32, pooled coarse 5x5x64 twice,
nearest x2 upsampling, concatenation, 1x1x32 fuse, 1x1 output, BN + ReLU after every
hidden conv, cost = softplus), the canonical MDP of docs/mdp.md (K sweeps of soft value
iteration over the eight moves, the policy, K steps of expected visitation), the MaxEnt
gradient mu_D - E[mu] pushed back through the network, and an Adam step.

usage: pytorch_peer_bench.py train-step [--batch 8] [--size 100] [--iterations 150]
                                        [--threads 2] [--steps 3]
       pytorch_peer_bench.py mdp [--batch 8] [--size 100] [--iterations 150]
                                 [--threads 2] [--repeats 3]

Prints one JSON line: samples_per_s (train-step) or maps_per_s (mdp), with the settings
and torch's version. Random maps, starts, goals and straight demonstrations: the work per
step does not depend on the values. Needs only torch.
"""
import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

# docs/mdp.md's moves: (d_row, d_col), N NE E SE S SW W NW.
MOVES = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]
LENGTHS = [1.0 if a % 2 == 0 else math.sqrt(2.0) for a in range(8)]
NEG = -1e30  # the "-inf" sentinel


def shifted(x, dr, dc, fill):
    """y[r, c] = x[r + dr, c + dc] where that exists, else fill (x: [B, H, W])."""
    b, h, w = x.shape
    y = torch.full_like(x, fill)
    rs, re = max(0, -dr), min(h, h - dr)
    cs, ce = max(0, -dc), min(w, w - dc)
    y[:, rs:re, cs:ce] = x[:, rs + dr : re + dr, cs + dc : ce + dc]
    return y


def exists(h, w, dtype):
    """[8, H, W]: 1 where the move stays in the grid."""
    ones = torch.ones(1, h, w, dtype=dtype)
    return torch.stack([shifted(ones, dr, dc, 0.0)[0] for dr, dc in MOVES])


@torch.no_grad()
def soft_q(reward, goal, gamma, k):
    """K sweeps of soft VI (docs/mdp.md): Q [B, 8, H, W], the moves that exist [8, H, W]
    and the goal mask [B, H, W]; in the reward's dtype."""
    b, h, w = reward.shape
    valid = exists(h, w, reward.dtype) > 0
    goal_mask = torch.zeros(b, h, w, dtype=torch.bool)
    goal_mask[torch.arange(b), goal[:, 0], goal[:, 1]] = True
    neg = torch.tensor(NEG, dtype=reward.dtype)
    v = torch.full((b, h, w), NEG, dtype=reward.dtype)
    v[goal_mask] = 0.0
    step_reward = torch.stack([reward * l for l in LENGTHS], dim=1)
    q = None
    for _ in range(k):
        q = torch.stack([shifted(v, dr, dc, NEG) for dr, dc in MOVES], dim=1) * gamma + step_reward
        q = torch.where(valid[None], q, neg)
        v = torch.logsumexp(q, dim=1)
        v = torch.where(goal_mask, torch.zeros_like(v), v)
    return q, valid, goal_mask


@torch.no_grad()
def soft_vi_and_visitation(reward, goal, start, gamma, k):
    """Policy by K sweeps of soft VI, then E[mu] by K forward steps (docs/mdp.md)."""
    b, h, w = reward.shape
    q, valid, goal_mask = soft_q(reward, goal, gamma, k)
    policy = torch.softmax(q, dim=1) * valid[None]
    policy = torch.where(goal_mask[:, None], torch.zeros_like(policy), policy)
    d = torch.zeros(b, h, w)
    d[torch.arange(b), start[:, 0], start[:, 1]] = 1.0
    mu = torch.zeros(b, h, w)
    for _ in range(k):
        d = torch.where(goal_mask, torch.zeros_like(d), d)
        flow = d[:, None] * policy  # [B, 8, H, W]
        mu += sum(flow[:, a] * LENGTHS[a] for a in range(8))
        # Flow from s by move a lands on s + move: the target reads its source at -move.
        d = gamma * sum(shifted(flow[:, a], -dr, -dc, 0.0) for a, (dr, dc) in enumerate(MOVES))
    return mu


def conv(i, o, k):
    return nn.Sequential(nn.Conv2d(i, o, k, padding=k // 2), nn.BatchNorm2d(o), nn.ReLU())


class MsFcn(nn.Module):
    def __init__(self, channels):
        super().__init__()
        self.trunk = conv(channels, 32, 5)
        self.fine = nn.Sequential(conv(32, 32, 5), conv(32, 32, 3))
        self.coarse = nn.Sequential(conv(32, 64, 5), conv(64, 64, 5))
        self.fuse = conv(96, 32, 1)
        self.out = nn.Conv2d(32, 1, 1)

    def forward(self, x):
        t = self.trunk(x)
        c = self.coarse(F.max_pool2d(t, 2, ceil_mode=True))
        c = F.interpolate(c, scale_factor=2, mode="nearest")[..., : t.shape[2], : t.shape[3]]
        z = self.out(self.fuse(torch.cat([self.fine(t), c], dim=1)))
        return F.softplus(z[:, 0])


def tasks(b, n, gen):
    """Starts and goals 10-20 cells apart on a diagonal, and their straight demonstrations."""
    start = torch.randint(20, n - 40, (b, 2), generator=gen)
    goal = start + torch.randint(10, 20, (b, 1), generator=gen)
    return start, goal


def demo_visitation(start, goal, n, gamma):
    b = start.shape[0]
    mu = torch.zeros(b, n, n)
    for i in range(b):
        (r, c), (gr, gc) = start[i].tolist(), goal[i].tolist()
        step = 0
        while (r, c) != (gr, gc):
            dr, dc = (gr > r) - (gr < r), (gc > c) - (gc < c)
            mu[i, r, c] += gamma**step * (math.sqrt(2.0) if dr and dc else 1.0)
            r, c, step = r + dr, c + dc, step + 1
    return mu


def train_step(args):
    gen = torch.Generator().manual_seed(1)
    net = MsFcn(4)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.randn(args.batch, 4, args.size, args.size, generator=gen)
    start, goal = tasks(args.batch, args.size, gen)
    mu_d = demo_visitation(start, goal, args.size, 0.99)

    def step():
        opt.zero_grad()
        cost = net(x)
        mu = soft_vi_and_visitation(-cost.detach(), goal, start, 0.99, args.iterations)
        # d(-L)/d cost = mu_D - E[mu] (reward = -cost).
        cost.backward(gradient=mu_d - mu)
        opt.step()

    step()  # warm-up
    t = time.perf_counter()
    for _ in range(args.steps):
        step()
    seconds = (time.perf_counter() - t) / args.steps
    return {"samples_per_s": args.batch / seconds, "ms_per_step": seconds * 1e3, "steps": args.steps}


def mdp(args):
    gen = torch.Generator().manual_seed(1)
    reward = -(torch.rand(args.batch, args.size, args.size, generator=gen) * 4 + 1)
    start, goal = tasks(args.batch, args.size, gen)
    soft_vi_and_visitation(reward, goal, start, 0.99, args.iterations)  # warm-up
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        soft_vi_and_visitation(reward, goal, start, 0.99, args.iterations)
        times.append(time.perf_counter() - t)
    seconds = sorted(times)[len(times) // 2]
    return {"maps_per_s": args.batch / seconds, "ms_per_batch": seconds * 1e3, "repeats": args.repeats}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["train-step", "mdp"])
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--size", type=int, default=100)
    p.add_argument("--iterations", type=int, default=150)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--steps", type=int, default=3)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    if args.size < 60 or args.batch < 1 or args.iterations < 1:
        p.error("--size must be at least 60, --batch and --iterations at least 1")
    torch.set_num_threads(args.threads)
    result = train_step(args) if args.what == "train-step" else mdp(args)
    result.update(
        {
            "what": args.what,
            "arch": "ms-fcn" if args.what == "train-step" else None,
            "backend": "pytorch-eager",
            "torch": torch.__version__,
            "threads": args.threads,
            "batch": args.batch,
            "size": args.size,
            "iterations": args.iterations,
        }
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
