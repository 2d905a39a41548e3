#![allow(clippy::needless_range_loop)] // index loops mirror the formulas over states

//! The reference MDP pinned against hand computation, brute-force path enumeration,
//! finite differences and structural properties. Each test names the rule of `MDP.md`
//! it pins; `docs/mdp.md` points back here.

use medirl_core::grid::{Cell, GridShape, Move, MOVE_COUNT, MOVE_LENGTHS};
use medirl_core::mdp::{self, DemonstrationScore};
use medirl_core::Demonstration;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const NEG_INF: f64 = f64::NEG_INFINITY;
const SQRT2: f64 = std::f64::consts::SQRT_2;

fn lse(xs: &[f64]) -> f64 {
    mdp::logsumexp(xs)
}

fn values(shape: GridShape, reward: &[f64], goal: Cell, gamma: f64, k: usize) -> Vec<f64> {
    let mut v = vec![0.0; shape.cells()];
    let mut scratch = vec![0.0; shape.cells()];
    mdp::soft_value_iteration(
        shape,
        reward,
        shape.state(goal),
        gamma,
        k,
        &mut v,
        &mut scratch,
    );
    v
}

fn policy(shape: GridShape, reward: &[f64], goal: Cell, gamma: f64, k: usize) -> Vec<f64> {
    let v = values(shape, reward, goal, gamma, k);
    let mut pi = vec![0.0; shape.cells() * MOVE_COUNT];
    mdp::policy(shape, reward, &v, shape.state(goal), gamma, &mut pi);
    pi
}

fn visitation(
    shape: GridShape,
    pi: &[f64],
    start: Cell,
    goal: Cell,
    gamma: f64,
    k: usize,
) -> (Vec<f64>, mdp::ForwardMass<f64>) {
    let mut ev = vec![0.0; shape.cells()];
    let mut scratch = vec![0.0; 2 * shape.cells()];
    let mass = mdp::expected_visitation(
        shape,
        pi,
        shape.state(start),
        shape.state(goal),
        gamma,
        k,
        &mut ev,
        &mut scratch,
    );
    (ev, mass)
}

fn score(
    shape: GridShape,
    reward: &[f64],
    demo: &Demonstration,
    gamma: f64,
    k: usize,
) -> DemonstrationScore {
    let v = values(shape, reward, demo.end(), gamma, k);
    mdp::demonstration_score(shape, reward, &v, shape.state(demo.end()), demo, gamma)
}

fn random_reward(shape: GridShape, seed: u64, low: f64, high: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..shape.cells())
        .map(|_| rng.random_range(low..high))
        .collect()
}

fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    let ok = (got == want) || (got - want).abs() <= tol * want.abs().max(1.0);
    assert!(ok, "{what}: got {got}, want {want} (tol {tol})");
}

