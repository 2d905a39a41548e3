"""Regenerates datasets/example/: a 60×80 cost map of a walkway scene and a demonstration.

Run from the repository root: python3 datasets/example/make_example.py (needs numpy).
The files are committed, so nobody needs to run this to use them.
"""
import json
import numpy as np

H, W = 60, 80
rng = np.random.default_rng(2016)
# Costs above ln 8 ≈ 2.08 per move, so that (with eight moves) the soft-optimal walk heads
# for the goal instead of wandering.
cost = np.full((H, W), 6.0) + rng.uniform(0.0, 1.0, (H, W))  # grass: rough, avoided
rows, cols = np.mgrid[0:H, 0:W]
# A curved walkway from the left edge to the top right, cheap to drive on.
centre = 45 - 0.006 * (cols - 10) ** 2
path = np.abs(rows - centre) < 3.5
cost[path] = 2.5 + rng.uniform(0.0, 0.1, path.sum())
# Bollards across the walkway with a gap, and a building block.
for c in (30, 31):
    for r in range(H):
        if abs(r - centre[r, c]) < 3.5 and abs(r - centre[r, c]) > 1.0:
            cost[r, c] = 60.0
cost[5:20, 10:30] = 60.0
np.save("datasets/example/cost.npy", cost.astype(np.float32))

cells = []
for c in range(0, 71):
    r = int(round(centre[0, c]))
    if cells and abs(cells[-1][0] - r) > 1:
        step = 1 if r > cells[-1][0] else -1
        for rr in range(cells[-1][0] + step, r, step):
            cells.append([rr, cells[-1][1]])
    cells.append([r, c])
with open("datasets/example/demo.json", "w") as f:
    json.dump({"cells": cells}, f)
print("start", cells[0], "goal", cells[-1], "moves", len(cells) - 1)
