//! Every MDP operation on every backend against the f64 reference, on non-square grids,
//! batches with different goals and discounts, unreachable regions, γ = 1 with high costs
//! and γ < 1 with low costs. The tests are written once and instantiated per backend.
//!
//! Tolerances (float32 against float64):
//! - values: relative 1e-4 of max(1, |V|). Each sweep rounds at ~1 ulp (6e-8) of |V| and
//!   K ≤ 150 sweeps can accumulate that to ~1e-5; 1e-4 leaves a 10× margin.
//! - policy: absolute 1e-4. π = exp(Q − V) inherits V's absolute error, ≤ 1e-5·|V| ≈ 1e-5
//!   for the |V| ≲ 100 used here.
//! - E[μ], μ_D − E[μ]: absolute 1e-4·(1 + max E[μ]): K steps each add one rounding of the
//!   running occupancy.
//! - log-likelihood and NLL: relative 1e-4 (sums of ≤ 40 log-probabilities Q − V, each with
//!   V's relative error).
//! - Reachability (values at −∞ / ≤ −1e30) must agree exactly.

mod common;

use common::{gpu, max_scaled_error, random_reward, random_spec, reference};
use medirl_core::backend::is_unreachable;
use medirl_core::simd::CpuPath;
use medirl_core::{solve, Backend, CpuBackend, FastCpuBackend, GridShape, ProblemSpec};

struct Case {
    name: &'static str,
    spec: ProblemSpec,
    reward: Vec<f32>,
}

fn cases(with_demos: bool) -> Vec<Case> {
    let odd = GridShape::new(23, 41);
    let wide = GridShape::new(9, 30);
    vec![
        Case {
            name: "low costs, γ < 1, three goals",
            spec: random_spec(3, odd, 60, &[0.9, 0.97, 0.99], with_demos, 1),
            reward: random_reward(3, odd, (0.01, 0.3), 11),
        },
        Case {
            name: "high costs, γ = 1",
            spec: random_spec(2, wide, 80, &[1.0], with_demos, 2),
            reward: random_reward(2, wide, (3.0, 20.0), 12),
        },
        Case {
            name: "unreachable regions (K shorter than the grid)",
            spec: random_spec(
                2,
                odd,
                if with_demos { 40 } else { 9 },
                &[0.95, 1.0],
                with_demos,
                3,
            ),
            reward: random_reward(2, odd, (0.5, 2.0), 13),
        },
    ]
}

fn check_solution<B: Backend>(backend: &B) {
    for case in cases(false).into_iter().chain(cases(true)) {
        let want = reference(&case.spec, &case.reward);
        let got = solve(backend, &case.spec, &case.reward).unwrap();
        let name = case.name;
        for (i, (&g, &w)) in got.values.iter().zip(&want.values).enumerate() {
            assert_eq!(
                is_unreachable(g) || g == f32::NEG_INFINITY,
                w == f64::NEG_INFINITY,
                "{name}: reachability of value {i} differs ({g} vs {w})"
            );
        }
        let reachable: Vec<(f32, f64)> = got
            .values
            .iter()
            .zip(&want.values)
            .filter(|(_, w)| w.is_finite())
            .map(|(&g, &w)| (g, w))
            .collect();
        let (g, w): (Vec<f32>, Vec<f64>) = reachable.into_iter().unzip();
        let (err, i) = max_scaled_error(&g, &w, 1.0);
        assert!(err < 1e-4, "{name}: values relative error {err:.2e} at {i}");
        let abs = got
            .policy
            .iter()
            .zip(&want.policy)
            .map(|(&g, &w)| (g as f64 - w).abs())
            .fold(0.0, f64::max);
        assert!(abs < 1e-4, "{name}: policy absolute error {abs:.2e}");
        let scale = 1.0 + want.visitation.iter().copied().fold(0.0, f64::max);
        let abs = got
            .expected_visitation
            .iter()
            .zip(&want.visitation)
            .map(|(&g, &w)| (g as f64 - w).abs())
            .fold(0.0, f64::max);
        assert!(
            abs < 1e-4 * scale,
            "{name}: E[μ] absolute error {abs:.2e} (scale {scale:.1})"
        );
        if let Some(demo) = &got.demonstration {
            let mu_d = want.demo_visitation.as_ref().unwrap();
            let want_gradient: Vec<f64> = mu_d
                .iter()
                .zip(&want.visitation)
                .map(|(d, e)| d - e)
                .collect();
            let abs = demo
                .gradient
                .iter()
                .zip(&want_gradient)
                .map(|(&g, &w)| (g as f64 - w).abs())
                .fold(0.0, f64::max);
            assert!(
                abs < 1e-4 * scale,
                "{name}: gradient absolute error {abs:.2e}"
            );
            for (m, (g, w)) in demo
                .scores
                .iter()
                .zip(want.scores.as_ref().unwrap())
                .enumerate()
            {
                for (what, a, b) in [
                    ("log-likelihood", g.log_likelihood, w.log_likelihood),
                    ("NLL", g.nll, w.nll),
                ] {
                    let rel = (a - b).abs() / b.abs().max(1.0);
                    assert!(rel < 1e-4, "{name}: map {m} {what} {a} vs {b}");
                }
            }
        } else {
            assert!(!case.spec.has_demonstrations());
        }
    }
}