/// Rule: V_0 = one-hot goal; Q = len·r + γ·V(T); moves off the grid do not exist;
/// V_{k+1} = logsumexp_a Q; the goal stays 0. On a 1×4 corridor only E and W exist.
#[test]
fn corridor_values_by_hand() {
    let shape = GridShape::new(1, 4);
    let r = [-1.0, -1.0, -1.0, -1.0];
    let goal = Cell::new(0, 3);
    let g = 0.5;
    // K = 1: only the cell next to the goal can reach it.
    let v1 = values(shape, &r, goal, g, 1);
    assert_eq!(v1, vec![NEG_INF, NEG_INF, -1.0, 0.0]);
    // K = 2: V(1) = −1 + γ·V_1(2); V(2) = logsumexp(−1 + γ·0, −1 + γ·V_1(1) = −∞).
    let v2 = values(shape, &r, goal, g, 2);
    assert_eq!(v2, vec![NEG_INF, -1.0 - g, -1.0, 0.0]);
    // K = 3.
    let v3 = values(shape, &r, goal, g, 3);
    let want = [
        -1.0 + g * (-1.0 - g),
        -1.0 - g, // E to V_2(2) = −1; W leads to V_2(0) = −∞
        lse(&[-1.0, -1.0 + g * (-1.0 - g)]),
        0.0,
    ];
    for (i, (a, b)) in v3.iter().zip(want).enumerate() {
        assert_close(*a, b, 1e-15, &format!("V_3({i})"));
    }
    // π from Q_3 = len·r + γ·V_3: at cell 2, E → goal and W → cell 1.
    let pi = policy(shape, &r, goal, g, 3);
    let q_e = -1.0;
    let q_w = -1.0 + g * v3[1];
    assert_close(
        pi[2 * 8 + Move::E.index()],
        (q_e - lse(&[q_e, q_w])).exp(),
        1e-15,
        "π(E|2)",
    );
    assert_close(
        pi[2 * 8 + Move::W.index()],
        (q_w - lse(&[q_e, q_w])).exp(),
        1e-15,
        "π(W|2)",
    );
    // Cell 0 has a single existing move, E.
    assert_eq!(pi[Move::E.index()], 1.0);
    assert_eq!(pi[..8].iter().sum::<f64>(), 1.0);
    // The goal has no policy.
    assert!(pi[3 * 8..].iter().all(|&p| p == 0.0));
}

/// Rule: the forward pass starts one-hot at s0, weights each state by Σ_a π·len and the
/// discount, and absorbs at the goal. Corridor with K = 3: from cell 0 every path is forced
/// east first.
#[test]
fn corridor_visitation_by_hand() {
    let shape = GridShape::new(1, 4);
    let r = [-1.0, -1.0, -1.0, -1.0];
    let (start, goal) = (Cell::new(0, 0), Cell::new(0, 3));
    let g = 0.5;
    let pi = policy(shape, &r, goal, g, 3);
    let p = |s: usize, m: Move| pi[s * 8 + m.index()];
    let (ev, _) = visitation(shape, &pi, start, goal, g, 3);
    // D_0 = [1,0,0,0]; D_1 = [0, γ, 0, 0]; D_2 = [γ²π(W|1), 0, γ²π(E|1), 0].
    let d2_0 = g * g * p(1, Move::W);
    let d2_2 = g * g * p(1, Move::E);
    assert_close(ev[0], 1.0 + d2_0, 1e-15, "E[μ](0)");
    assert_close(ev[1], g, 1e-15, "E[μ](1)");
    assert_close(ev[2], d2_2, 1e-15, "E[μ](2)");
    assert_eq!(ev[3], 0.0);
}

/// Rule: diagonal moves have length √2; on a 2×2 grid every cell neighbours every other.
#[test]
fn two_by_two_by_hand() {
    let shape = GridShape::new(2, 2);
    let c = -0.7;
    let r = [c; 4];
    let (start, goal) = (Cell::new(0, 0), Cell::new(1, 1));
    let g = 0.9;
    let v1 = values(shape, &r, goal, g, 1);
    assert_eq!(v1, vec![SQRT2 * c, c, c, 0.0]);
    let v2 = values(shape, &r, goal, g, 2);
    let v2_00 = lse(&[SQRT2 * c, c + g * c, c + g * c]);
    let v2_01 = lse(&[c, c + g * SQRT2 * c, SQRT2 * c + g * c]); // S, W, SW
    assert_close(v2[0], v2_00, 1e-15, "V_2(0,0)");
    assert_close(v2[1], v2_01, 1e-15, "V_2(0,1)");
    assert_close(v2[2], v2_01, 1e-15, "V_2(1,0) by symmetry");
    let pi = policy(shape, &r, goal, g, 2);
    let q00 = [c + g * v2[1], SQRT2 * c, c + g * v2[2]]; // E, SE, S
    let z = lse(&q00);
    assert_close(pi[Move::E.index()], (q00[0] - z).exp(), 1e-15, "π(E|0,0)");
    assert_close(pi[Move::SE.index()], (q00[1] - z).exp(), 1e-15, "π(SE|0,0)");
    assert_close(pi[Move::S.index()], (q00[2] - z).exp(), 1e-15, "π(S|0,0)");
    let (ev, _) = visitation(shape, &pi, start, goal, g, 2);
    let len_pi = |s: usize| -> f64 { (0..8).map(|a| pi[s * 8 + a] * MOVE_LENGTHS[a]).sum() };
    assert_close(ev[0], len_pi(0), 1e-15, "E[μ](0,0)");
    assert_close(
        ev[1],
        g * pi[Move::E.index()] * len_pi(1),
        1e-15,
        "E[μ](0,1)",
    );
    assert_close(
        ev[2],
        g * pi[Move::S.index()] * len_pi(2),
        1e-15,
        "E[μ](1,0)",
    );
    assert_eq!(ev[3], 0.0);
}

