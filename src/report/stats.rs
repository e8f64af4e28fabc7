//! Statistics for the reproduce report's comparisons: means and their uncertainty over seeds,
//! Welch tests and intervals between two configurations, equivalence (TOST), Holm's correction
//! over a family of comparisons, Fisher's exact test for success counts, and the number of seeds
//! per arm a comparison needs.
//!
//! Pure functions over `&[f64]` with no dependencies; the special functions (log-gamma,
//! regularized incomplete beta, Student t CDF and quantile) are implemented here. Nothing panics
//! on user input: an empty or too-short sample, or a parameter out of range, gives NaN (or `None`).
//! Reference values in the tests come from SciPy 1.17.

use crate::rng;

/// Arithmetic mean, computed as `x0 + Σ(xi − x0)/n` so that a constant sample gives its value
/// exactly. NaN for an empty slice.
pub fn mean(x: &[f64]) -> f64 {
    let Some(&x0) = x.first() else {
        return f64::NAN;
    };
    x0 + x.iter().map(|v| v - x0).sum::<f64>() / x.len() as f64
}

/// Sample variance `Σ(xi − x̄)²/(n − 1)` (two-pass). NaN for n < 2.
fn var(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64
}

/// Sample standard deviation `sqrt(Σ(xi − x̄)²/(n − 1))`. NaN for n < 2.
pub fn sd(x: &[f64]) -> f64 {
    var(x).sqrt()
}

/// `ln |Γ(x)|` by the Lanczos approximation with g = 7, 9 coefficients (relative error about
/// 1e-15; Lanczos 1964, coefficients as in Press et al., *Numerical Recipes* 3rd ed. §6.1 and
/// Godfrey's table), with the reflection `Γ(x)Γ(1−x) = π/sin(πx)` below 1/2. +inf at 0, −1, −2, ….
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let s = (std::f64::consts::PI * x).sin().abs();
        return (std::f64::consts::PI / s).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let a: f64 = C[0] + (1..9).map(|i| C[i] / (x + i as f64)).sum::<f64>();
    let t = x + 7.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Continued fraction for the incomplete beta function, evaluated by the modified Lentz method
/// (Press et al., *Numerical Recipes* 3rd ed. §6.4, `betacf`). Converges quickly for
/// `x < (a+1)/(a+b+2)`; stops at relative change 1e-15 or 10 000 terms.
fn betacf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let fix = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / fix(1.0 - qab * x / qap);
    let mut h = d;
    for m in 1..=10_000 {
        let (m, m2) = (m as f64, 2.0 * m as f64);
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / fix(1.0 + aa * d);
        c = fix(1.0 + aa / c);
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / fix(1.0 + aa * d);
        c = fix(1.0 + aa / c);
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// `I_x(a, b)` with `y = 1 − x` passed separately, so that tails near x = 1 keep their digits.
fn beta_inc_xy(a: f64, b: f64, x: f64, y: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if y <= 0.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * y.ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * betacf(a, b, x) / a
    } else {
        1.0 - front * betacf(b, a, y) / b
    }
}

/// Regularized incomplete beta `I_x(a, b) = B(x; a, b)/B(a, b)`, by the continued fraction
/// (Numerical Recipes §6.4, `betai`) and the symmetry `I_x(a, b) = 1 − I_{1−x}(b, a)`.
/// NaN unless a > 0, b > 0 and 0 ≤ x ≤ 1.
pub fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if !(a > 0.0 && b > 0.0 && (0.0..=1.0).contains(&x)) {
        return f64::NAN;
    }
    beta_inc_xy(a, b, x, 1.0 - x)
}

/// `P(T > |t|)` for Student's t with `df` degrees of freedom: `I_{df/(df+t²)}(df/2, 1/2) / 2`
/// (Abramowitz & Stegun 26.7.1 with 26.5.27). Full relative precision in the far tail.
fn t_tail(t: f64, df: f64) -> f64 {
    let r = t * t / df;
    if r.is_infinite() {
        return 0.0;
    }
    0.5 * beta_inc_xy(0.5 * df, 0.5, 1.0 / (1.0 + r), r / (1.0 + r))
}

/// Survival function `P(T > t)`; NaN for NaN t or df not finite and positive.
fn t_sf(t: f64, df: f64) -> f64 {
    if t.is_nan() || !(df > 0.0 && df.is_finite()) {
        return f64::NAN;
    }
    let tail = t_tail(t.abs(), df);
    if t > 0.0 { tail } else { 1.0 - tail }
}

/// Student t CDF `P(T ≤ t)` with `df` (real, > 0, finite) degrees of freedom, via the regularized
/// incomplete beta function (see `t_tail`). NaN for invalid arguments.
pub fn student_t_cdf(t: f64, df: f64) -> f64 {
    t_sf(-t, df)
}

/// Student t quantile: the t with `P(T ≤ t) = p`, by bisection on the tail probability (to the
/// last representable bit, so the far tails keep their relative precision). ±inf at p = 1 or 0;
/// NaN for p outside [0, 1] or invalid df.
pub fn t_quantile(p: f64, df: f64) -> f64 {
    if !((0.0..=1.0).contains(&p) && df > 0.0 && df.is_finite()) {
        return f64::NAN;
    }
    if p == 0.5 {
        return 0.0;
    }
    // Solve P(T > t) = q for t > 0, q < 1/2 (1 − p is exact for p ≥ 1/2).
    let (q, sign) = if p < 0.5 { (p, -1.0) } else { (1.0 - p, 1.0) };
    if q == 0.0 {
        return sign * f64::INFINITY;
    }
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    while t_tail(hi, df) > q && hi < f64::MAX / 4.0 {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..2_000 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if t_tail(mid, df) > q {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    sign * 0.5 * (lo + hi)
}

/// A two-sided Welch t test of mean(a) − mean(b).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Welch {
    /// mean(a) − mean(b).
    pub diff: f64,
    /// diff / se with `se² = s_a²/n_a + s_b²/n_b`.
    pub t: f64,
    /// Welch–Satterthwaite `se⁴ / ((s_a²/n_a)²/(n_a−1) + (s_b²/n_b)²/(n_b−1))`.
    pub df: f64,
    /// Two-sided p-value `2 P(T_df > |t|)`.
    pub p: f64,
}

/// (diff, se, df) of the Welch statistic, or None when an arm has fewer than 2 values.
fn welch_parts(a: &[f64], b: &[f64]) -> Option<(f64, f64, f64)> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (va, vb) = (var(a) / a.len() as f64, var(b) / b.len() as f64);
    let se2 = va + vb;
    let df = se2 * se2 / (va * va / (a.len() - 1) as f64 + vb * vb / (b.len() - 1) as f64);
    Some((mean(a) - mean(b), se2.sqrt(), df))
}

