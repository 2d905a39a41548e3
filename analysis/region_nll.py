#!/usr/bin/env python3
"""Where a cost map's NLL comes from: the held-out NLL with the cost around one point of
every demonstration (its start, the middle of its path, its goal) made uninformative.

usage: region_nll.py COST.npy TEST.npz [--radius 2,4,8] [--constant C]

COST.npy is `medirl infer --shard D/test.shard`'s cost.npy ([N][H][W]); TEST.npz is
`medirl dataset export D --npz`'s test.npz (starts, goals, cells, cell_offsets). The MDP is
docs/mdp.md's (γ 0.99, K 150) in float64 PyTorch, the NLL the undiscounted
−Σ log π(a_i|s_i) averaged over the demonstrations, so the first line printed is the
NLL `medirl evaluate` reports for the same map. Each further line replaces the cost in the
(2r+1)² box around the point with the sample's median cost more than 16 cells from the
start, and prints the NLL that leaves. With `--constant C` (the split's best constant cost,
from `medirl evaluate`'s summary.json), it also prints the NLL of the map that is C
everywhere but keeps the learned cost in the box around the start: what the start's
neighbourhood alone explains. Needs torch and numpy.
"""
import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts", "bench"))
from pytorch_peer_bench import MOVES, soft_q  # noqa: E402


def log_policy(reward, goal, k, gamma):
    return torch.log_softmax(soft_q(reward, goal, gamma, k)[0], dim=1)


def nll_per_demonstration(cost, goals, paths, k=150, gamma=0.99, chunk=16):
    """Each demonstration's NLL under its map of `cost`."""
    out = []
    for s in range(0, len(cost), chunk):
        with torch.no_grad():
            lp = log_policy(-torch.from_numpy(cost[s : s + chunk]), torch.from_numpy(goals[s : s + chunk]).long(), k, gamma)
        for j, path in enumerate(paths[s : s + chunk]):
            nll = 0.0
            for (r0, c0), (r1, c1) in zip(path[:-1], path[1:]):
                nll -= lp[j, MOVES.index((int(r1 - r0), int(c1 - c0))), r0, c0].item()
            out.append(nll)
    return np.array(out)


def mean_nll(cost, goals, paths, k=150, gamma=0.99, chunk=16):
    return nll_per_demonstration(cost, goals, paths, k, gamma, chunk).mean()


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cost")
    p.add_argument("test")
    p.add_argument("--radius", default="2,4,8")
    p.add_argument("--constant", type=float)
    p.add_argument("--only-constant", action="store_true", help="print only the --constant lines")
    args = p.parse_args()
    torch.set_num_threads(2)
    try:
        cost = np.load(args.cost).astype(np.float64)
        z = np.load(args.test)
        starts, goals, cells, offsets = z["starts"], z["goals"], z["cells"], z["cell_offsets"]
        radii = [int(r) for r in args.radius.split(",")]
    except (OSError, KeyError, ValueError) as e:
        sys.exit(f"region_nll.py: {e}")
    if cost.ndim != 3 or cost.shape[0] != len(starts):
        sys.exit(f"region_nll.py: {args.cost} holds {cost.shape}, {args.test} {len(starts)} samples")
    n, h, w = cost.shape
    paths = [cells[offsets[i] : offsets[i + 1]] for i in range(n)]
    rows, cols = np.mgrid[0:h, 0:w]

    def box(point, r):
        return np.maximum(abs(rows - point[0]), abs(cols - point[1])) <= r

    print(f"learned cost: NLL {mean_nll(cost, goals, paths):.3f} over {n} demonstrations")
    points = {} if args.only_constant else {
        "start": lambda i: starts[i],
        "middle of the path": lambda i: paths[i][len(paths[i]) // 2],
        "goal": lambda i: goals[i],
    }
    for name, point in points.items():
        for r in radii:
            flat = cost.copy()
            for i in range(n):
                far = ~box(starts[i], 16)
                flat[i][box(point(i), r)] = np.median(cost[i][far])
            print(f"cost within {r} cells of the {name} flattened: NLL {mean_nll(flat, goals, paths):.3f}")
    if args.constant is not None:
        flat = np.full_like(cost, args.constant)
        print(f"constant {args.constant}: NLL {mean_nll(flat, goals, paths):.3f}")
        for r in radii:
            kept = np.full_like(cost, args.constant)
            for i in range(n):
                m = box(starts[i], r)
                kept[i][m] = cost[i][m]
            print(f"constant {args.constant} but the learned cost within {r} cells of the start: NLL {mean_nll(kept, goals, paths):.3f}")


if __name__ == "__main__":
    main()
