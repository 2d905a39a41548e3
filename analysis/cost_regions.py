#!/usr/bin/env python3
"""Where a dataset's demonstrations run over cells no lidar saw, and what a cost map charges
for unseen cells and near the start.

usage: cost_regions.py TEST.npz [COST.npy] [--cell-size 0.25]

TEST.npz is `medirl dataset export --npz D`'s test.npz (features, cells, cell_offsets,
traversable, hidden_cost); COST.npy is `medirl infer --shard D/test.shard`'s cost.npy
([N][H][W]). Prints the share of demonstration cells with visibility 0 (channel 2, as `dataset
build` writes them) in each tenth of the
demonstrations (the first tenth leaves the start); with ground truth, how many in-world
cells are unseen and how many of those are not traversable; with COST.npy, the mean cost
on unseen in-world cells beside the mean on seen traversable and seen non-traversable
ones, and the mean cost on seen traversable cells by their distance from the sample's
start (a map that charges the ground near the start more than the ground further on has
learned where the demonstration starts, not what the ground is), the mean cost on seen
traversable cells by their distance from the nearest non-traversable cell, and the median
and highest of the demonstrations' mean cost per cell (the highest is the trajectory
classification's threshold at FPR 0), what lies on and beside the five highest (and the
range of the mean-height channel along them), and how
far above its demonstration each shifted collision trajectory (the evaluation's shifts,
without its straight line) scores. Needs numpy and, with COST.npy, scipy.
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from collisions import collision_trajectories, mean_cost  # noqa: E402


def main():
    args = sys.argv[1:]
    cell_m = 0.25
    if "--cell-size" in args:
        i = args.index("--cell-size")
        cell_m = float(args[i + 1])
        del args[i : i + 2]
    if len(args) not in (1, 2):
        sys.exit(__doc__)
    z = np.load(args[0])
    visibility = z["features"][:, 2]
    offsets, cells = z["cell_offsets"], z["cells"]
    tenths, unseen = np.zeros(10), np.zeros(10)
    for i in range(len(visibility)):
        path = cells[offsets[i] : offsets[i + 1]]
        seen = visibility[i][path[:, 0], path[:, 1]] > 0
        for j, s in enumerate(seen):
            k = min(9, 10 * j // len(path))
            tenths[k] += 1
            unseen[k] += not s
    share = " ".join(f"{u / max(t, 1):.3f}" for u, t in zip(unseen, tenths))
    print(f"demonstration cells unseen, by tenth of the path: {share}")
    print(f"demonstration cells unseen, all: {unseen.sum() / tenths.sum():.3f}")
    traversable, hidden = z["traversable"], z["hidden_cost"]
    known = (traversable < 2) & np.isfinite(hidden)
    if not known.any():
        return
    dark = known & (visibility <= 0)
    lit = known & (visibility > 0)
    print(
        f"in-world cells unseen: {dark.sum()} of {known.sum()}, "
        f"{(traversable[dark] == 0).mean():.3f} of them not traversable"
    )
    if len(args) == 2:
        cost = np.load(args[1])
        if cost.shape != traversable.shape:
            sys.exit(f"{args[1]}: shape {cost.shape}, the maps are {traversable.shape}")
        print(
            f"mean cost: unseen {cost[dark].mean():.3f}, seen traversable "
            f"{cost[lit & (traversable == 1)].mean():.3f}, seen not traversable "
            f"{cost[lit & (traversable == 0)].mean():.3f}"
        )
        rows, cols = np.indices(traversable.shape[1:])
        starts = z["starts"]
        distance = cell_m * np.hypot(
            rows[None] - starts[:, 0, None, None], cols[None] - starts[:, 1, None, None]
        )
        ground = lit & (traversable == 1)
        bands = [(0, 2), (2, 4), (4, 6), (6, 10), (10, np.inf)]
        line = ", ".join(
            ("≥ %g m" % lo if np.isinf(hi) else "%g–%g m" % (lo, hi))
            + f" {cost[ground & (distance >= lo) & (distance < hi)].mean():.2f}"
            for lo, hi in bands
        )
        print(f"mean cost on seen traversable cells by distance from the start: {line}")
        # Traversable ground beside obstacles: what a demonstration squeezing past one pays.
        from scipy.ndimage import distance_transform_edt

        to_obstacle = np.stack(
            [distance_transform_edt(t != 0) for t in traversable]
        )
        bands = [(0, 1.5), (1.5, 2.5), (2.5, 4.5), (4.5, 8.5), (8.5, np.inf)]
        line = ", ".join(
            ("≥ %g" % lo if np.isinf(hi) else "%g–%g" % (lo, hi))
            + f" {cost[ground & (to_obstacle >= lo) & (to_obstacle < hi)].mean():.2f}"
            for lo, hi in bands
        )
        print(
            "mean cost on seen traversable cells by distance (cells) from the nearest "
            f"non-traversable one: {line}"
        )
        # Each demonstration's mean cost per cell, as the trajectory classification scores
        # it: the highest sets the threshold at FPR 0.
        scores = np.array(
            [
                cost[i][cells[offsets[i] : offsets[i + 1], 0], cells[offsets[i] : offsets[i + 1], 1]].mean()
                for i in range(len(cost))
            ]
        )
        print(
            f"demonstrations' mean cost per cell: median {np.median(scores):.2f}, "
            f"highest {scores.max():.2f}"
        )
        # What sets the five highest: obstacles beside them, unseen cells on them, or the
        # level of their map's ground.
        for i in np.argsort(scores)[::-1][:5]:
            path = cells[offsets[i] : offsets[i + 1]]
            on = (path[:, 0], path[:, 1])
            dark_on = visibility[i][on] <= 0
            height_on = z["features"][i, 0][on]
            unseen_cost = ""
            if dark_on.any():
                unseen_cost = f" (cost {cost[i][on][dark_on].mean():.2f})"
            print(
                f"  demonstration {i}: {scores[i]:.2f} over {len(path)} cells, "
                f"{(to_obstacle[i][on] <= 3).sum()} within 3 cells of a non-traversable one, "
                f"{dark_on.sum()} unseen{unseen_cost}, mean height along it "
                f"{height_on.min():.2f} to {height_on.max():.2f} m; its map's seen "
                f"traversable cells {cost[i][ground[i]].mean():.2f}"
            )
        # The evaluation's shifted collision trajectories (without its straight line to
        # the goal): how far above its demonstration each one scores.
        blocked = known & (traversable == 0)
        entered, length, excess = [], [], []
        for i, (_, hits) in enumerate(collision_trajectories(z, straight_line=False)):
            for q in hits:
                entered.append(blocked[i][q[:, 0], q[:, 1]].sum())
                length.append(len(q))
                excess.append(mean_cost(cost, i, q) - scores[i])
        if entered:
            print(
                f"shifted collision trajectories: {len(entered)}, entering a median of "
                f"{np.median(entered):g} non-traversable cells of {np.median(length):g}; "
                f"mean cost per cell above their demonstration's: median {np.median(excess):.2f}"
            )


if __name__ == "__main__":
    main()