/// Welch's unequal-variance t test (Welch 1947; Satterthwaite 1946), two-sided, p from the Student
/// t CDF; matches `scipy.stats.ttest_ind(a, b, equal_var=False)`. If both arms have zero variance,
/// t = 0 and p = 1 when the means are equal, t = ±inf and p = 0 otherwise (df NaN). If an arm has
/// fewer than 2 values, t, df and p are NaN (diff too if an arm is empty).
pub fn welch(a: &[f64], b: &[f64]) -> Welch {
    let (diff, nan) = (mean(a) - mean(b), f64::NAN);
    let (t, df, p) = match welch_parts(a, b) {
        None => (nan, nan, nan),
        Some((_, 0.0, _)) if diff == 0.0 => (0.0, nan, 1.0),
        Some((_, 0.0, _)) => (diff.signum() * f64::INFINITY, nan, 0.0),
        Some((_, se, df)) => (
            diff / se,
            df,
            (2.0 * t_tail((diff / se).abs(), df)).min(1.0),
        ),
    };
    Welch { diff, t, df, p }
}

/// Welch confidence interval of mean(a) − mean(b) at `level` (e.g. 0.95):
/// `diff ± t_{(1+level)/2, df} · se` with the Welch–Satterthwaite df. (diff, diff) when both arms
/// have zero variance; (NaN, NaN) if an arm has fewer than 2 values or level is not in (0, 1).
pub fn welch_ci(a: &[f64], b: &[f64], level: f64) -> (f64, f64) {
    match welch_parts(a, b) {
        Some((diff, se, _)) if se == 0.0 && level > 0.0 && level < 1.0 => (diff, diff),
        Some((diff, se, df)) if level > 0.0 && level < 1.0 => {
            let h = t_quantile(0.5 + 0.5 * level, df) * se;
            (diff - h, diff + h)
        }
        _ => (f64::NAN, f64::NAN),
    }
}

/// Result of a TOST equivalence test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tost {
    /// mean(a) − mean(b).
    pub diff: f64,
    /// max of the two one-sided Welch p-values.
    pub p: f64,
    /// 90% Welch interval of diff (equivalence at 0.05 ⇔ it lies inside (−margin, margin)).
    pub ci90: (f64, f64),
    /// p < 0.05.
    pub equivalent: bool,
}

/// Schuirmann's (1987) two one-sided tests with Welch statistics for `|mean(a) − mean(b)| <
/// margin` at α = 0.05: `p_lo = P(T > (diff + margin)/se)`, `p_hi = P(T < (diff − margin)/se)`,
/// `p = max(p_lo, p_hi)` (as statsmodels' `ttost_ind(usevar="unequal")`). With zero variance in
/// both arms each one-sided p is 0 or 1. NaN p (not equivalent) if an arm has fewer than 2 values
/// or margin is negative or NaN.
pub fn tost(a: &[f64], b: &[f64], margin: f64) -> Tost {
    let ci90 = welch_ci(a, b, 0.90);
    let p = match welch_parts(a, b) {
        Some(_) if margin.is_nan() || margin < 0.0 => f64::NAN,
        Some((diff, 0.0, _)) => {
            if diff.abs() < margin {
                0.0
            } else {
                1.0
            }
        }
        Some((diff, se, df)) => t_sf((diff + margin) / se, df).max(t_sf((margin - diff) / se, df)),
        None => f64::NAN,
    };
    let (diff, equivalent) = (mean(a) - mean(b), p < 0.05);
    Tost {
        diff,
        p,
        ci90,
        equivalent,
    }
}

/// Holm–Bonferroni adjusted p-values (Holm 1979), in the input order: with the p sorted
/// ascending, `adj_(i) = min(1, max_{j ≤ i} (m − j + 1) p_(j))` (1-based), so the adjusted values
/// are monotone in p (as statsmodels' `multipletests(method="holm")`). NaN entries stay NaN and
/// count in m; an empty slice gives an empty vector.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let m = p.len();
    let mut order: Vec<usize> = (0..m).collect();
    // NaN sorts last (as +inf); stable, so ties keep the input order.
    let key = |i: usize| if p[i].is_nan() { f64::INFINITY } else { p[i] };
    order.sort_by(|&i, &j| key(i).total_cmp(&key(j)));
    let mut out = vec![f64::NAN; m];
    let mut running = 0.0_f64;
    for (rank, &i) in order.iter().enumerate() {
        if !p[i].is_nan() {
            running = running.max(((m - rank) as f64 * p[i]).min(1.0));
            out[i] = running;
        }
    }
    out
}

/// `ln C(n, k)` from log-gamma.
fn ln_choose(n: u64, k: u64) -> f64 {
    let lf = |v: u64| ln_gamma(v as f64 + 1.0);
    lf(n) - lf(k) - lf(n - k)
}

/// Two-sided Fisher exact test (Fisher 1922) for the 2×2 table
/// `[[a_succ, a_n − a_succ], [b_succ, b_n − b_succ]]`: with margins fixed, a_succ is
/// hypergeometric, `P(x) = C(a_n, x) C(b_n, k − x) / C(a_n + b_n, k)` with k = a_succ + b_succ,
/// and p = Σ P(x) over the tables with `P(x) ≤ P(observed)·(1 + 1e-7)` (the relative tolerance of
/// R's `fisher.test`; SciPy's `fisher_exact` uses 1e-14, which differs only on near-ties).
/// Log-factorials by `ln_gamma`; cost O(min(k, a_n)). NaN if a count exceeds its n.
pub fn fisher_exact(a_succ: u64, a_n: u64, b_succ: u64, b_n: u64) -> f64 {
    let (Some(n), Some(k)) = (a_n.checked_add(b_n), a_succ.checked_add(b_succ)) else {
        return f64::NAN;
    };
    if a_succ > a_n || b_succ > b_n {
        return f64::NAN;
    }
    let lp = |x: u64| ln_choose(a_n, x) + ln_choose(b_n, k - x) - ln_choose(n, k);
    let threshold = lp(a_succ) + (1e-7_f64).ln_1p();
    let p: f64 = (k.saturating_sub(b_n)..=k.min(a_n))
        .map(lp)
        .filter(|&l| l <= threshold)
        .map(f64::exp)
        .sum();
    p.min(1.0)
}

/// Uniform index in `0..n` from 64 random bits (Lemire's multiply-shift).
fn pick(bits: u64, n: u64) -> usize {
    ((bits as u128 * n as u128) >> 64) as usize
}

/// Mean of the `r`-th with-replacement resample of `x` (non-empty), drawn from
/// `crate::rng::bits(seed, stream, r·n + i)`.
fn resample_mean(x: &[f64], seed: u64, stream: u64, r: usize) -> f64 {
    let n = x.len() as u64;
    let base = (r as u64).wrapping_mul(n);
    let draw = |i: u64| x[pick(rng::bits(seed, stream, base.wrapping_add(i)), n)];
    (0..n).map(draw).sum::<f64>() / n as f64
}