/// Every path of at most `k` moves from `s` that first enters `goal` at its end, with its
/// summed (γ = 1) reward.
fn enumerate_paths(
    shape: GridShape,
    reward: &[f64],
    cell: Cell,
    goal: Cell,
    k: usize,
    acc: f64,
    out: &mut Vec<f64>,
) {
    if cell == goal {
        out.push(acc);
        return;
    }
    if k == 0 {
        return;
    }
    for m in Move::ALL {
        if let Some(next) = shape.step(cell, m) {
            let earned = m.length() * reward[shape.state(cell)];
            enumerate_paths(shape, reward, next, goal, k - 1, acc + earned, out);
        }
    }
}

/// Rule: at γ = 1, V_K(s) is the log-partition function over all paths of at most K moves
/// from s that end on entering the goal (goal absorbing); unreachable states stay −∞.
#[test]
fn values_match_brute_force_path_enumeration() {
    let shape = GridShape::new(2, 3);
    let reward = random_reward(shape, 7, -1.5, -0.1);
    let goal = Cell::new(1, 2);
    for k in [1, 2, 3, 5] {
        let v = values(shape, &reward, goal, 1.0, k);
        for s in 0..shape.cells() {
            let cell = shape.cell(s);
            let mut sums = Vec::new();
            enumerate_paths(shape, &reward, cell, goal, k, 0.0, &mut sums);
            let want = if cell == goal { 0.0 } else { lse(&sums) };
            if want == NEG_INF {
                assert_eq!(v[s], NEG_INF, "K={k} cell {cell} should be unreachable");
            } else {
                assert_close(v[s], want, 1e-12, &format!("K={k} V{cell}"));
            }
        }
    }
}

/// Brute-force forward pass: every move sequence of at most `k` steps under π, stopping on
/// the goal, adding γ^t·len(a)·P(prefix) to the state the move leaves.
#[allow(clippy::too_many_arguments)]
fn enumerate_visitation(
    shape: GridShape,
    pi: &[f64],
    cell: Cell,
    goal: Cell,
    gamma: f64,
    k: usize,
    weight: f64,
    out: &mut [f64],
) {
    if cell == goal || k == 0 || weight == 0.0 {
        return;
    }
    let s = shape.state(cell);
    for m in Move::ALL {
        let p = pi[s * 8 + m.index()];
        if p == 0.0 {
            continue;
        }
        out[s] += weight * p * m.length();
        let next = shape
            .step(cell, m)
            .expect("π is zero on moves off the grid");
        enumerate_visitation(shape, pi, next, goal, gamma, k - 1, weight * p * gamma, out);
    }
}

