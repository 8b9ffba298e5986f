//! `exp` and `erf` for f32 as branch-free arithmetic, so that a loop over a
//! slice compiles to vector instructions.
//!
//! libm's `expf` and `erff` are calls per value: in a profile of the
//! denoiser's training step they were 9% of it (the softmax, SiLU and GELU,
//! forward and backward). These are a few multiply-adds each on every lane
//! at once. Results are the same on every CPU of one architecture: no fused
//! multiply-adds (Rust does not contract `a * b + c`), and no table lookups.

/// 1.5 * 2^23: adding and subtracting it rounds an f32 below 2^22 in
/// magnitude to the nearest integer (ties to even).
const ROUND: f32 = 12_582_912.0;
/// ln 2 in two parts (Cody and Waite): the high part has few enough bits that
/// `n * LN2_HI` is exact for the exponents used here.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// e^x to about 2 ulp for x in [-87, 88]; below, the smallest value there
/// (1.6e-38, not 0); above, e^88; NaN stays NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // x = n ln 2 + r with |r| <= ln 2 / 2; the integer n sits in the low
    // bits of the rounded sum, read without a float-to-int conversion.
    let shifted = x * std::f32::consts::LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // e^r by its Taylor series to r^7 (truncation below 6e-9 relative).
    let mut p = 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    let exponent = (shifted.to_bits() as i32).wrapping_sub(ROUND.to_bits() as i32);
    p * f32::from_bits((exponent.wrapping_add(127) as u32) << 23)
}

/// The error function to 4e-7 absolute: for |x| >= 0.8 Abramowitz and
/// Stegun's 7.1.26 (1.5e-7 in exact arithmetic, plus f32 rounding), below
/// its Taylor series to x^15 (where 1 minus 7.1.26's value would cancel).
/// Both are computed and one chosen, so that the loop stays vectorised.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    erf_with_gauss(x, exp(-x * x))
}

/// `erf(x)` given e^(-x^2), for callers that need that value anyway (the
/// normal density in GELU's derivative).
#[inline(always)]
pub fn erf_with_gauss(x: f32, gauss: f32) -> f32 {
    const P: f32 = 0.327_591_1;
    const A: [f32; 5] = [0.254_829_6, -0.284_496_74, 1.421_413_8, -1.453_152_1, 1.061_405_4];
    let a = x.abs();
    let t = 1.0 / (1.0 + P * a);
    let poly = ((((A[4] * t + A[3]) * t + A[2]) * t + A[1]) * t + A[0]) * t;
    let tail = 1.0 - poly * gauss;
    // 2/sqrt(pi) sum (-1)^n x^(2n+1) / (n! (2n+1)), n = 0..7, in Horner form in x^2.
    let x2 = a * a;
    let mut s = -1.0 / 75_600.0;
    for c in [1.0 / 9_360.0, -1.0 / 1_320.0, 1.0 / 216.0, -1.0 / 42.0, 1.0 / 10.0, -1.0 / 3.0, 1.0] {
        s = s * x2 + c;
    }
    let series = std::f32::consts::FRAC_2_SQRT_PI * a * s;
    (if a < 0.8 { series } else { tail }).copysign(x)
}

/// The logistic function 1 / (1 + e^-x).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// Defines a function whose body is compiled twice, for the baseline CPU and
/// for AVX2, and runs the AVX2 copy where the CPU has it: loops over slices
/// then use 8 lanes instead of 4. The values are the same bits either way
/// (lane-wise IEEE arithmetic, no fused multiply-adds).
macro_rules! wide_fn {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has the feature the copy is compiled for.
                    return unsafe { avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use wide_fn;

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(lo: f32, hi: f32, n: usize) -> impl Iterator<Item = f32> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f32 / n as f32)
    }

    #[test]
    fn exp_is_within_a_few_ulp_of_f64() {
        let mut worst = 0.0f64;
        for x in grid(-87.0, 88.0, 400_000).chain([0.0, -0.0, 1e-8, -1e-8, 0.5, -0.5]) {
            let want = (x as f64).exp();
            let rel = ((exp(x) as f64 - want) / want).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 3.0 * f32::EPSILON as f64, "worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(-200.0) < 2e-38 && exp(-200.0) >= 0.0);
        assert!(exp(f32::NAN).is_nan());
        assert!(exp(200.0).is_finite() && exp(200.0) > 1e38);
    }

    #[test]
    fn erf_matches_libm_to_its_stated_error() {
        let mut worst = (0.0f32, 0.0f32);
        for x in grid(-6.0, 6.0, 200_000) {
            let err = (erf(x) - burn::backend::flex::ops::unary::erf_f32(x)).abs();
            if err > worst.0 {
                worst = (err, x);
            }
        }
        assert!(worst.0 < 4e-7, "erf({}) is {:e} off", worst.1, worst.0);
        assert!(erf(0.0).abs() < 4e-7);
        assert_eq!(erf(-3.0), -erf(3.0));
        assert!(erf(f32::NAN).is_nan());
    }

    wide_fn! {
        fn mixed(x: &[f32], y: &mut [f32]) {
            y.iter_mut().zip(x).for_each(|(y, &x)| *y = erf(x) + exp(x) * sigmoid(x));
        }
    }

    /// The AVX2 copy of a loop gives the baseline's bits.
    #[test]
    fn wide_loops_give_the_same_bits() {
        let xs: Vec<f32> = grid(-30.0, 30.0, 10_007).collect();
        let mut wide = vec![0.0; xs.len()];
        mixed(&xs, &mut wide);
        let baseline: Vec<f32> = xs.iter().map(|&x| erf(x) + exp(x) * sigmoid(x)).collect();
        assert_eq!(wide, baseline);
    }

    #[test]
    fn sigmoid_is_bounded_and_symmetric() {
        for x in grid(-100.0, 100.0, 10_000) {
            let s = sigmoid(x);
            assert!((0.0..=1.0).contains(&s), "sigmoid({x}) = {s}");
            assert!((s + sigmoid(-x) - 1.0).abs() < 1e-6);
        }
    }
}