/// The (1−level)/2 and (1+level)/2 quantiles of `v` (linear interpolation between order
/// statistics, Hyndman & Fan type 7, numpy's default). NaN if any value is NaN.
fn percentile_interval(mut v: Vec<f64>, level: f64) -> (f64, f64) {
    if v.iter().any(|x| x.is_nan()) {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let h = (v.len() - 1) as f64 * p;
        let i = h.floor() as usize;
        let j = (i + 1).min(v.len() - 1);
        v[i] + (h - i as f64) * (v[j] - v[i])
    };
    (q(0.5 - 0.5 * level), q(0.5 + 0.5 * level))
}

/// Percentile bootstrap interval of the mean at `level` (Efron & Tibshirani 1993, §13.3):
/// `resamples` with-replacement resamples of x, their means, and the (1∓level)/2 quantiles of
/// those (type 7). Deterministic given `seed` (counter-based `crate::rng::bits`, stream 0).
/// (NaN, NaN) for an empty x, zero resamples or level not in (0, 1).
pub fn bootstrap_mean_ci(x: &[f64], level: f64, resamples: usize, seed: u64) -> (f64, f64) {
    if x.is_empty() || resamples == 0 || !(level > 0.0 && level < 1.0) {
        return (f64::NAN, f64::NAN);
    }
    let means = (0..resamples).map(|r| resample_mean(x, seed, 0, r));
    percentile_interval(means.collect(), level)
}

/// Percentile bootstrap interval of mean(a) − mean(b): each arm resampled independently (a on
/// stream 0, b on stream 1), otherwise as [`bootstrap_mean_ci`]. (NaN, NaN) if either is empty.
pub fn bootstrap_diff_ci(
    a: &[f64],
    b: &[f64],
    level: f64,
    resamples: usize,
    seed: u64,
) -> (f64, f64) {
    if a.is_empty() || b.is_empty() || resamples == 0 || !(level > 0.0 && level < 1.0) {
        return (f64::NAN, f64::NAN);
    }
    let diffs = (0..resamples)
        .map(|r| resample_mean(a, seed, 0, r) - resample_mean(b, seed, 1, r))
        .collect();
    percentile_interval(diffs, level)
}

/// Paired t test of `a - b` over pairs `(a_i, b_i)` (the same seed in two arms): the mean
/// difference and the two-sided p-value `2 P(T_{n-1} > |t|)`, `t = mean(d) / (sd(d) / sqrt(n))`.
/// NaN p for fewer than 2 pairs; p = 1 (or 0) when every difference is equal and zero (or not).
pub fn paired_t(pairs: &[(f64, f64)]) -> (f64, f64) {
    let d: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
    let m = mean(&d);
    if d.len() < 2 {
        return (m, f64::NAN);
    }
    let se = sd(&d) / (d.len() as f64).sqrt();
    let p = if se == 0.0 {
        if m == 0.0 { 1.0 } else { 0.0 }
    } else {
        (2.0 * t_tail((m / se).abs(), (d.len() - 1) as f64)).min(1.0)
    };
    (m, p)
}

/// The best of several arms by mean score, with the uncertainty of that choice: `arms` `[K]`
/// score lists; every resample draws each arm's seeds with replacement (arm k on stream k) and
/// takes the arm of the highest resampled mean. Returns the observed best arm and `[resamples]`
/// the best arm of each resample (so the share of resamples that pick k, and a 95% interval
/// over an ordered grid, follow). `None` if any arm is empty.
pub fn bootstrap_best(arms: &[&[f64]], resamples: usize, seed: u64) -> Option<(usize, Vec<usize>)> {
    if arms.is_empty() || arms.iter().any(|a| a.is_empty()) {
        return None;
    }
    let argmax = |m: &[f64]| {
        (0..m.len())
            .max_by(|&i, &j| m[i].total_cmp(&m[j]).then(j.cmp(&i)))
            .unwrap_or(0)
    };
    let observed: Vec<f64> = arms.iter().map(|a| mean(a)).collect();
    let picks = (0..resamples)
        .map(|r| {
            let m: Vec<f64> = arms
                .iter()
                .enumerate()
                .map(|(k, a)| resample_mean(a, seed, k as u64, r))
                .collect();
            argmax(&m)
        })
        .collect();
    Some((argmax(&observed), picks))
}

/// One-sided Welch test of `mean(a) > mean(b)`: `p = P(T_df > t)` with the Welch statistic and
/// df of [`welch`]; the one-sided `(1 - alpha)` lower confidence bound of `mean(a) - mean(b)` is
/// `diff - t_{1-alpha, df} se`. With zero variance in both arms p is 0 (a > b), 1 otherwise, and
/// the bound is diff. NaN p and bound if an arm has fewer than 2 values.
pub fn welch_greater(a: &[f64], b: &[f64], alpha: f64) -> (f64, f64) {
    match welch_parts(a, b) {
        None => (f64::NAN, f64::NAN),
        Some((diff, 0.0, _)) => (if diff > 0.0 { 0.0 } else { 1.0 }, diff),
        Some((diff, se, df)) => (t_sf(diff / se, df), diff - t_quantile(1.0 - alpha, df) * se),
    }
}

/// The interior-optimum test of an ordered grid: does some interior arm beat both ends?
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InteriorTest {
    /// The interior arm tested (index into the grid): the one whose two one-sided tests give
    /// the smallest p.
    pub arm: usize,
    /// Its lead over both ends, `min(mean_m - mean_first, mean_m - mean_last)`.
    pub lead: f64,
    /// One-sided Welch p of `mean_m > mean_first`.
    pub p_first: f64,
    /// One-sided Welch p of `mean_m > mean_last`.
    pub p_last: f64,
    /// The one-sided 95% lower bound of the lead: the smaller of the two differences' bounds
    /// (the intersection-union test's dual interval, Berger & Hsu 1996).
    pub lower95: f64,
    /// The test's p-value: `min(1, (K - 2) max(p_first, p_last))`.
    pub p: f64,
}