/// Rule: E[μ] is the length-weighted, discounted expected visitation of the states reward
/// is collected in, over K steps of the stationary π.
#[test]
fn visitation_matches_brute_force_enumeration() {
    let shape = GridShape::new(3, 2);
    let reward = random_reward(shape, 11, -2.0, -0.2);
    let (start, goal) = (Cell::new(0, 0), Cell::new(2, 1));
    for (gamma, k) in [(1.0, 4), (0.8, 5), (0.95, 3)] {
        let pi = policy(shape, &reward, goal, gamma, k);
        let (ev, _) = visitation(shape, &pi, start, goal, gamma, k);
        let mut want = vec![0.0; shape.cells()];
        enumerate_visitation(shape, &pi, start, goal, gamma, k, 1.0, &mut want);
        for s in 0..shape.cells() {
            assert_close(ev[s], want[s], 1e-12, &format!("γ={gamma} K={k} E[μ]({s})"));
        }
    }
}

fn snake_demo(shape: GridShape) -> Demonstration {
    // A path with straight, diagonal and backtracking-free turns across a non-square grid.
    let cells = vec![
        Cell::new(1, 1),
        Cell::new(1, 2),
        Cell::new(2, 3),
        Cell::new(3, 3),
        Cell::new(4, 4),
        Cell::new(4, 5),
        Cell::new(3, 6),
        Cell::new(2, 7),
        Cell::new(3, 8),
    ];
    Demonstration::from_cells(shape, cells).unwrap()
}

/// Rule (`MDP.md`, Loss and gradient): at convergence ∂L/∂r = μ_D − E[μ] for the discounted
/// log-likelihood. Central differences in f64 on a 7×11 grid; K = 400 makes γ^K ≤ 5e-6
/// (γ = 0.97) so the finite horizon does not bias the identity beyond the tolerance.
#[test]
fn maxent_gradient_matches_finite_differences() {
    let shape = GridShape::new(7, 11);
    let demo = snake_demo(shape);
    for (gamma, seed) in [(0.9, 3), (0.97, 5)] {
        let k = 400;
        let reward = random_reward(shape, seed, -2.0, -0.3);
        let pi = policy(shape, &reward, demo.end(), gamma, k);
        let (ev, _) = visitation(shape, &pi, demo.start(), demo.end(), gamma, k);
        let mut mu_d = vec![0.0; shape.cells()];
        mdp::demonstration_visitation(shape, &demo, gamma, &mut mu_d);
        // Demonstration cells, their neighbours, far cells, a border cell and the goal.
        let probes = [
            (1, 1),
            (1, 2),
            (2, 3),
            (4, 4),
            (3, 6),
            (0, 0),
            (6, 10),
            (5, 2),
            (3, 8),
            (0, 9),
        ];
        let h = 1e-5;
        for (row, col) in probes {
            let s = shape.state(Cell::new(row, col));
            let mut plus = reward.clone();
            plus[s] += h;
            let mut minus = reward.clone();
            minus[s] -= h;
            let fd = (score(shape, &plus, &demo, gamma, k).log_likelihood
                - score(shape, &minus, &demo, gamma, k).log_likelihood)
                / (2.0 * h);
            let analytic = mu_d[s] - ev[s];
            let err = (fd - analytic).abs() / analytic.abs().max(1e-2);
            assert!(
                err < 1e-3,
                "γ={gamma} cell ({row},{col}): finite difference {fd:.8}, μ_D − E[μ] = {analytic:.8}, relative error {err:.2e}"
            );
        }
    }
}

/// Rule: NLL is the undiscounted −Σ log π; L is the discounted Σ γ^i log π.
#[test]
fn nll_and_log_likelihood_by_definition() {
    let shape = GridShape::new(7, 11);
    let demo = snake_demo(shape);
    let reward = random_reward(shape, 9, -1.0, -0.1);
    let gamma = 0.9;
    let pi = policy(shape, &reward, demo.end(), gamma, 50);
    let v = values(shape, &reward, demo.end(), gamma, 50);
    let s = mdp::demonstration_score(shape, &reward, &v, shape.state(demo.end()), &demo, gamma);
    let logs: Vec<f64> = demo
        .cells()
        .iter()
        .zip(demo.moves())
        .map(|(c, m)| pi[shape.state(*c) * 8 + m.index()].ln())
        .collect();
    let nll: f64 = -logs.iter().sum::<f64>();
    let ll: f64 = logs
        .iter()
        .enumerate()
        .map(|(i, l)| gamma.powi(i as i32) * l)
        .sum();
    assert_close(s.nll, nll, 1e-14, "NLL");
    assert_close(s.log_likelihood, ll, 1e-14, "L");
    assert!(s.nll > 0.0 && s.log_likelihood < 0.0);
}

