//! Derivative-free minimisation for the reference cost maps: a 1-D search (a log-spaced
//! scan, then Brent's method between the best point's neighbours) and a 2-D Nelder–Mead
//! simplex. Each objective evaluation is a full soft value iteration over a test split,
//! so both count and bound their evaluations.

/// Where a 1-D minimum was found.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Minimum1d {
    pub x: f64,
    pub value: f64,
    /// Objective evaluations spent (scan and refinement).
    pub evaluations: usize,
    /// The minimum lies at `lower` or `upper` (within the tolerance): the true one may lie
    /// beyond the bracket.
    pub at_bound: bool,
}

/// Minimises `f` on `[lower, upper]`: `scan_points` (≥ 3) evenly spaced evaluations, then
/// Brent's parabolic/golden-section method (Brent 1973, *Algorithms for Minimization
/// without Derivatives*, ch. 5) on the interval between the best scan point's neighbours,
/// until the minimiser is known to within `tolerance` (absolute, in `x`). The scan guards
/// against a bracket that holds more than one local minimum at the scan's spacing; the
/// refinement assumes one within the chosen interval.
pub fn minimise_1d<E>(
    mut f: impl FnMut(f64) -> Result<f64, E>,
    lower: f64,
    upper: f64,
    scan_points: usize,
    tolerance: f64,
) -> Result<Minimum1d, E> {
    assert!(lower < upper && scan_points >= 3 && tolerance > 0.0);
    let step = (upper - lower) / (scan_points - 1) as f64;
    let xs: Vec<f64> = (0..scan_points).map(|i| lower + step * i as f64).collect();
    let mut values = Vec::with_capacity(scan_points);
    for &x in &xs {
        values.push(nan_high(f(x)?));
    }
    let best = (0..scan_points)
        .min_by(|&i, &j| values[i].total_cmp(&values[j]))
        .expect("at least three points");
    let (mut a, mut b) = (
        xs[best.saturating_sub(1)],
        xs[(best + 1).min(scan_points - 1)],
    );
    let mut evaluations = scan_points;
    // Brent's localmin, with the best scan point as its first x and the interval between
    // its neighbours as [a, b].
    const CGOLD: f64 = 0.381_966_011_250_105_1;
    let (mut x, mut w, mut v) = (xs[best], xs[best], xs[best]);
    let (mut fx, mut fw, mut fv) = (values[best], values[best], values[best]);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    let tol1 = tolerance / 2.0;
    let tol2 = 2.0 * tol1;
    loop {
        let xm = 0.5 * (a + b);
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut golden = true;
        if e.abs() > tol1 {
            // A parabola through x, w, v.
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let e_before = e;
            e = d;
            if p.abs() < (0.5 * q * e_before).abs() && p > q * (a - x) && p < q * (b - x) {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(xm - x);
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = nan_high(f(u)?);
        evaluations += 1;
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, w, x) = (w, x, u);
            (fv, fw, fx) = (fw, fx, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, w) = (w, u);
                (fv, fw) = (fw, fu);
            } else if fu <= fv || v == x || v == w {
                v = u;
                fv = fu;
            }
        }
    }
    Ok(Minimum1d {
        x,
        value: fx,
        evaluations,
        at_bound: x - lower <= tolerance || upper - x <= tolerance,
    })
}

/// Where a 2-D minimum was found.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Minimum2d {
    pub x: [f64; 2],
    pub value: f64,
    pub evaluations: usize,
    /// The simplex shrank below the tolerances before the evaluation budget ran out.
    pub converged: bool,
}

