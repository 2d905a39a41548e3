#!/usr/bin/env python3
"""Do the demonstrations say that obstacles cost more than grass? The oracle (the drivers'
own hidden cost at its affine fit) against the same map with its non-traversable cells
re-priced, each scored by held-out NLL and by the obstacle AUC `medirl evaluate` reports.

usage: oracle_ablation.py TEST.npz --fit A,B [--refit] [--caps P,...] [--far R,...]

TEST.npz is `medirl dataset export D --npz`'s test.npz of a simulated dataset (it needs
`hidden_cost` and `traversable`); A and B are the oracle's fit `A + B·(H − min H)` from
`medirl evaluate`'s summary.json (`oracle.a`, `oracle.s`) or the report's table.
`H − min H` is taken per sample as `medirl_core::evaluation::relative_hidden_cost` does
(cells outside the world at the sample's highest). The variants:

- oracle: `H` itself;
- obstacles at the dearest traversable cell: every non-traversable cell priced as the
  sample's most expensive traversable one (order kept, the extra price removed);
- obstacles at the median traversable cell: as a typical traversable cell (obstacle AUC
  about one half);
- obstacles at the cheapest cell: as the cheapest path cell (obstacle AUC near zero);
- traversable cells at their mean: obstacles kept, every traversable cell priced alike
  (what the ordering among traversable cells, path against grass, is worth);
- with `--caps P,...`, obstacles capped at P: every non-traversable cell priced at most P
  in the fitted map's units (A + B·(H − min H); the drivers' obstacles are at about
  A + 100·B), everything else the oracle's. The NLL tells how high the demonstrations
  price obstacles at all: from the price on at which it stops changing, a dearer obstacle
  explains them no better;
- with `--far R,...`, obstacles beyond R cells: the non-traversable cells more than R
  cells from every cell of the sample's demonstration priced like its median traversable
  cell (what the demonstrations say about obstacles away from their path).

Each line gives the variant's obstacle AUC, NLL and FNR at FPR 0 on the evaluation's
collision trajectories (`collisions.py`; the ordering of mean path costs, and so the FNR,
does not depend on A and B), and how many demonstrations it explains more than 0.1 nats
worse than the oracle does, with the largest such loss: which few demonstrations a
figure rests on.

If a variant that prices obstacles no higher than grass scores an NLL within a fraction
of a nat of the oracle, the demonstrations hold almost no information about obstacles
beyond "not on the path", and no IRL objective on them can be expected to rank obstacles
above grass. With `--refit` each variant's scale B is searched again (golden section over
ln B, A fixed) so that no variant is judged at a scale fitted to another. (A capped variant's
cap is set at the given B, so refitted it moves with its B.) The MDP and the
NLL are region_nll.py's (docs/mdp.md, γ 0.99, K 150, float64 PyTorch). Needs torch,
numpy and scipy. Used by docs/evaluation.md.
"""
import argparse
import math
import os
import sys

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from feature_bound import auc  # noqa: E402
from region_nll import mean_nll, nll_per_demonstration  # noqa: E402
from collisions import collision_trajectories, fnr_at_fpr0  # noqa: E402


def relative(hidden):
    out = np.empty_like(hidden, dtype=np.float64)
    for i, h in enumerate(hidden):
        finite = np.isfinite(h)
        low, high = h[finite].min(), h[finite].max()
        out[i] = np.where(finite, h - low, high - low)
    return out