/// The individual operations, composed by hand rather than through `solve`, give the same
/// gradient as `solve` and leave inputs untouched (buffers reused from the pool).
fn check_operations_compose<B: Backend>(backend: &B) {
    let shape = GridShape::new(17, 29);
    let spec = random_spec(2, shape, 50, &[0.95], true, 7);
    let reward = random_reward(2, shape, (0.2, 1.5), 17);
    let problem = backend.prepare(&spec).unwrap();
    let r = backend.upload(&reward).unwrap();
    for _ in 0..2 {
        let values = backend.soft_value_iteration(&problem, &r).unwrap();
        let policy = backend.policy(&problem, &r, &values).unwrap();
        let ev = backend.expected_visitation(&problem, &policy).unwrap();
        let dv = backend.demonstration_visitation(&problem).unwrap();
        let gradient = backend.maxent_gradient(&dv, &ev).unwrap();
        let gradient = backend.download(&gradient).unwrap();
        let whole = solve(backend, &spec, &reward).unwrap();
        assert_eq!(gradient, whole.demonstration.unwrap().gradient);
    }
    assert_eq!(backend.download(&r).unwrap(), reward);
}

/// A demonstration straight through a wall of cost 150 a cell that has a gap at its end:
/// its move into the wall is far less likely than f32's smallest probability (e⁻¹⁰³), and
/// still scores the finite log π the f64 reference gives (scores are Q − logsumexp Q, not
/// ln π).
fn check_unlikely_moves_score_finite<B: Backend>(backend: &B) {
    use medirl_core::{Cell, Demonstration, MapTask};
    let shape = GridShape::new(7, 12);
    let mut reward = vec![-0.2f32; shape.cells()];
    for row in 0..6 {
        reward[shape.state(Cell::new(row, 6))] = -150.0;
    }
    let demo =
        Demonstration::from_cells(shape, (1..11).map(|c| Cell::new(3, c)).collect()).unwrap();
    let spec = ProblemSpec::new(shape, vec![MapTask::from_demonstration(demo, 0.95)], 40).unwrap();
    let want = reference(&spec, &reward).scores.unwrap()[0];
    let got = solve(backend, &spec, &reward)
        .unwrap()
        .demonstration
        .unwrap()
        .scores[0];
    // The move from (3, 5) into the wall, in f64: below what an f32 probability can hold.
    let reward64: Vec<f64> = reward.iter().map(|&r| r as f64).collect();
    let goal = shape.state(Cell::new(3, 10));
    let (mut v, mut scratch) = (vec![0.0; shape.cells()], vec![0.0; shape.cells()]);
    medirl_core::mdp::soft_value_iteration(shape, &reward64, goal, 0.95, 40, &mut v, &mut scratch);
    let into_wall = medirl_core::mdp::log_move_probability(
        shape,
        &reward64,
        &v,
        goal,
        0.95,
        Cell::new(3, 5),
        medirl_core::Move::ALL[2],
    );
    assert!(
        into_wall < -104.0 && want.nll.is_finite(),
        "{into_wall}, {want:?}"
    );
    for (what, a, b) in [
        ("nll", got.nll, want.nll),
        ("log-likelihood", got.log_likelihood, want.log_likelihood),
    ] {
        assert!(
            (a - b).abs() <= 1e-4 * b.abs(),
            "{what}: {a} vs the reference's {b}"
        );
    }
}

macro_rules! backend_tests {
    ($module:ident, $backend:expr) => {
        mod $module {
            use super::*;

            #[test]
            fn solution_matches_f64_reference() {
                check_solution($backend);
            }

            #[test]
            fn operations_compose() {
                check_operations_compose($backend);
            }

            #[test]
            fn unlikely_moves_score_finite() {
                check_unlikely_moves_score_finite($backend);
            }
        }
    };
}

backend_tests!(cpu, &CpuBackend::new());

/// The fast CPU path on one vector path, or (with a note) the portable path where this
/// processor lacks the instructions, which the `fast_cpu_scalar` tests cover anyway.
fn fast_cpu(path: CpuPath) -> FastCpuBackend {
    FastCpuBackend::with_path(path).unwrap_or_else(|| {
        eprintln!("this processor has no {path}: testing the portable path instead");
        FastCpuBackend::with_path(CpuPath::Scalar).expect("the portable path always runs")
    })
}

backend_tests!(fast_cpu_avx512, &fast_cpu(CpuPath::Avx512));
backend_tests!(fast_cpu_avx2, &fast_cpu(CpuPath::Avx2));
backend_tests!(fast_cpu_scalar, &fast_cpu(CpuPath::Scalar));
backend_tests!(wgpu, gpu());

#[test]
fn gpu_buffers_are_pooled() {
    // Its own device, so that tests running beside it do not move the pool's count.
    let backend = &medirl_gpu::GpuBackend::new(&medirl_gpu::AdapterChoice::default()).unwrap();
    let shape = GridShape::new(11, 13);
    let spec = random_spec(1, shape, 5, &[0.9], false, 3);
    let reward = random_reward(1, shape, (0.5, 1.0), 3);
    solve(backend, &spec, &reward).unwrap();
    let free = backend.pool().free_buffers();
    solve(backend, &spec, &reward).unwrap();
    assert_eq!(
        backend.pool().free_buffers(),
        free,
        "a second solve must reuse, not grow"
    );
}
