"""The trajectory classification of `medirl evaluate` in numpy, for the diagnostic scripts:
the collision trajectories (`metrics::collision_trajectories` with `COLLISION_SHIFTS`) and
the FNR at FPR 0 of a cost map on them. Reads `medirl dataset export --npz`'s arrays.
"""
import numpy as np

# metrics::COLLISION_SHIFTS: cells, along rows and along columns.
SHIFTS = (-8, -6, -4, -2, 2, 4, 6, 8)


def line(start, goal):
    """Cell::line_to: the cells from start to goal, rounding half away from zero as Rust's
    f64::round does."""
    (r0, c0), (r1, c1) = start, goal
    steps = max(abs(r1 - r0), abs(c1 - c0))
    frac = np.arange(steps + 1) / max(steps, 1)
    half_up = lambda x: np.sign(x) * np.floor(np.abs(x) + 0.5)
    rows = r0 + half_up((r1 - r0) * frac)
    cols = c0 + half_up((c1 - c0) * frac)
    return np.stack([rows, cols], 1).astype(np.int64)


def collision_trajectories(z, straight_line=True):
    """Per demonstration, `(its cells, the collision trajectories made from it)`: each
    shift that stays on the grid, and with `straight_line` the line from its start to its
    goal, kept where it enters a non-traversable in-world cell."""
    t, hidden = z["traversable"], z["hidden_cost"]
    cells, offsets = z["cells"].astype(np.int64), z["cell_offsets"]
    height, width = t.shape[1:]
    out = []
    for i in range(len(offsets) - 1):
        path = cells[offsets[i] : offsets[i + 1]]
        blocked = (t[i] == 0) & np.isfinite(hidden[i])
        candidates = []
        for d in SHIFTS:
            for shift in ((d, 0), (0, d)):
                moved = path + np.array(shift)
                if moved.min() >= 0 and (moved < (height, width)).all():
                    candidates.append(moved)
        if straight_line:
            candidates.append(line(path[0], path[-1]))
        out.append((path, [q for q in candidates if blocked[q[:, 0], q[:, 1]].any()]))
    return out


def mean_cost(cost, i, cells):
    """A trajectory's score: its mean cost per cell on map `i`."""
    return cost[i][cells[:, 0], cells[:, 1]].mean()


def scores(cost, trajectories):
    """The demonstrations' and the collision trajectories' mean costs per cell."""
    demos = np.array([mean_cost(cost, i, path) for i, (path, _) in enumerate(trajectories)])
    hits = np.array(
        [mean_cost(cost, i, q) for i, (_, qs) in enumerate(trajectories) for q in qs]
    )
    return demos, hits


def classification(cost, trajectories):
    """`metrics::TrajectoryFigures`, the paper's reading: the demonstrations are the
    positives, a path at or above the threshold is refused. `fnr`: the share of
    demonstrations at or above the cheapest collision trajectory (FPR 0; ties refused);
    `fnr_at_fpr5`: at the threshold up to 5 % of the collision trajectories pass;
    `trajectory_auc`: P(collision score > demonstration score), ties one half;
    `collision_miss_rate`: the share of collision trajectories at or below the dearest
    demonstration; `collisions`: how many there are."""
    demos, hits = scores(cost, trajectories)
    if len(demos) == 0 or len(hits) == 0:
        return None
    ordered = np.sort(hits)
    allowed = min(int(np.floor(0.05 * len(ordered))), len(ordered) - 1)
    greater = (hits[:, None] > demos[None, :]).sum()
    ties = (hits[:, None] == demos[None, :]).sum()
    return {
        "fnr": float(np.mean(demos >= ordered[0])),
        "fnr_at_fpr5": float(np.mean(demos >= ordered[allowed])),
        "trajectory_auc": float((greater + 0.5 * ties) / (len(hits) * len(demos))),
        "collision_miss_rate": float(np.mean(hits <= demos.max())),
        "collisions": len(hits),
    }


def fnr_at_fpr0(cost, trajectories):
    """The paper's FNR at FPR 0 (the share of demonstrations refused by the threshold no
    collision trajectory passes), and how many collision trajectories there are."""
    c = classification(cost, trajectories)
    return c["fnr"], c["collisions"]