/// Rule: μ_D(s) = Σ_i γ^i·len(a_i)·[s_i = s], including repeated visits.
#[test]
fn demonstration_visitation_by_hand() {
    let shape = GridShape::new(2, 3);
    let cells = vec![
        Cell::new(0, 0),
        Cell::new(1, 1),
        Cell::new(0, 1),
        Cell::new(1, 1),
        Cell::new(1, 2),
    ];
    let demo = Demonstration::from_cells(shape, cells).unwrap();
    let g = 0.5;
    let mut mu = vec![0.0; 6];
    mdp::demonstration_visitation(shape, &demo, g, &mut mu);
    // moves: SE (√2) from (0,0); N (1) from (1,1); S (1) from (0,1); E (1) from (1,1).
    assert_eq!(mu[0], SQRT2);
    assert_eq!(mu[4], g + g * g * g);
    assert_eq!(mu[1], g * g);
    assert_eq!(mu[5], 0.0);
}

fn mirror_lr(shape: GridShape, map: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; map.len()];
    for r in 0..shape.height {
        for c in 0..shape.width {
            out[r * shape.width + (shape.width - 1 - c)] = map[r * shape.width + c];
        }
    }
    out
}

/// Rule: the moves are the eight compass moves and nothing in the MDP prefers a side, so a
/// left-right mirrored map gives mirrored values, policies (E↔W, NE↔NW, SE↔SW) and E[μ].
#[test]
fn mirrored_reward_gives_mirrored_outputs() {
    let shape = GridShape::new(9, 13);
    let reward = random_reward(shape, 21, -1.5, -0.05);
    let (start, goal) = (Cell::new(7, 2), Cell::new(1, 9));
    let mirror = |c: Cell| Cell::new(c.row, shape.width - 1 - c.col);
    let (gamma, k) = (0.95, 40);
    let v = values(shape, &reward, goal, gamma, k);
    let pi = policy(shape, &reward, goal, gamma, k);
    let (ev, _) = visitation(shape, &pi, start, goal, gamma, k);
    let mreward = mirror_lr(shape, &reward);
    let mv = values(shape, &mreward, mirror(goal), gamma, k);
    let mpi = policy(shape, &mreward, mirror(goal), gamma, k);
    let (mev, _) = visitation(shape, &mpi, mirror(start), mirror(goal), gamma, k);
    let swap = [0, 7, 6, 5, 4, 3, 2, 1]; // N NE E SE S SW W NW → N NW W SW S SE E NE
    for s in 0..shape.cells() {
        let ms = shape.state(mirror(shape.cell(s)));
        assert_close(mv[ms], v[s], 1e-12, "mirrored V");
        assert_close(mev[ms], ev[s], 1e-10, "mirrored E[μ]");
        for a in 0..8 {
            assert_close(mpi[ms * 8 + swap[a]], pi[s * 8 + a], 1e-12, "mirrored π");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Rules: π rows sum to 1 (except the goal, all zero), π ≥ 0 and zero off the grid;
    /// nothing is NaN even with unreachable regions (K shorter than the grid) and extreme
    /// costs; at γ = 1 the forward pass conserves mass (absorbed + still travelling = 1).
    #[test]
    fn policy_and_forward_pass_properties(
        height in 1usize..9,
        width in 2usize..11,
        seed in 0u64..1000,
        k in 1usize..12,
        scale in prop::sample::select(vec![1e-3, 1.0, 30.0, 1e4]),
    ) {
        let shape = GridShape::new(height, width);
        let reward: Vec<f64> = random_reward(shape, seed, -1.0, 0.2).iter().map(|r| r * scale).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let start = shape.cell(rng.random_range(0..shape.cells()));
        let mut goal = shape.cell(rng.random_range(0..shape.cells()));
        if goal == start {
            goal = shape.cell((shape.state(start) + 1) % shape.cells());
        }
        for gamma in [1.0, 0.9] {
            let v = values(shape, &reward, goal, gamma, k);
            prop_assert!(v.iter().all(|x| !x.is_nan()));
            let pi = policy(shape, &reward, goal, gamma, k);
            let largest = v.iter().filter(|x| x.is_finite()).fold(0.0f64, |m, x| m.max(x.abs()));
            for s in 0..shape.cells() {
                let row = &pi[s * 8..(s + 1) * 8];
                prop_assert!(row.iter().all(|&p| p.is_finite() && p >= 0.0));
                let sum: f64 = row.iter().sum();
                if s == shape.state(goal) {
                    prop_assert_eq!(sum, 0.0);
                } else {
                    // exp(Q − logsumexp Q) carries the rounding of that difference, about
                    // 4ε·|V| (ε = 2.2e-16), into each of the 8 terms, where |V| is the size
                    // of the neighbours' values (also for states whose own V_K is −∞ but
                    // whose neighbours are reachable). With |V| up to ~1e5 (costs of 1e4 a
                    // cell), 1e-13·(1 + max |V|) bounds the row sum's error with a margin.
                    let tolerance = 1e-13 * (1.0 + largest);
                    prop_assert!(
                        (sum - 1.0).abs() < tolerance,
                        "π row {} sums to {} (max |V| = {})", s, sum, largest
                    );
                }
                for m in Move::ALL {
                    if shape.step(shape.cell(s), m).is_none() {
                        prop_assert_eq!(row[m.index()], 0.0);
                    }
                }
            }
            let (ev, mass) = visitation(shape, &pi, start, goal, gamma, k);
            prop_assert!(ev.iter().all(|x| x.is_finite() && *x >= 0.0));
            if gamma == 1.0 {
                // Each step moves the mass through rows of π that sum to 1 within the
                // tolerance above, so K steps conserve it within K times that.
                let tolerance = 1e-13 * (1.0 + largest) * k as f64;
                let total = mass.absorbed + mass.remaining;
                prop_assert!((total - 1.0).abs() < tolerance, "mass {} (tolerance {:e})", total, tolerance);
            }
        }
    }
}

/// Sampled paths follow π: they start at s0, take only 8-adjacent steps, and end at the
/// goal or after K moves; a seed fixes them.
#[test]
fn sampled_paths_are_valid_and_seeded() {
    let shape = GridShape::new(6, 9);
    // Costs above ln 8 per move make the soft-optimal walk head for the goal rather than
    // wander (with 8 moves, lower costs let path entropy outweigh path cost).
    let reward = random_reward(shape, 2, -4.0, -2.5);
    let (start, goal) = (Cell::new(5, 0), Cell::new(0, 8));
    let pi = policy(shape, &reward, goal, 0.99, 60);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut reached = 0;
    for _ in 0..50 {
        let path = mdp::sample_path(shape, &pi, start, goal, 60, &mut rng);
        assert_eq!(path[0], start);
        assert!(path.len() <= 61);
        for w in path.windows(2) {
            assert!(Move::between(w[0], w[1]).is_some());
        }
        reached += usize::from(*path.last().unwrap() == goal);
    }
    assert!(
        reached > 40,
        "only {reached}/50 sampled paths reached the goal"
    );
    let a = mdp::sample_path(
        shape,
        &pi,
        start,
        goal,
        60,
        &mut ChaCha8Rng::seed_from_u64(9),
    );
    let b = mdp::sample_path(
        shape,
        &pi,
        start,
        goal,
        60,
        &mut ChaCha8Rng::seed_from_u64(9),
    );
    assert_eq!(a, b);
}
