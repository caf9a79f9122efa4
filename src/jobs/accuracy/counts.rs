//! Counting real states outside a model's boxes, with exact (Clopper–Pearson) 95 % intervals,
//! and the HDF5 log of a measurement.
//!
//! Which states count: steps `1..=min(length_i, H)` of every rollout `i` (`H` the symbolic
//! rollout's horizon). Step 0 is S0 itself, not a model prediction. A diverged rollout's last
//! state (not meaningful, see `rollout::Batch`) is left out. A coordinate of a state is one
//! trial: the per-dimension rate is the paper's "percentage of states" read per coordinate, and
//! the overall rate counts a *state* as inaccurate when any coordinate is outside (the stricter
//! reading, also reported per coordinate-sample).

use crate::absint::IntervalBox;
use crate::io::{AtomicOutput, IoError};
use crate::rollout::hdf5_log::{h5err, put_data, put_scalar, put_str};
use crate::rollout::Batch;
use crate::verify::tvlg::TvlgRollout;

use super::tightness::Tightness;

/// Counts of states outside the boxes.
#[derive(Debug, Clone, PartialEq)]
pub struct AccuracyCounts {
    /// States checked (each with all its coordinates).
    pub states: u64,
    /// States with at least one coordinate outside its box.
    pub states_outside: u64,
    /// Per step `t = 0..=H`: states checked and states outside (step 0 is always 0).
    pub per_step_total: Vec<u64>,
    pub per_step_outside: Vec<u64>,
    /// Per coordinate: samples outside (out of `states`).
    pub per_dim_outside: Vec<u64>,
}

impl AccuracyCounts {
    /// Coordinate-samples outside over all coordinate-samples.
    pub fn coordinate_rate(&self) -> (u64, u64) {
        (
            self.per_dim_outside.iter().sum(),
            self.states * self.per_dim_outside.len() as u64,
        )
    }
}

/// Counts the states of `batch` outside `boxes[t]` (see the module docs).
pub fn count_outside(batch: &Batch, boxes: &[IntervalBox]) -> AccuracyCounts {
    let h = boxes.len().saturating_sub(1);
    let n = batch.state_dim;
    let mut c = AccuracyCounts {
        states: 0,
        states_outside: 0,
        per_step_total: vec![0; h + 1],
        per_step_outside: vec![0; h + 1],
        per_dim_outside: vec![0; n],
    };
    for i in 0..batch.n {
        let len = if batch.diverged[i] {
            batch.lengths[i].saturating_sub(1)
        } else {
            batch.lengths[i]
        };
        for (t, b) in boxes.iter().enumerate().take(len.min(h) + 1).skip(1) {
            let s = batch.state(i, t);
            let mut out = false;
            for (j, x) in s.iter().enumerate() {
                // A NaN state counts as outside.
                let inside = *x >= b.lower[j] && *x <= b.upper[j];
                if !inside {
                    c.per_dim_outside[j] += 1;
                    out = true;
                }
            }
            c.states += 1;
            c.per_step_total[t] += 1;
            if out {
                c.states_outside += 1;
                c.per_step_outside[t] += 1;
            }
        }
    }
    c
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, 9 terms; ~1e-15 relative).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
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
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    let tiny = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < tiny {
        d = tiny;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..500 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        d = if d.abs() < tiny { tiny } else { d };
        c = 1.0 + aa / c;
        c = if c.abs() < tiny { tiny } else { c };
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The rates of [`AccuracyCounts`] as a measurement reports them: the states outside their box
/// and the coordinate-samples outside theirs, each in percent with its 95 % Clopper–Pearson
/// interval.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Rates {
    pub states: u64,
    pub states_outside: u64,
    pub percent_outside: f64,
    pub percent_outside_ci_low: f64,
    pub percent_outside_ci_high: f64,
    pub coordinate_samples: u64,
    pub coordinate_samples_outside: u64,
    pub percent_coordinates_outside: f64,
    pub percent_coordinates_outside_ci_low: f64,
    pub percent_coordinates_outside_ci_high: f64,
}

