//! Which vector instructions the fast CPU path runs with, detected at run time, and the
//! vectorised `exp` and `ln` its MDP kernels use.
//!
//! The kernels are written once as plain loops over 16-lane arrays and compiled three
//! times: inside an `avx512f` function, inside an `avx2,fma` function and without extra
//! features (the portable path, which the compiler still vectorises with the target's
//! baseline, SSE2 on x86_64). [`CpuPath::detect`] picks the widest the processor
//! has; the result is the same numbers on every path up to the rounding of a sum.

use std::fmt;

/// The instruction set a fast CPU kernel runs with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CpuPath {
    /// 512-bit vectors (AVX-512F).
    Avx512,
    /// 256-bit vectors with fused multiply-add (AVX2 + FMA).
    Avx2,
    /// No extra instruction set: portable code only.
    Scalar,
}

impl CpuPath {
    /// All paths, widest first.
    pub const ALL: [CpuPath; 3] = [CpuPath::Avx512, CpuPath::Avx2, CpuPath::Scalar];

    /// The widest path this processor runs.
    pub fn detect() -> Self {
        Self::ALL
            .into_iter()
            .find(|p| p.is_supported())
            .unwrap_or(CpuPath::Scalar)
    }

    /// Whether this processor has the instructions of `self`.
    pub fn is_supported(self) -> bool {
        match self {
            CpuPath::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            CpuPath::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            CpuPath::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The name used on the command line and in benchmark output.
    pub fn name(self) -> &'static str {
        match self {
            CpuPath::Avx512 => "avx512",
            CpuPath::Avx2 => "avx2",
            CpuPath::Scalar => "scalar",
        }
    }

    /// Parses [`CpuPath::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

impl fmt::Display for CpuPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Defines `$name(path, args…)`, which runs the `#[inline(always)]` kernel
/// `$kernel::<LANES, FMA>(args…)` compiled for `path`: the same source under each feature
/// set, in blocks of 16 lanes (one AVX-512 register, two AVX2 ones, four SSE2 ones: LLVM
/// leaves 8-lane blocks scalar under AVX2), with fused multiply-adds on the AVX paths,
/// where [`madd`] is one instruction rather than a library call.
#[macro_export]
#[doc(hidden)]
macro_rules! multiversion {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $kernel:ident) => {
        #[allow(clippy::too_many_arguments)]
        $vis fn $name(path: $crate::simd::CpuPath, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[allow(clippy::too_many_arguments)]
            #[target_feature(enable = "avx512f,avx2,fma")]
            unsafe fn avx512($($arg: $ty),*) {
                $kernel::<16, true>($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[allow(clippy::too_many_arguments)]
            #[target_feature(enable = "avx2,fma")]
            unsafe fn avx2($($arg: $ty),*) {
                $kernel::<16, true>($($arg),*)
            }
            match path {
                // SAFETY: a `CpuPath` other than `Scalar` is only used after
                // `CpuPath::is_supported` said this processor has its instructions.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::CpuPath::Avx512 => unsafe { avx512($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::CpuPath::Avx2 => unsafe { avx2($($arg),*) },
                _ => $kernel::<16, false>($($arg),*),
            }
        }
    };
}

/// `a·b + c`, fused (one rounding) when `FMA`.
#[inline(always)]
pub fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// `eˣ` for `x ≤ 0` (and −∞ → 0), lane-wise, branch-free so that it vectorises.
///
/// Cody–Waite reduction `x = n·ln 2 + r`, `|r| ≤ ln 2 / 2` (n rounded to nearest), and
/// Cephes' degree-6 polynomial
/// for `eʳ`; the result is `2ⁿ·eʳ` built from the exponent bits. Inputs below −87.3 give 0
/// (their true value is below f32's smallest normal number). Maximum relative error against
/// f64 `exp` at 10⁶ points of `[−87, 0]`: 8.3e-8, about 1.4 ulp, with or without fused
/// multiply-adds (test `exp_and_ln_accuracy`).
#[inline(always)]
pub fn exp_nonpositive<const FMA: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding it rounds to an integer held in the low mantissa bits, which gives
    // n and 2ⁿ with float and integer adds only (a float-to-int cast does not vectorise).
    const ROUND: f32 = 12_582_912.0;
    let underflow = x < -87.3;
    let x = if underflow { -87.3 } else { x };
    let shifted = madd::<FMA>(x, LOG2E, ROUND);
    let n = shifted - ROUND;
    let exponent = shifted
        .to_bits()
        .wrapping_sub(ROUND.to_bits())
        .wrapping_add(127);
    let r = madd::<FMA>(-n, LN2_LO, madd::<FMA>(-n, LN2_HI, x));
    let mut p = 1.987_569_1e-4f32;
    p = madd::<FMA>(p, r, 1.398_199_9e-3);
    p = madd::<FMA>(p, r, 8.333_452e-3);
    p = madd::<FMA>(p, r, 4.166_579_6e-2);
    p = madd::<FMA>(p, r, 1.666_666_5e-1);
    p = madd::<FMA>(p, r, 0.5);
    let er = madd::<FMA>(p, r * r, r) + 1.0;
    let scale = f32::from_bits(exponent << 23);
    if underflow {
        0.0
    } else {
        er * scale
    }
}

/// `ln x` for `x ≥ 1` and finite, lane-wise, and −∞ for `x = 0` (the empty sum of a
/// logsumexp); other inputs are not used by the kernels.
///
/// `x = 2ᵉ·m` with `m ∈ [√½, √2)` from the float's bits, then Cephes' degree-8 polynomial
/// for `ln m`. Maximum error against f64 `ln` at 10⁶ points of `[1, 8]`: 8.1e-8 (relative;
/// absolute below ln x = 10⁻³) (test `exp_and_ln_accuracy`).
#[inline(always)]
pub fn ln_at_least_one<const FMA: bool>(x: f32) -> f32 {
    const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;
    let bits = x.to_bits();
    let mut e = ((bits >> 23) as i32 - 126) as f32;
    // Mantissa in [0.5, 1).
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < SQRT_HALF;
    e = if small { e - 1.0 } else { e };
    m = if small { m + m } else { m };
    let t = m - 1.0;
    let z = t * t;
    let mut p = 7.037_683_6e-2f32;
    p = madd::<FMA>(p, t, -1.151_461e-1);
    p = madd::<FMA>(p, t, 1.167_699_9e-1);
    p = madd::<FMA>(p, t, -1.242_014_1e-1);
    p = madd::<FMA>(p, t, 1.424_932_3e-1);
    p = madd::<FMA>(p, t, -1.666_805_8e-1);
    p = madd::<FMA>(p, t, 2.000_071_4e-1);
    p = madd::<FMA>(p, t, -2.499_999_4e-1);
    p = madd::<FMA>(p, t, 3.333_333e-1);
    let mut y = p * t * z;
    y = madd::<FMA>(e, -2.121_944_4e-4, y);
    y = madd::<FMA>(-0.5, z, y);
    let ln = madd::<FMA>(e, 0.693_359_4, t + y);
    if x == 0.0 {
        f32::NEG_INFINITY
    } else {
        ln
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_ln_accuracy() {
        check_exp_and_ln::<false>();
        check_exp_and_ln::<true>();
    }

    /// Both forms (separate and fused multiply-adds) to the accuracy the docs state.
    fn check_exp_and_ln<const FMA: bool>() {
        let exp_nonpositive = exp_nonpositive::<FMA>;
        let ln_at_least_one = ln_at_least_one::<FMA>;
        let mut worst_exp = 0.0f64;
        for i in 0..=1_000_000 {
            let x = -87.0 * i as f32 / 1e6;
            let want = (x as f64).exp();
            let rel = (exp_nonpositive(x) as f64 - want).abs() / want;
            worst_exp = worst_exp.max(rel);
        }
        assert!(
            worst_exp < 1.5e-7,
            "exp: worst relative error {worst_exp:.2e}"
        );
        assert_eq!(exp_nonpositive(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp_nonpositive(-200.0), 0.0);
        assert_eq!(exp_nonpositive(0.0), 1.0);
        let mut worst_ln = 0.0f64;
        for i in 0..=1_000_000 {
            let x = 1.0 + 7.0 * i as f32 / 1e6;
            let want = (x as f64).ln();
            let err = (ln_at_least_one(x) as f64 - want).abs() / want.max(1e-30);
            // Near x = 1 the relative error of ln is meaningless; compare absolutely there.
            let err = if want < 1e-3 {
                (ln_at_least_one(x) as f64 - want).abs()
            } else {
                err
            };
            worst_ln = worst_ln.max(err);
        }
        assert!(worst_ln < 1.5e-7, "ln: worst relative error {worst_ln:.2e}");
        assert_eq!(ln_at_least_one(0.0), f32::NEG_INFINITY);
        assert_eq!(ln_at_least_one(1.0), 0.0);
    }

    #[test]
    fn the_detected_path_is_supported_and_scalar_always_is() {
        assert!(CpuPath::detect().is_supported());
        assert!(CpuPath::Scalar.is_supported());
        for p in CpuPath::ALL {
            assert_eq!(CpuPath::from_name(p.name()), Some(p));
        }
    }
}