def variants(rel, traversable, finite, paths, fit, caps=(), far=()):
    obstacle = (traversable == 0) & finite
    free = (traversable == 1) & finite
    out = {"oracle": rel}
    for name, pick in [
        ("obstacles at the dearest traversable cell", np.max),
        ("obstacles at the median traversable cell", np.median),
        ("obstacles at the cheapest cell", np.min),
    ]:
        v = rel.copy()
        for i in range(len(v)):
            if free[i].any():
                v[i][obstacle[i]] = pick(rel[i][free[i]])
        out[name] = v
    v = rel.copy()
    for i in range(len(v)):
        if free[i].any():
            v[i][free[i]] = rel[i][free[i]].mean()
    out["traversable cells at their mean"] = v
    a, b = fit
    for price in caps:
        capped = np.minimum(rel, (price - a) / b)
        out[f"obstacles capped at {price:g}"] = np.where(obstacle, capped, rel)
    if far:
        distance = np.empty(rel.shape)
        for i, path in enumerate(paths):
            off_path = np.ones(rel.shape[1:], bool)
            off_path[path[:, 0], path[:, 1]] = False
            distance[i] = distance_transform_edt(off_path)
    for radius in far:
        v = rel.copy()
        for i in range(len(v)):
            if free[i].any():
                v[i][obstacle[i] & (distance[i] > radius)] = np.median(rel[i][free[i]])
        out[f"obstacles beyond {radius:g} cells at the median traversable cell"] = v
    return out


def golden(f, lo, hi, evaluations):
    """Minimum of f over [lo, hi] by golden-section search; returns (x, f(x))."""
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(evaluations - 2):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return (c, fc) if fc < fd else (d, fd)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("test")
    ap.add_argument("--fit", required=True, help="A,B of the oracle's fit A + B·(H − min H)")
    ap.add_argument("--refit", action="store_true")
    ap.add_argument("--caps", default="", help="prices P,... for 'obstacles capped at P'")
    ap.add_argument("--far", default="", help="radii R,... (cells) for 'obstacles beyond R cells'")
    args = ap.parse_args()
    torch.set_num_threads(2)
    try:
        z = np.load(args.test)
        hidden, traversable = z["hidden_cost"].astype(np.float64), z["traversable"]
        goals, cells, offsets, features = z["goals"], z["cells"], z["cell_offsets"], z["features"]
        a, b = (float(x) for x in args.fit.split(","))
        caps = [float(x) for x in args.caps.split(",") if x]
        far = [float(x) for x in args.far.split(",") if x]
        if b <= 0 or any(p <= a for p in caps) or any(r < 0 for r in far):
            raise ValueError(
                f"need B > 0, every cap above A ({a}) and radii >= 0: "
                f"--fit {args.fit} --caps {args.caps} --far {args.far}"
            )
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"oracle_ablation.py: {e}")
    n = len(goals)
    paths = [cells[offsets[i] : offsets[i + 1]] for i in range(n)]
    finite = np.isfinite(hidden)
    rel = relative(hidden)
    scored = (features[:, 2] > 0) & finite & (traversable != 255)
    positive = traversable[scored] == 0
    trajectories = collision_trajectories(z)
    print(f"{n} demonstrations; oracle fit {a} + {b}·(H − min H)")
    oracle_per = None
    for name, v in variants(rel, traversable, finite, paths, (a, b), caps, far).items():
        area = auc(v[scored], positive)
        per = nll_per_demonstration(a + b * v, goals, paths)
        nll = per.mean()
        fnr, count = fnr_at_fpr0(a + b * v, trajectories)
        line = f"{name}: obstacle AUC {area:.3f}, NLL {nll:.4f} at B {b}"
        line += f", FNR at FPR 0 {fnr:.3f} of {count}"
        if oracle_per is None:
            oracle_per = per
        else:
            loss = per - oracle_per
            line += f"; {(loss > 0.1).sum()} demonstrations lose > 0.1 nats"
            if loss.max() > 0:
                line += f", one at most {loss.max():.2f}"
        if args.refit:
            lb, best = golden(lambda x: mean_nll(a + math.exp(x) * v, goals, paths), math.log(b) - 2.0, math.log(b) + 2.0, 12)
            line += f", {best:.3f} at B {math.exp(lb):.3f} refitted"
        print(line, flush=True)


if __name__ == "__main__":
    main()