impl Rates {
    pub fn of(c: &AccuracyCounts) -> Rates {
        let (p, lo, hi) = percent(c.states_outside, c.states);
        let (k, n) = c.coordinate_rate();
        let (cp, clo, chi) = percent(k, n);
        Rates {
            states: c.states,
            states_outside: c.states_outside,
            percent_outside: p,
            percent_outside_ci_low: lo,
            percent_outside_ci_high: hi,
            coordinate_samples: n,
            coordinate_samples_outside: k,
            percent_coordinates_outside: cp,
            percent_coordinates_outside_ci_low: clo,
            percent_coordinates_outside_ci_high: chi,
        }
    }
}

/// `k / n` in percent, with the bounds of its 95 % Clopper–Pearson interval in percent.
pub fn percent(k: u64, n: u64) -> (f64, f64, f64) {
    let (lo, hi) = clopper_pearson(k, n, 0.95);
    let rate = if n == 0 { 0.0 } else { k as f64 / n as f64 };
    (100.0 * rate, 100.0 * lo, 100.0 * hi)
}

/// The regularized incomplete beta function `I_x(a, b)`.
pub fn beta_cdf(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    if x < (a + 1.0) / (a + b + 2.0) {
        ln_front.exp() * beta_cf(a, b, x) / a
    } else {
        1.0 - ln_front.exp() * beta_cf(b, a, 1.0 - x) / b
    }
}

