#!/usr/bin/env python3
"""Is the obstacle information in the features? Trains classifiers on the ground-truth
labels (non-traversable vs traversable seen in-world cells) of the training split and
scores them by AUC on the test split: what a map built from these channels could reach if
it were told the answer, against which an IRL-learned cost's obstacle AUC is read.
With a cost map it also gives that map's AUC by distance to the demonstration.

usage: feature_bound.py TRAIN.npz TEST.npz [--cost COST.npy] [--epochs 8] [--seed 0]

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

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.stats import rankdata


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
