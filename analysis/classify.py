"""The paper's trajectory classification of a cost map, re-measured outside medirl: reads a
test split (`medirl dataset export --npz`) and cost maps (`medirl infer`'s cost.npy, one
[H][W] map per sample in the split's order) and prints, as JSON, what `medirl evaluate`
reports under `fnr`, `fnr_at_fpr5`, `trajectory_auc` and `collision_miss_rate`.

    python3 analysis/classify.py D/test.npz COST/cost.npy [--cheapest 10 [--fit A,S]]

With `--cheapest N` it also prints, for the N cheapest collision trajectories (those that
decide the FNR at FPR 0), their sample, length and non-traversable cells, and the mean
cost of their other cells beside their demonstration's mean; `--fit A,S` prints the same
under the drivers' hidden cost at `A + S·(H − min H)` (`oracle.a`, `oracle.s` of
`medirl evaluate`'s summary.json).

The demonstrations are the positives: a path whose mean cost per cell is at or above the
threshold is refused; at FPR 0 the threshold is the cheapest collision trajectory's score
(`collisions.py`).
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from collisions import classification, collision_trajectories, scores  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("test", help="the split's .npz (medirl dataset export --npz)")
    ap.add_argument("cost", help="cost maps, [N][H][W] .npy (medirl infer)")
    ap.add_argument("--cheapest", type=int, default=0)
    ap.add_argument("--fit", help="the oracle's a,s")
    args = ap.parse_args()
    z = np.load(args.test)
    cost = np.load(args.cost)
    n = len(z["cell_offsets"]) - 1
    if cost.ndim != 3 or cost.shape[0] != n:
        sys.exit(f"{args.cost}: shape {cost.shape}, expected [{n}][H][W] for {args.test}")
    trajectories = collision_trajectories(z)
    print(json.dumps(classification(cost, trajectories)))
    if args.cheapest:
        cheapest(z, cost, trajectories, args.cheapest, args.fit)


def oracle_cost(z, a, s):
    """The hidden cost at the fit, cells outside the world at the dearest in-world cost."""
    hidden = np.where(np.isfinite(z["hidden_cost"]), z["hidden_cost"], np.nan)
    lowest = np.nanmin(hidden.reshape(len(hidden), -1), axis=1)
    fitted = a + s * (hidden - lowest[:, None, None])
    return np.where(np.isfinite(fitted), fitted, np.nanmax(fitted))


def cheapest(z, cost, trajectories, n, fit):
    demos, hits = scores(cost, trajectories)
    where = [(i, q) for i, (_, qs) in enumerate(trajectories) for q in qs]
    maps = [("learned", cost)]
    if fit:
        a, s = (float(v) for v in fit.split(","))
        maps.append(("oracle", oracle_cost(z, a, s)))
    print(f"demonstration means: lowest {demos.min():.2f}, median {np.median(demos):.2f}, "
          f"highest {demos.max():.2f}")
    for j in np.argsort(hits)[:n]:
        i, q = where[j]
        path = trajectories[i][0]
        blocked = z["traversable"][i][q[:, 0], q[:, 1]] == 0
        line = f"sample {i}: {len(q)} cells, {blocked.sum()} not traversable"
        for name, c in maps:
            off = c[i][q[:, 0], q[:, 1]][~blocked].mean()
            own = c[i][path[:, 0], path[:, 1]].mean()
            line += f"; {name}: other cells {off:.2f}, its demonstration {own:.2f}"
        print(line)


if __name__ == "__main__":
    main()