/// The intersection-union test (Berger 1982) that an interior arm beats both ends of an ordered
/// grid, `arms` `[K]` (K >= 3, n_MCTS ascending). For interior arm m, H0_m: `mu_m <= mu_first`
/// or `mu_m <= mu_last`, rejected when both one-sided Welch tests reject: `p_m = max(p_first,
/// p_last)`, exact at level alpha at the least favourable null (one difference at 0, the other
/// large) with no multiplicity cost. With more than one interior arm the choice of m is paid by
/// Bonferroni over the K - 2 interior arms: `p = min(1, (K - 2) min_m p_m)`, which holds the level
/// whatever the other arms' means (for K = 3 it is the plain IUT; a primary question whose m was
/// chosen on other runs passes just the ends and m). `None` for fewer than 3 arms or an arm with
/// fewer than 2 values.
///
/// It replaces a max-type bootstrap centred on min(d_first, d_last), which took "every d = 0" for
/// the least favourable null; it is not (one difference at 0, the other large is), and that test's
/// size under such a null was 0.12 at a nominal 0.05 (this module's tests measure it).
pub fn interior_iut(arms: &[&[f64]]) -> Option<InteriorTest> {
    let k = arms.len();
    if k < 3 || arms.iter().any(|a| a.len() < 2) {
        return None;
    }
    let (first, last) = (arms[0], arms[k - 1]);
    let mut best: Option<InteriorTest> = None;
    for (m, arm) in arms.iter().enumerate().take(k - 1).skip(1) {
        let (p_first, lo_first) = welch_greater(arm, first, 0.05);
        let (p_last, lo_last) = welch_greater(arm, last, 0.05);
        let t = InteriorTest {
            arm: m,
            lead: (mean(arm) - mean(first)).min(mean(arm) - mean(last)),
            p_first,
            p_last,
            lower95: lo_first.min(lo_last),
            p: p_first.max(p_last),
        };
        if best.is_none_or(|b| t.p < b.p || (t.p == b.p && t.lead > b.lead)) {
            best = Some(t);
        }
    }
    best.map(|b| InteriorTest {
        p: ((k - 2) as f64 * b.p).min(1.0),
        ..b
    })
}

/// The power of [`interior_iut`] at level alpha by simulation: `sims` experiments with normal
/// arms of standard deviations `sds` `[K]` and sizes `ns` `[K]`, every mean 0 except arm
/// `planted`'s, `lead` (so the lead over both ends is `lead`); the share that rejects. Common
/// random numbers (`seed`): the same draws for every lead, so the power is monotone in it.
pub fn interior_power(
    sds: &[f64],
    ns: &[usize],
    planted: usize,
    lead: f64,
    alpha: f64,
    sims: usize,
    seed: u64,
) -> f64 {
    if sds.len() < 3 {
        return f64::NAN;
    }
    let means: Vec<f64> = (0..sds.len())
        .map(|j| if j == planted { lead } else { 0.0 })
        .collect();
    rejection_rate(&means, sds, ns, sims, seed, |arms, _| {
        interior_iut(arms).is_some_and(|t| t.p <= alpha)
    })
}

/// The share of `sims` simulated experiments that `reject` rejects: experiment r draws arm j as
/// `ns[j]` normal values of mean `means[j]` and sd `sds[j]` (stream (seed ^ r * 0x9e3779b9, j))
/// and calls `reject(arms, r)`. The size of a test under a null, or its power under an
/// alternative. NaN if the lengths differ or `sims` is 0.
pub fn rejection_rate(
    means: &[f64],
    sds: &[f64],
    ns: &[usize],
    sims: usize,
    seed: u64,
    mut reject: impl FnMut(&[&[f64]], usize) -> bool,
) -> f64 {
    if means.len() != sds.len() || sds.len() != ns.len() || sims == 0 {
        return f64::NAN;
    }
    let mut hits = 0usize;
    let mut arms: Vec<Vec<f64>> = ns.iter().map(|&n| vec![0.0; n]).collect();
    for r in 0..sims {
        for (j, arm) in arms.iter_mut().enumerate() {
            let mut g = rng::Stream::new(seed ^ (r as u64).wrapping_mul(0x9e37_79b9), j as u64);
            for x in arm.iter_mut() {
                *x = means[j] + sds[j] * g.normal();
            }
        }
        let refs: Vec<&[f64]> = arms.iter().map(Vec::as_slice).collect();
        if reject(&refs, r) {
            hits += 1;
        }
    }
    hits as f64 / sims as f64
}

/// The smallest lead of arm `planted` over both ends that [`interior_iut`] detects with
/// probability `power` at level alpha (see [`interior_power`] for the simulation), to 1% of the
/// largest sd: bisection over common random numbers. NaN if the inputs are not valid.
pub fn detectable_lead(
    sds: &[f64],
    ns: &[usize],
    planted: usize,
    alpha: f64,
    power: f64,
    sims: usize,
    seed: u64,
) -> f64 {
    let scale = sds.iter().copied().fold(0.0, f64::max);
    if !(scale.is_finite() && scale > 0.0 && power > 0.0 && power < 1.0) {
        return f64::NAN;
    }
    let ok = |lead: f64| interior_power(sds, ns, planted, lead, alpha, sims, seed) >= power;
    let (mut lo, mut hi) = (0.0, scale);
    while !ok(hi) {
        (lo, hi) = (hi, hi * 2.0);
        if hi > 1e6 * scale {
            return f64::NAN;
        }
    }
    while hi - lo > 0.01 * scale {
        let mid = 0.5 * (lo + hi);
        if ok(mid) { hi = mid } else { lo = mid }
    }
    hi
}

/// `candidate` against the best of `arms` chosen by mean, with the choice made inside every
/// resample (so the selection's optimism is in the interval): the effect
/// `mean(candidate) - max_k mean(arms_k)`, its 95% percentile bootstrap interval, and the
/// two-sided percentile bootstrap p-value `2 min(P*(effect* <= 0), P*(effect* >= 0))` (at least
/// `1 / resamples`). The candidate is resampled on stream `arms.len()`. `None` if any list is
/// empty.
pub fn against_best(
    candidate: &[f64],
    arms: &[&[f64]],
    resamples: usize,
    seed: u64,
) -> Option<(f64, (f64, f64), f64)> {
    if candidate.is_empty()
        || arms.is_empty()
        || arms.iter().any(|a| a.is_empty())
        || resamples == 0
    {
        return None;
    }
    let best = |m: Vec<f64>| m.into_iter().fold(f64::NEG_INFINITY, f64::max);
    let effect = mean(candidate) - best(arms.iter().map(|a| mean(a)).collect());
    let c = arms.len() as u64;
    let draws: Vec<f64> = (0..resamples)
        .map(|r| {
            let m = arms
                .iter()
                .enumerate()
                .map(|(k, a)| resample_mean(a, seed, k as u64, r))
                .collect();
            resample_mean(candidate, seed, c, r) - best(m)
        })
        .collect();
    let below = draws.iter().filter(|&&x| x <= 0.0).count() as f64 / resamples as f64;
    let above = draws.iter().filter(|&&x| x >= 0.0).count() as f64 / resamples as f64;
    let p = (2.0 * below.min(above)).clamp(1.0 / resamples as f64, 1.0);
    Some((effect, percentile_interval(draws, 0.95), p))
}