/// Minimises `f` from `start` by the Nelder–Mead simplex (reflection 1, expansion 2,
/// contraction ½, shrink ½), the first simplex `start`, `start + step·e₁`, `start +
/// step·e₂`. It stops when every vertex lies within `x_tolerance` of the best (in each
/// coordinate) and their values within `f_tolerance · max(|best value|, 1)` of it, or after
/// `max_evaluations`; a converged run is restarted once from its best point with a fresh
/// simplex of `step / 4` (a collapsed simplex can stall short of the minimum), and the
/// restart ends the search (as the evaluation budget does at any point).
pub fn minimise_2d<E>(
    mut f: impl FnMut([f64; 2]) -> Result<f64, E>,
    start: [f64; 2],
    step: f64,
    x_tolerance: f64,
    f_tolerance: f64,
    max_evaluations: usize,
) -> Result<Minimum2d, E> {
    let mut evaluations = 0;
    let mut eval = |p: [f64; 2], evaluations: &mut usize| -> Result<f64, E> {
        *evaluations += 1;
        Ok(nan_high(f(p)?))
    };
    let mut origin = start;
    let mut origin_value = None;
    let mut size = step;
    let mut best = (start, f64::INFINITY);
    let mut converged = false;
    for restart in 0..2 {
        let first = match origin_value {
            Some(v) => v,
            None => eval(origin, &mut evaluations)?,
        };
        let mut simplex: Vec<([f64; 2], f64)> = vec![(origin, first)];
        for axis in 0..2 {
            let mut p = origin;
            p[axis] += size;
            let value = eval(p, &mut evaluations)?;
            simplex.push((p, value));
        }
        converged = false;
        while evaluations < max_evaluations {
            simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
            let (lo, hi) = (simplex[0], simplex[2]);
            let spread_x = simplex[1..].iter().all(|(p, _)| {
                (p[0] - lo.0[0]).abs() <= x_tolerance && (p[1] - lo.0[1]).abs() <= x_tolerance
            });
            if spread_x && hi.1 - lo.1 <= f_tolerance * lo.1.abs().max(1.0) {
                converged = true;
                break;
            }
            let centroid = [
                0.5 * (simplex[0].0[0] + simplex[1].0[0]),
                0.5 * (simplex[0].0[1] + simplex[1].0[1]),
            ];
            let towards = |t: f64| {
                [
                    centroid[0] + t * (hi.0[0] - centroid[0]),
                    centroid[1] + t * (hi.0[1] - centroid[1]),
                ]
            };
            let reflected = towards(-1.0);
            let fr = eval(reflected, &mut evaluations)?;
            if fr < lo.1 {
                let expanded = towards(-2.0);
                let fe = eval(expanded, &mut evaluations)?;
                simplex[2] = if fe < fr {
                    (expanded, fe)
                } else {
                    (reflected, fr)
                };
            } else if fr < simplex[1].1 {
                simplex[2] = (reflected, fr);
            } else {
                // Contract towards the better of the worst and the reflected point.
                let (t, reference) = if fr < hi.1 { (-0.5, fr) } else { (0.5, hi.1) };
                let contracted = towards(t);
                let fc = eval(contracted, &mut evaluations)?;
                if fc < reference {
                    simplex[2] = (contracted, fc);
                } else {
                    for vertex in &mut simplex[1..] {
                        let p = [
                            lo.0[0] + 0.5 * (vertex.0[0] - lo.0[0]),
                            lo.0[1] + 0.5 * (vertex.0[1] - lo.0[1]),
                        ];
                        *vertex = (p, eval(p, &mut evaluations)?);
                    }
                }
            }
        }
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        if simplex[0].1 < best.1 {
            best = simplex[0];
        }
        if !converged || restart > 0 || evaluations >= max_evaluations {
            return Ok(Minimum2d {
                x: best.0,
                value: best.1,
                evaluations,
                converged,
            });
        }
        origin = best.0;
        origin_value = Some(best.1);
        size = step / 4.0;
    }
    Ok(Minimum2d {
        x: best.0,
        value: best.1,
        evaluations,
        converged,
    })
}

/// NaN compares as worse than any number, so a failed evaluation is never the minimum.
fn nan_high(v: f64) -> f64 {
    if v.is_nan() {
        f64::INFINITY
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::convert::Infallible;

    fn ok(v: f64) -> Result<f64, Infallible> {
        Ok(v)
    }

    #[test]
    fn brent_finds_smooth_and_kinked_minima_to_the_tolerance() {
        for (target, bracket) in [(0.3, (-4.0, 4.0)), (-2.7, (-4.6, 4.6)), (3.9, (-1.0, 4.0))] {
            let m = minimise_1d(
                |x| ok((x - target) * (x - target) + 1.0),
                bracket.0,
                bracket.1,
                7,
                1e-4,
            )
            .unwrap();
            assert!((m.x - target).abs() < 1e-4, "{m:?} vs {target}");
            assert!(!m.at_bound && m.evaluations < 40, "{m:?}");
            // |x − t| is not smooth: golden-section steps must still close in.
            let k = minimise_1d(|x| ok((x - target).abs()), bracket.0, bracket.1, 7, 1e-4).unwrap();
            assert!((k.x - target).abs() < 1e-4, "{k:?} vs {target}");
        }
        // A minimum beyond the bracket is reported at the bound.
        let m = minimise_1d(ok, 0.0, 1.0, 5, 1e-6).unwrap();
        assert!(m.at_bound && m.x < 1e-6, "{m:?}");
    }

    #[test]
    fn the_scan_picks_the_lower_of_two_basins() {
        // Minima at −2 (value 0.5) and +2 (value 0): the scan's best point is beside +2.
        let f = |x: f64| ok(((x + 2.0).powi(2) + 0.5).min((x - 2.0).powi(2)));
        let m = minimise_1d(f, -4.0, 4.0, 9, 1e-5).unwrap();
        assert!((m.x - 2.0).abs() < 1e-5, "{m:?}");
    }

    #[test]
    fn nelder_mead_finds_a_correlated_valley() {
        // An elongated, rotated quadratic bowl (condition number 100) and Rosenbrock's.
        let bowl = |p: [f64; 2]| {
            let (u, v) = (p[0] + p[1] - 1.0, p[0] - p[1] - 0.4);
            ok(50.0 * u * u + 0.5 * v * v + 3.0)
        };
        let m = minimise_2d(bowl, [-2.0, 2.0], 1.0, 1e-6, 1e-14, 2000).unwrap();
        assert!(m.converged, "{m:?}");
        assert!(
            (m.x[0] - 0.7).abs() < 1e-4 && (m.x[1] - 0.3).abs() < 1e-4,
            "{m:?}"
        );
        let rosenbrock =
            |p: [f64; 2]| ok(100.0 * (p[1] - p[0] * p[0]).powi(2) + (1.0 - p[0]).powi(2));
        let r = minimise_2d(rosenbrock, [-1.2, 1.0], 0.5, 1e-7, 1e-14, 5000).unwrap();
        assert!(
            (r.x[0] - 1.0).abs() < 1e-3 && (r.x[1] - 1.0).abs() < 1e-3,
            "{r:?}"
        );
        // The budget is respected (a shrink may finish its two evaluations).
        let short = minimise_2d(rosenbrock, [-1.2, 1.0], 0.5, 1e-9, 0.0, 20).unwrap();
        assert!(!short.converged && short.evaluations <= 22, "{short:?}");
    }
}