/// The `p`-quantile of Beta(a, b), by bisection on [`beta_cdf`] (to 1e-15 absolute).
pub fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if beta_cdf(mid, a, b) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-15 {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The exact (Clopper–Pearson) two-sided interval for a binomial rate with `k` successes in `n`
/// trials at confidence `confidence` (0.95 for 95 %). `(0, 1)` when `n = 0`.
pub fn clopper_pearson(k: u64, n: u64, confidence: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let alpha = 1.0 - confidence;
    let (k, n) = (k as f64, n as f64);
    let lo = if k == 0.0 {
        0.0
    } else {
        beta_quantile(alpha / 2.0, k, n - k + 1.0)
    };
    let hi = if k == n {
        1.0
    } else {
        beta_quantile(1.0 - alpha / 2.0, k + 1.0, n - k)
    };
    (lo, hi)
}

/// What the accuracy log records about its inputs.
#[derive(Debug, Clone)]
pub struct AccuracyMeta {
    pub benchmark: String,
    pub policy_file: String,
    pub model_file: String,
    pub state_coords: Vec<String>,
    pub fit_rollouts: usize,
}

/// Writes the real states, the per-step bounds (widened and of the means alone, and `σ_t`), and
/// the counts to `out`, then renames it into place.
pub fn write_log(
    out: AtomicOutput,
    batch: &Batch,
    rollout: &TvlgRollout,
    counts: &AccuracyCounts,
    tightness: &Tightness,
    meta: &AccuracyMeta,
) -> Result<(), IoError> {
    let target = out.target().to_path_buf();
    let path = target.as_path();
    {
        let file = hdf5::File::create(out.temp_path()).map_err(h5err(path))?;
        let (n, t, d) = (batch.n, batch.horizon, batch.state_dim);
        put_data(&file, "states", &[n, t + 1, d], &batch.states, path)?;
        let lengths: Vec<u64> = batch.lengths.iter().map(|&l| l as u64).collect();
        put_data(&file, "lengths", &[n], &lengths, path)?;
        let diverged: Vec<u8> = batch.diverged.iter().map(|&b| u8::from(b)).collect();
        put_data(&file, "diverged", &[n], &diverged, path)?;
        let h = rollout.boxes.len();
        let flat = |f: &dyn Fn(usize) -> Vec<f64>| -> Vec<f64> { (0..h).flat_map(f).collect() };
        put_data(
            &file,
            "lower",
            &[h, d],
            &flat(&|s| rollout.boxes[s].lower.iter().copied().collect()),
            path,
        )?;
        put_data(
            &file,
            "upper",
            &[h, d],
            &flat(&|s| rollout.boxes[s].upper.iter().copied().collect()),
            path,
        )?;
        put_data(
            &file,
            "mean_lower",
            &[h, d],
            &flat(&|s| rollout.mean_boxes[s].lower.iter().copied().collect()),
            path,
        )?;
        put_data(
            &file,
            "mean_upper",
            &[h, d],
            &flat(&|s| rollout.mean_boxes[s].upper.iter().copied().collect()),
            path,
        )?;
        put_data(
            &file,
            "std",
            &[h, d],
            &flat(&|s| rollout.std[s].iter().copied().collect()),
            path,
        )?;
        put_data(&file, "per_step_total", &[h], &counts.per_step_total, path)?;
        put_data(
            &file,
            "per_step_outside",
            &[h],
            &counts.per_step_outside,
            path,
        )?;
        put_data(
            &file,
            "per_dim_outside",
            &[d],
            &counts.per_dim_outside,
            path,
        )?;
        let rows = |m: &[Vec<f64>]| -> Vec<f64> { m.iter().flatten().copied().collect() };
        put_data(&file, "tightness", &[h, d], &rows(&tightness.ratio), path)?;
        put_data(
            &file,
            "spread_low",
            &[h, d],
            &rows(&tightness.spread_low),
            path,
        )?;
        put_data(
            &file,
            "spread_high",
            &[h, d],
            &rows(&tightness.spread_high),
            path,
        )?;
        let nan = f64::NAN;
        put_scalar(
            &file,
            "tightness_median",
            tightness.overall.median.unwrap_or(nan),
            path,
        )?;
        put_scalar(
            &file,
            "tightness_p90",
            tightness.overall.p90.unwrap_or(nan),
            path,
        )?;
        put_scalar(&file, "coverage", rollout.coverage, path)?;
        put_scalar(&file, "states_checked", counts.states as f64, path)?;
        put_scalar(&file, "states_outside", counts.states_outside as f64, path)?;
        put_scalar(&file, "fit_rollouts", meta.fit_rollouts as f64, path)?;
        put_str(&file, "semantics", &rollout.semantics(), path)?;
        put_str(&file, "benchmark", &meta.benchmark, path)?;
        put_str(&file, "policy_file", &meta.policy_file, path)?;
        put_str(&file, "model_file", &meta.model_file, path)?;
        put_str(&file, "state_coords", &meta.state_coords.join("\n"), path)?;
    }
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::Vector;

    #[test]
    fn clopper_pearson_matches_published_values() {
        // 5 of 10: [0.18709, 0.81291] (e.g. R's binom.test).
        let (lo, hi) = clopper_pearson(5, 10, 0.95);
        assert!(
            (lo - 0.187_086_3).abs() < 1e-6 && (hi - 0.812_913_7).abs() < 1e-6,
            "{lo} {hi}"
        );
        // 0 of n: upper = 1 − (α/2)^(1/n).
        let (lo, hi) = clopper_pearson(0, 1000, 0.95);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(1e-3))).abs() < 1e-9, "{hi}");
        // n of n: lower = (α/2)^(1/n).
        let (lo, hi) = clopper_pearson(20, 20, 0.95);
        assert!((lo - 0.025f64.powf(1.0 / 20.0)).abs() < 1e-9 && hi == 1.0);
    }

    #[test]
    fn beta_cdf_of_uniform_and_symmetric_cases() {
        assert!((beta_cdf(0.3, 1.0, 1.0) - 0.3).abs() < 1e-12);
        assert!((beta_cdf(0.5, 7.0, 7.0) - 0.5).abs() < 1e-12);
        // I_x(a, 1) = x^a.
        assert!((beta_cdf(0.7, 3.5, 1.0) - 0.7f64.powf(3.5)).abs() < 1e-12);
    }

    #[test]
    fn counting_skips_step_zero_and_diverged_last_states() {
        let boxes: Vec<IntervalBox> = (0..4)
            .map(|_| IntervalBox {
                lower: Vector::from_element(1, -1.0),
                upper: Vector::from_element(1, 1.0),
            })
            .collect();
        let batch = Batch {
            task: "t".into(),
            n: 2,
            horizon: 3,
            seed: 0,
            state_dim: 1,
            obs_dim: 1,
            act_dim: 1,
            // rollout 0: 5 (outside, step 0), 0, 2 (outside), 0; rollout 1 diverged at step 2.
            states: vec![5.0, 0.0, 2.0, 0.0, 0.0, 0.5, 9.0, 0.0],
            observations: vec![0.0; 8],
            actions: vec![0.0; 6],
            rewards: vec![0.0; 6],
            lengths: vec![3, 2],
            terminated: vec![false, false],
            diverged: vec![false, true],
        };
        let c = count_outside(&batch, &boxes);
        assert_eq!(c.states, 4);
        assert_eq!(c.states_outside, 1);
        assert_eq!(c.per_step_outside, vec![0, 0, 1, 0]);
        assert_eq!(c.per_step_total, vec![0, 2, 1, 1]);
    }
}