/// Power of a two-sided two-sample t test with `n` per arm at standardized effect d (Cohen's d)
/// and level α. The noncentral t of the statistic (noncentrality `δ = d·sqrt(n/2)`) is approximated
/// by the central t shifted by δ: `power ≈ 1 − T_df(t_crit − δ) + T_df(−t_crit − δ)`,
/// `df = 2n − 2`, `t_crit = t_{1−α/2, df}` (Cohen 1988, ch. 2). Against the exact noncentral t
/// (SciPy `nct`) it errs by up to 0.06 in power at n = 6 and 0.013 at n = 20 (α = 0.01, worst d;
/// less at larger α). NaN for n < 2 or α not in (0, 1).
pub fn power_two_sample(d: f64, n: usize, alpha: f64) -> f64 {
    if n < 2 || !(alpha > 0.0 && alpha < 1.0) {
        return f64::NAN;
    }
    let df = (2 * n - 2) as f64;
    let delta = d.abs() * (n as f64 / 2.0).sqrt();
    let tc = t_quantile(1.0 - 0.5 * alpha, df);
    t_sf(tc - delta, df) + student_t_cdf(-tc - delta, df)
}

/// Smallest n per arm (≥ 2) with `power_two_sample(d, n, alpha) ≥ power`, found by doubling and
/// bisection (the power is increasing in n). Equals the exact noncentral-t answer (SciPy `nct`,
/// as statsmodels' `TTestIndPower` rounded up: d = 0.8 → 26, 1.5 → 9, 2 → 6 at α 0.05, power 0.8)
/// or is off by one seed (66 of 531 cases over d ∈ [0.1, 3], α ∈ {.01, .05, .1}, power ∈ {.8,
/// .9, .95}). None if d is 0 or not finite, α or power is not in (0, 1), or more than 2³⁰ (about
/// 10⁹) per arm would be needed.
pub fn n_per_arm(effect_d: f64, alpha: f64, power: f64) -> Option<usize> {
    let valid = |v: f64| v > 0.0 && v < 1.0;
    if !(effect_d.is_finite() && effect_d != 0.0 && valid(alpha) && valid(power)) {
        return None;
    }
    let ok = |n: usize| power_two_sample(effect_d, n, alpha) >= power;
    if ok(2) {
        return Some(2);
    }
    let (mut lo, mut hi) = (2, 4);
    while !ok(hi) {
        if hi > 1_000_000_000 {
            return None;
        }
        (lo, hi) = (hi, hi * 2);
    }
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if ok(mid) { hi = mid } else { lo = mid }
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The superseded interior test (anti-conservative; kept here to measure its size beside
    /// [`interior_iut`]'s): a test that some interior arm of an ordered grid beats both ends,
    /// corrected for choosing the best interior arm. `arms` `[K]` (K >= 3) ordered along the grid (n_MCTS ascending). With
    /// `d_i = min(mean_i - mean_0, mean_i - mean_{K-1})` for interior i, the statistic is
    /// `T = max_i d_i`; H0: every `d_i <= 0` (no interior arm beats both ends). The null
    /// distribution is the single-step max-type bootstrap of Romano & Wolf (2005): each resample
    /// draws every arm's seeds with replacement and takes `max_i (d*_i - d_i)`, so the p-value
    /// `(1 + #{max_i (d*_i - d_i) >= T}) / (1 + resamples)` holds the family-wise level over the
    /// interior arms at the least favourable null (all d_i = 0). Returns (T, the interior arm that
    /// attains it, p); `None` for fewer than 3 arms or an empty arm.
    fn interior_optimum(arms: &[&[f64]], resamples: usize, seed: u64) -> Option<(f64, usize, f64)> {
        let k = arms.len();
        if k < 3 || arms.iter().any(|a| a.is_empty()) || resamples == 0 {
            return None;
        }
        let d = |m: &[f64]| -> Vec<f64> {
            (1..k - 1)
                .map(|i| (m[i] - m[0]).min(m[i] - m[k - 1]))
                .collect()
        };
        let observed = d(&arms.iter().map(|a| mean(a)).collect::<Vec<_>>());
        let (best, t) = observed
            .iter()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |acc, (i, &x)| if x > acc.1 { (i, x) } else { acc },
            );
        let exceed = (0..resamples)
            .filter(|&r| {
                let m: Vec<f64> = arms
                    .iter()
                    .enumerate()
                    .map(|(j, a)| resample_mean(a, seed, j as u64, r))
                    .collect();
                let stat = d(&m)
                    .iter()
                    .zip(&observed)
                    .map(|(x, o)| x - o)
                    .fold(f64::NEG_INFINITY, f64::max);
                stat >= t
            })
            .count();
        Some((t, best + 1, (1 + exceed) as f64 / (1 + resamples) as f64))
    }

    #[test]
    fn interior_optimum_finds_a_clear_peak_and_not_a_slope() {
        let lo = [1.0, 1.2, 0.8, 1.1, 0.9, 1.0, 1.05, 0.95];
        let peak = [3.0, 3.2, 2.8, 3.1, 2.9, 3.0, 3.05, 2.95];
        let hi = [1.5, 1.7, 1.3, 1.6, 1.4, 1.5, 1.55, 1.45];
        let (t, arm, p) = interior_optimum(&[&lo, &peak, &hi], 2000, 1).unwrap();
        assert_eq!(arm, 1);
        assert!((t - 1.5).abs() < 1e-9, "T = {t}");
        assert!(p < 0.01, "a clear interior peak: p = {p}");
        // A monotone grid: the interior arm is below the top end, so no interior optimum.
        let (t, _, p) = interior_optimum(&[&lo, &hi, &peak], 2000, 1).unwrap();
        assert!(t < 0.0 && p > 0.5, "T = {t}, p = {p}");
        assert!(interior_optimum(&[&lo, &hi], 100, 1).is_none());
    }

    #[test]
    fn paired_t_matches_a_hand_computation() {
        // d = [1, 2, 3]: mean 2, sd 1, t = 2 / (1 / sqrt 3) = 3.464, df 2: p = 0.0742 (scipy).
        let (m, p) = paired_t(&[(2.0, 1.0), (4.0, 2.0), (6.0, 3.0)]);
        assert_eq!(m, 2.0);
        assert!((p - 0.0742).abs() < 5e-4, "{p}");
        assert_eq!(paired_t(&[(1.0, 1.0), (2.0, 2.0)]).1, 1.0);
        assert!(paired_t(&[(1.0, 0.0)]).1.is_nan());
    }

    #[test]
    fn bootstrap_best_and_against_best() {
        let a = [1.0, 1.1, 0.9, 1.0];
        let b = [5.0, 5.1, 4.9, 5.0];
        let (best, picks) = bootstrap_best(&[&a, &b], 500, 3).unwrap();
        assert_eq!(best, 1);
        assert!(picks.iter().all(|&k| k == 1));
        let (eff, (lo, hi), p) = against_best(&a, &[&a, &b], 1000, 3).unwrap();
        assert!(
            (eff + 4.0).abs() < 1e-9 && hi < 0.0 && lo < hi && p <= 0.002,
            "{eff} {lo} {hi} {p}"
        );
        // Against itself and an equal arm: the selection makes the effect <= 0 in most resamples,
        // but the interval covers 0.
        let (_, (lo, hi), _) = against_best(&b, &[&b], 1000, 3).unwrap();
        assert!(lo <= 0.0 && hi >= 0.0);
    }

    /// CartPole at c_train / c_sim = 22 (docs/results/costmodel, cm-cartpole, 10 seeds per arm):
    /// the arms' means and sds along the grid n = 2, 4, 8, 16, 32, 64.
    const CP22_MEANS: [f64; 6] = [93.33, 130.75, 125.05, 99.00, 108.27, 97.02];
    const CP22_SDS: [f64; 6] = [66.59, 44.62, 44.82, 7.74, 34.21, 5.18];

    /// The interior test's size under the least favourable null built from real arms (issue 40):
    /// CartPole at r = 22 with the best interior arm's lead over the left end set to 0 (the left
    /// end raised to it) and its lead over the right end kept (33.7, large against its spread).
    /// The new test holds 0.05 within its Monte Carlo error over 4,000 simulated experiments; the
    /// superseded max-type bootstrap does not (its size is printed and asserted above 0.08, the
    /// defect on record). A planted interior lead of 2 sd over both ends is found most of the
    /// time.
    #[test]
    fn the_interior_test_holds_its_level_at_the_least_favourable_null_and_the_old_one_did_not() {
        let sims = 4000;
        let mc = |p: f64| (p * (1.0 - p) / sims as f64).sqrt();
        let mut null = CP22_MEANS;
        null[0] = null[1];
        let iut = |arms: &[&[f64]], _: usize| interior_iut(arms).is_some_and(|t| t.p <= 0.05);
        let seed = 0x5eed_0000;
        let size = rejection_rate(&null, &CP22_SDS, &[10; 6], sims, seed, iut);
        assert!(size <= 0.05 + 2.0 * mc(0.05), "new test's size {size}");
        // The plain IUT with m fixed (the primary questions' form: the ends and m only) is exact
        // at this null: its size is 0.05 within the Monte Carlo error, not far below.
        let three = [null[0], null[1], null[5]];
        let three_sds = [CP22_SDS[0], CP22_SDS[1], CP22_SDS[5]];
        let size3 = rejection_rate(&three, &three_sds, &[10; 3], sims, seed, iut);
        assert!(
            (size3 - 0.05).abs() <= 3.0 * mc(0.05),
            "fixed-m IUT's size {size3}"
        );
        let old = |arms: &[&[f64]], r: usize| {
            interior_optimum(arms, 400, r as u64).is_some_and(|(_, _, p)| p <= 0.05)
        };
        let old_size = rejection_rate(&null, &CP22_SDS, &[10; 6], 2000, seed, old);
        eprintln!(
            "size at the least favourable null: IUT {size:.4} (fixed m {size3:.4}), superseded bootstrap {old_size:.4}"
        );
        assert!(old_size > 0.08, "the superseded test's size {old_size}");
        // Power: the interior arm 2 pooled sd above both ends (the others at the ends' level).
        let pooled = (CP22_SDS.iter().map(|s| s * s).sum::<f64>() / 6.0).sqrt();
        let mut planted = [0.0; 6];
        planted[1] = 2.0 * pooled;
        let power = rejection_rate(&planted, &CP22_SDS, &[10; 6], 1000, seed, iut);
        assert!(power > 0.5, "power at a 2 sd lead {power}");
        // interior_power agrees with the same simulation's form, and the detectable lead is
        // where the power reaches 80%.
        let ns = [10; 6];
        let lead80 = detectable_lead(&CP22_SDS, &ns, 1, 0.05, 0.8, 400, 9);
        let at = interior_power(&CP22_SDS, &ns, 1, lead80, 0.05, 400, 9);
        let below = interior_power(&CP22_SDS, &ns, 1, lead80 - 0.02 * 66.59, 0.05, 400, 9);
        assert!(at >= 0.8 && below < 0.8, "{lead80}: {at} {below}");
    }

    #[test]
    fn the_iut_tests_each_end_one_sided_and_pays_for_choosing_m() {
        let lo = [1.0, 1.2, 0.8, 1.1, 0.9, 1.0, 1.05, 0.95];
        let peak = [3.0, 3.2, 2.8, 3.1, 2.9, 3.0, 3.05, 2.95];
        let hi = [1.5, 1.7, 1.3, 1.6, 1.4, 1.5, 1.55, 1.45];
        let t = interior_iut(&[&lo, &peak, &hi]).unwrap();
        assert_eq!(t.arm, 1);
        assert!((t.lead - 1.5).abs() < 1e-9, "{t:?}");
        // p is the larger one-sided p: the right end's (closer).
        let (p_hi, lo_hi) = welch_greater(&peak, &hi, 0.05);
        assert_eq!((t.p_last, t.p), (p_hi, p_hi));
        assert!(t.p < 1e-6 && t.lower95 == lo_hi.min(welch_greater(&peak, &lo, 0.05).1));
        // One-sided Welch: half the two-sided p in the claimed direction.
        let w = welch(&A, &B);
        let (p1, _) = welch_greater(&A, &B, 0.05);
        assert!(
            (p1 - w.p / 2.0).abs() < 1e-12
                && (welch_greater(&B, &A, 0.05).0 - (1.0 - w.p / 2.0)).abs() < 1e-12
        );
        // A monotone grid: no interior arm beats the top end.
        let t = interior_iut(&[&lo, &hi, &peak]).unwrap();
        assert!(t.lead < 0.0 && t.p > 0.5, "{t:?}");
        // Two interior arms: the smaller p is taken and doubled (Bonferroni over the choice).
        let t2 = interior_iut(&[&lo, &peak, &lo, &hi]).unwrap();
        let one = interior_iut(&[&lo, &peak, &hi]).unwrap();
        assert_eq!(t2.arm, 1);
        assert!(
            t2.p > 0.0
                && (t2.p - (2.0 * welch_greater(&peak, &hi, 0.05).0).min(1.0)).abs() < 1e-15
                && one.p <= t2.p
        );
        assert!(interior_iut(&[&lo, &hi]).is_none());
        assert!(interior_iut(&[&lo, &[1.0], &hi]).is_none());
    }

    // Reference values: SciPy 1.17 (`scipy.special.gammaln`, `betainc`, `scipy.stats.t`,
    // `ttest_ind(equal_var=False)`, `fisher_exact`; TOST as two one-sided `ttest_ind` calls).
    const A: [f64; 8] = [12.1, 14.3, 11.8, 13.5, 15.2, 12.9, 14.0, 13.3];
    const B: [f64; 7] = [10.4, 11.9, 12.2, 10.8, 11.5, 13.0, 10.1];
    const C: [f64; 6] = [12.6, 13.1, 13.9, 12.4, 13.8, 13.0];

    fn close(got: f64, want: f64, rel: f64) {
        let err = if want == 0.0 {
            got.abs()
        } else {
            ((got - want) / want).abs()
        };
        assert!(err <= rel, "got {got:.17e}, want {want:.17e} (rel {rel:e})");
    }

    fn assert_close_all(got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len());
        got.iter().zip(want).for_each(|(&g, &w)| close(g, w, 1e-15));
    }

    #[test]
    fn mean_and_sd() {
        close(mean(&A), 13.3875, 1e-15);
        close(sd(&A), 1.1293961724238815, 1e-13);
        assert!(mean(&[]).is_nan() && sd(&[]).is_nan() && sd(&[1.0]).is_nan());
        assert_eq!((mean(&[0.1; 7]), sd(&[0.1; 7])), (0.1, 0.0));
    }

    #[rustfmt::skip]
    const LN_GAMMA: [(f64, f64); 6] = [(0.5, 0.572_364_942_924_7), (10.0, 12.801827480081469),
        (0.1, 2.252712651734206), (100.3, 360.514_705_729_058_1), (1e-3, 6.907_178_885_383_853),
        (3.7, 1.428_072_326_665_388)];
    #[rustfmt::skip]
    const BETA_INC: [(f64, f64, f64, f64); 4] = [(2.0, 3.0, 0.4, 0.524_799_999_999_999_9),
        (0.5, 7.5, 0.1, 0.783_751_634_862_733_5), (50.0, 40.0, 0.6, 0.801_153_417_974_488_4),
        (1.5, 0.5, 0.999, 0.959_743_341_884_968_2)];

    #[test]
    fn special_functions() {
        for &(x, w) in &LN_GAMMA {
            close(ln_gamma(x), w, 1e-13);
        }
        for &(a, b, x, w) in &BETA_INC {
            close(beta_inc(a, b, x), w, 1e-12);
        }
        assert!(beta_inc(-1.0, 1.0, 0.5).is_nan() && beta_inc(1.0, 1.0, 1.5).is_nan());
        assert_eq!(ln_gamma(0.0), f64::INFINITY);
    }

    #[rustfmt::skip]
    const T_CDF: [(f64, f64, f64); 8] = [(0.5, 3.0, 0.674_276_017_575_924_5),
        (-2.1, 7.5, 0.035618535729039044), (4.0, 12.0, 0.999_119_151_877_802_5),
        (10.0, 5.0, 0.999_914_526_212_128_5), (1.3, 200.0, 0.902_451_405_345_571_9),
        (-30.0, 2.5, 0.00014553235457869768), (0.0, 4.0, 0.5), (2.0, 1e5, 0.9772485182712467)];
    #[rustfmt::skip]
    const T_QUANTILE: [(f64, f64, f64); 6] = [(0.975, 10.0, 2.228_138_851_986_274),
        (0.995, 3.7, 4.8692522532278275), (0.05, 25.0, -1.708_140_761_251_899),
        (0.9, 1.0, 3.0776835371752544), (0.5, 6.0, 0.0), (1e-8, 4.0, -131.59473694062356)];

    #[test]
    fn student_t() {
        for &(t, df, w) in &T_CDF {
            close(student_t_cdf(t, df), w, 1e-11);
        }
        for &(p, df, w) in &T_QUANTILE {
            close(t_quantile(p, df), w, 1e-11);
        }
        assert_eq!(
            (t_quantile(1.0, 3.0), student_t_cdf(f64::INFINITY, 3.0)),
            (f64::INFINITY, 1.0)
        );
        assert!(student_t_cdf(f64::NAN, 3.0).is_nan() && student_t_cdf(1.0, 0.0).is_nan());
        assert!(t_quantile(1.5, 3.0).is_nan() && t_quantile(0.3, -1.0).is_nan());
    }

    /// (a, b, [diff, t, df, p], [lo95, hi95, lo90, hi90]).
    type WelchCase<'a> = (&'a [f64], &'a [f64], [f64; 4], [f64; 4]);
    #[rustfmt::skip]
    const WELCH: [WelchCase<'static>; 3] = [
        (&A, &B, [1.9732142857142883, 3.519_066_640_092_333, 12.948812903545816, 0.003794620124511967],
         [0.761_363_432_062_042_8, 3.1850651393665337, 0.979_914_616_978_912_2, 2.966_513_954_449_664]),
        (&A, &C, [0.254_166_666_666_668_2, 0.539_576_768_401_247_7, 11.16018238882535, 0.600_088_995_230_678_3],
         [-0.780_790_775_301_721_8, 1.2891241086350582, -0.590_671_923_560_132_2, 1.0990052568934687]),
        (&B, &[1.0, 2.0],
         [9.914_285_714_285_713, 15.57945124812411, 2.4660377179490114, 0.0015893198019591508],
         [7.6169130560177845, 12.211658372553641, 8.274_766_456_640_476, 11.553_804_971_930_95]),
    ];

    #[test]
    fn welch_test_and_interval() {
        for (a, b, w, ci) in WELCH {
            let r = welch(a, b);
            let ((l95, h95), (l90, h90)) = (welch_ci(a, b, 0.95), welch_ci(a, b, 0.9));
            for (g, w) in [r.diff, r.t, r.df].into_iter().zip(w) {
                close(g, w, 1e-12);
            }
            close(r.p, w[3], 1e-10);
            for (g, w) in [l95, h95, l90, h90].into_iter().zip(ci) {
                close(g, w, 1e-11);
            }
        }
        let same = welch(&[0.1; 3], &[0.1; 5]);
        assert_eq!((same.t, same.p), (0.0, 1.0));
        let apart = welch(&[1.0; 3], &[2.0; 4]);
        assert_eq!((apart.t, apart.p), (f64::NEG_INFINITY, 0.0));
        assert_eq!(welch_ci(&[1.0; 3], &[2.0; 4], 0.95), (-1.0, -1.0));
        let short = welch(&A, &[1.0]);
        assert!(short.p.is_nan() && short.t.is_nan() && short.df.is_nan());
        assert!(welch(&[], &[]).diff.is_nan() && welch_ci(&A, &B, 1.0).0.is_nan());
    }

    #[test]
    fn tost_equivalence() {
        let ci90 = (-0.590_671_923_560_132_2, 1.0990052568934687);
        #[rustfmt::skip]
        let cases = [(0.5, 0.305_975_460_379_101_1, false), (1.0, 0.070_624_687_530_183_04, false),
            (2.0, 0.0016906651283271664, true)];
        for (margin, p, eq) in cases {
            let r = tost(&A, &C, margin);
            close(r.p, p, 1e-10);
            close(r.diff, 0.254_166_666_666_668_2, 1e-12);
            close(r.ci90.0, ci90.0, 1e-11);
            close(r.ci90.1, ci90.1, 1e-11);
            assert_eq!(r.equivalent, eq);
            assert_eq!(r.equivalent, -margin < r.ci90.0 && r.ci90.1 < margin);
        }
        assert_eq!(tost(&[1.0; 3], &[1.2; 3], 0.5).p, 0.0);
        assert_eq!(tost(&[1.0; 3], &[2.0; 3], 0.5).p, 1.0);
        assert!(tost(&A, &[], 1.0).p.is_nan() && !tost(&A, &C, f64::NAN).equivalent);
    }

    #[test]
    fn holm_adjustment() {
        // Sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, max(0.04·1, 0.06) = 0.06.
        let adj = holm(&[0.01, 0.04, 0.03, 0.005]);
        assert_close_all(&adj, &[0.03, 0.06, 0.06, 0.02]);
        // 0.3·3 = 0.9; 0.5·2 capped at 1; 0.9·1 raised to 1 by monotonicity.
        let adj = holm(&[0.5, 0.3, 0.9]);
        assert_close_all(&adj, &[1.0, 0.9, 1.0]);
        let adj = holm(&[0.01, f64::NAN, 0.02]);
        assert!(adj[1].is_nan());
        close(adj[0], 0.03, 1e-15);
        close(adj[2], 0.04, 1e-15);
        assert!(holm(&[]).is_empty());
    }

    /// (a_succ, a_n, b_succ, b_n, p). (2, 30, 0, 4), (0, 10, 3, 3) and (12, 40, 5, 45) are
    /// asymmetric tables where only one tail (or nothing beyond the observed table) counts; from
    /// (3, 11, 18, 31) on, the observed table ties exactly with a table in the other tail (equal
    /// hypergeometric probabilities, unequal arms), which must count (the 1 + 1e-7 tolerance
    /// guards it against rounding in the log-factorials).
    #[rustfmt::skip]
    const FISHER: [(u64, u64, u64, u64, f64); 16] = [(3, 10, 7, 10, 0.1788954079975752),
        (1, 10, 9, 12, 0.0036913550845439386), (0, 5, 5, 5, 0.007_936_507_936_507_938),
        (20, 50, 35, 60, 0.084_353_506_877_441_06), (2, 30, 0, 4, 1.0),
        (0, 10, 3, 3, 0.0034965034965034965), (12, 40, 5, 45, 0.05513395504528211),
        (50, 100, 50, 100, 1.0), (3, 11, 18, 31, 0.158_916_890_624_207_7),
        (9, 22, 21, 38, 0.42197538101990234), (6, 30, 28, 38, 2.1461345527532113e-05),
        (10, 29, 21, 33, 0.040865046367722736), (13, 28, 16, 30, 0.793_037_803_987_702_5),
        (1, 9, 6, 12, 0.15882352941176472), (0, 3, 6, 14, 0.514_705_882_352_941_1),
        (1, 3, 10, 14, 0.514_705_882_352_941_1)];

    #[test]
    fn fisher() {
        for &(s1, n1, s2, n2, w) in &FISHER {
            close(fisher_exact(s1, n1, s2, n2), w, 1e-10);
        }
        assert!(fisher_exact(4, 3, 1, 2).is_nan() && fisher_exact(0, u64::MAX, 0, 2).is_nan());
        assert_eq!(fisher_exact(0, 0, 0, 0), 1.0);
    }

    #[test]
    fn sample_size() {
        // Shifted-central-t power, computed in SciPy with the same formula.
        #[rustfmt::skip]
        let power = [(0.8, 26, 0.05, 0.807_363_982_323_02), (1.5, 8, 0.05, 0.796_658_820_397_970_1),
            (0.5, 64, 0.01, 0.584_170_367_552_941_5), (2.0, 3, 0.05, 0.38324855174654043)];
        for &(d, n, a, w) in &power {
            close(power_two_sample(d, n, a), w, 1e-10);
        }
        #[rustfmt::skip]
        let n = [(0.8, 0.05, 0.8, 26), (1.5, 0.05, 0.8, 9), (2.0, 0.05, 0.8, 6),
            (-0.5, 0.05, 0.8, 64), (0.2, 0.05, 0.9, 527), (1.0, 0.01, 0.95, 38),
            (3.0, 0.05, 0.8, 4), (10.0, 0.05, 0.8, 2)];
        for (d, alpha, pw, want) in n {
            assert_eq!(n_per_arm(d, alpha, pw), Some(want), "d {d}");
        }
        assert!(power_two_sample(1.0, 1, 0.05).is_nan());
        for (d, alpha, pw) in [
            (0.0, 0.05, 0.8),
            (0.5, 1.5, 0.8),
            (f64::NAN, 0.05, 0.8),
            (1e-9, 0.05, 0.8),
        ] {
            assert_eq!(n_per_arm(d, alpha, pw), None);
        }
    }

    #[test]
    fn bootstrap() {
        let mut s = rng::Stream::new(7, 0);
        let big: Vec<f64> = (0..2000).map(|_| 3.0 + s.normal()).collect();
        let small = &big[..20];
        let (lo, hi) = bootstrap_mean_ci(small, 0.95, 2000, 1);
        assert!(lo < mean(small) && mean(small) < hi, "{lo} {hi}");
        // sd/sqrt(n) ≈ 1/sqrt(20), so the 95% interval is about 2·1.96·0.224 ≈ 0.88 wide.
        assert!((hi - lo) > 0.6 && (hi - lo) < 1.2, "{}", hi - lo);
        let (blo, bhi) = bootstrap_mean_ci(&big, 0.95, 2000, 1);
        assert!(blo < mean(&big) && mean(&big) < bhi);
        assert!(
            (bhi - blo) < 0.4 * (hi - lo),
            "{} vs {}",
            bhi - blo,
            hi - lo
        );
        let ci = |seed| bootstrap_mean_ci(small, 0.95, 500, seed);
        assert!(ci(9) == ci(9) && ci(9) != ci(8));
        assert_eq!(bootstrap_mean_ci(&[2.5; 4], 0.9, 100, 0), (2.5, 2.5));
        let (dlo, dhi) = bootstrap_diff_ci(&A, &B, 0.95, 4000, 3);
        let d = mean(&A) - mean(&B);
        assert!(0.0 < dlo && dlo < d && d < dhi, "{dlo} {dhi}");
        let dci = |seed| bootstrap_diff_ci(&A, &B, 0.95, 300, seed);
        assert!(dci(3) == dci(3) && dci(3) != dci(4));
        assert!(bootstrap_mean_ci(&[], 0.95, 100, 0).0.is_nan());
        assert!(bootstrap_mean_ci(&A, 0.95, 0, 0).1.is_nan());
        assert!(bootstrap_mean_ci(&A, f64::NAN, 10, 0).1.is_nan());
        assert!(bootstrap_diff_ci(&A, &[], 0.95, 100, 0).0.is_nan());
        assert!(bootstrap_mean_ci(&[1.0, f64::NAN], 0.95, 100, 0).0.is_nan());
    }
}
