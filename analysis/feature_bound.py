#!/usr/bin/env python3
"""Is the obstacle information in the features? Trains classifiers on the ground-truth
labels (non-traversable vs traversable seen in-world cells) of the training split and
scores them by AUC on the test split: what a map built from these channels could reach if
it were told the answer, against which an IRL-learned cost's obstacle AUC is read.
With a cost map it also gives that map's AUC by distance to the demonstration.
With --collisions it asks the same of the trajectory classification: the CNN's probability
of "not traversable" made a cost map (1 + 99·p, the drivers' ground and blocked costs),
scored like `medirl evaluate` scores a map (each trajectory's mean cost per cell, the
threshold at the highest demonstration's, so FPR 0) on the evaluation's collision
trajectories (`metrics::collision_trajectories`: the demonstration shifted by ±2, 4, 6, 8
cells along rows and columns, and the straight line from its start to its goal, where they
enter a non-traversable cell), beside the drivers' hidden cost and the --cost map on the
same trajectories: what FNR a map from these channels reaches when it is told which cells
are obstacles.

usage: feature_bound.py TRAIN.npz TEST.npz [--cost COST.npy] [--epochs 8] [--seed 0]
                        [--collisions]

TRAIN.npz / TEST.npz are `medirl dataset export D --npz`'s (a simulated dataset: they need
`traversable` and `hidden_cost`); COST.npy is `medirl infer --shard D/test.shard`'s
cost.npy. The cells scored are those `medirl evaluate` scores for `auc_not_traversable`:
seen (visibility > 0), in the world (finite hidden cost) and labelled. Features are
standardised with the training split's per-channel mean and deviation. Two classifiers:
per-cell logistic regression (a 1 × 1 convolution) and a small CNN (three 5 × 5 / 5 × 5 /
3 × 3 convolutions of 32 channels with ReLU, then 1 × 1), Adam, batch 16, binary cross
entropy over the scored cells. Needs torch, numpy and scipy. Used by docs/evaluation.md.
"""
import argparse
import os
import sys

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.stats import rankdata

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from collisions import collision_trajectories, fnr_at_fpr0  # noqa: E402


def scored(z):
    """Features, labels (1 = not traversable) and the mask of scored cells."""
    f = z["features"].astype(np.float32)
    t = z["traversable"]
    mask = (f[:, 2] > 0) & np.isfinite(z["hidden_cost"]) & (t != 255)
    return f, (t == 0).astype(np.float32), mask


def auc(score, positive):
    """P(score of a positive > score of a negative), ties counted half."""
    r = rankdata(score)
    n1 = positive.sum()
    n0 = len(positive) - n1
    return (r[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)


def train_classifier(net, x, y, mask, epochs, lr, seed):
    torch.manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr)
    for _ in range(epochs):
        order = torch.randperm(len(x))
        for b in range(0, len(x), 16):
            i = order[b : b + 16]
            out = net(x[i])[:, 0]
            m = mask[i]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(out[m], y[i][m])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return net


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("train")
    ap.add_argument("test")
    ap.add_argument("--cost")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--collisions", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(2)
    ftr, ytr, mtr = scored(np.load(args.train))
    zte = np.load(args.test)
    fte, yte, mte = scored(zte)
    mean = ftr.mean(axis=(0, 2, 3), keepdims=True)
    dev = ftr.std(axis=(0, 2, 3), keepdims=True) + 1e-6
    xtr = torch.tensor((ftr - mean) / dev)
    xte = torch.tensor((fte - mean) / dev)
    channels = xtr.shape[1]
    positive = yte[mte].astype(bool)
    print(f"test cells scored: {mte.sum()} ({positive.mean():.3f} not traversable)")
    for c in range(channels):
        print(f"channel {c}: AUC {auc(fte[:, c][mte], positive):.3f}")
    for name, net, lr in [
        ("per-cell logistic regression", torch.nn.Conv2d(channels, 1, 1), 1e-2),
        (
            "CNN 5x5-5x5-3x3, 32 channels",
            torch.nn.Sequential(
                torch.nn.Conv2d(channels, 32, 5, padding=2),
                torch.nn.ReLU(),
                torch.nn.Conv2d(32, 32, 5, padding=2),
                torch.nn.ReLU(),
                torch.nn.Conv2d(32, 32, 3, padding=1),
                torch.nn.ReLU(),
                torch.nn.Conv2d(32, 1, 1),
            ),
            3e-3,
        ),
    ]:
        net = train_classifier(
            net, xtr, torch.tensor(ytr), torch.tensor(mtr), args.epochs, lr, args.seed
        )
        with torch.no_grad():
            s = net(xte)[:, 0].numpy()
        print(f"supervised {name}: test AUC {auc(s[mte], positive):.3f}")
    if args.collisions:
        trajectories = collision_trajectories(zte)
        hidden = zte["hidden_cost"]
        worst = np.nanmax(np.where(np.isfinite(hidden), hidden, np.nan))
        maps = [
            ("the drivers' hidden cost", np.where(np.isfinite(hidden), hidden, worst)),
            ("the CNN's 1 + 99·p", 1 + 99 / (1 + np.exp(-s))),
        ]
        if args.cost:
            c = np.load(args.cost)
            maps.append(("the --cost map", c[:, 0] if c.ndim == 4 else c))
        for name, cost in maps:
            fnr, n = fnr_at_fpr0(cost, trajectories)
            print(f"FNR at FPR 0 over {n} collision trajectories, {name}: {fnr:.3f}")
        # Where the CNN's map hesitates: the obstacle cells the collision trajectories
        # enter, and the cells of the demonstration that sets the threshold.
        p = 1 / (1 + np.exp(-s))
        blocked = (zte["traversable"] == 0) & np.isfinite(hidden)
        entered = [
            p[i][q[:, 0], q[:, 1]][blocked[i][q[:, 0], q[:, 1]]]
            for i, (_, hits) in enumerate(trajectories)
            for q in hits
        ]
        demo = [p[i][c[:, 0], c[:, 1]] for i, (c, _) in enumerate(trajectories)]
        top = int(np.argmax([d.mean() for d in demo]))
        if entered:
            print(
                "the CNN's p on the non-traversable cells the collision trajectories enter: "
                f"median {np.median(np.concatenate(entered)):.2f}; on the highest-scoring "
                f"demonstration ({top}): mean {demo[top].mean():.3f}, "
                f"highest {demo[top].max():.2f}"
            )
    if args.cost:
        cost = np.load(args.cost)
        cost = cost[:, 0] if cost.ndim == 4 else cost
        print(f"cost map: AUC {auc(cost[mte], positive):.3f}")
        cells, offsets = zte["cells"], zte["cell_offsets"]
        distance = np.empty(cost.shape)
        for i in range(len(cost)):
            off_path = np.ones(cost.shape[1:], bool)
            c = cells[offsets[i] : offsets[i + 1]]
            off_path[c[:, 0], c[:, 1]] = False
            distance[i] = distance_transform_edt(off_path)
        for lo, hi in [(0, 4), (4, 8), (8, 16), (16, 32), (32, np.inf)]:
            m = mte & (distance >= lo) & (distance < hi)
            p = yte[m].astype(bool)
            if p.any() and not p.all():
                print(
                    f"  cells {lo}-{hi} from the demonstration: cost AUC {auc(cost[m], p):.3f}, "
                    f"mean height AUC {auc(fte[:, 0][m], p):.3f} ({m.sum()} cells)"
                )


if __name__ == "__main__":
    main()
