//! How tight a model's boxes are around the real states: a share of states outside alone
//! rewards wide boxes (a box of ±8 m around a fingertip that stays within ±0.1 m has nothing
//! outside), so a measurement also reports, per step `t` and coordinate `j`, the **tightness
//! ratio**
//!
//! ```text
//! r_tj = (upper_tj − lower_tj) / (q_0.999(x_tj) − q_0.001(x_tj))
//! ```
//!
//! the width of the model's box over the width of the real states' spread, their empirical
//! [0.1 %, 99.9 %] quantile range (linear interpolation between order statistics, numpy's
//! default `quantile` method). The states are the ones [`super::count_outside`] checks (steps
//! `1..=H`, a diverged rollout's last state left out, non-finite values left out). A step
//! enters only with at least [`MIN_STATES`] real states; a pair whose spread is zero (or not
//! finite) has no ratio and is counted as degenerate.
//!
//! A model whose box at coverage `n` is the real distribution's `mean ± n·σ` of a Gaussian gives
//! `r = 2n / (2·3.090) = n / 3.090`: 1.62 at n = 5. With fewer than 1000 states per step the
//! quantile range comes closer to the sample range, which underestimates the 99.8 % range (for
//! 50 Gaussian states the expected range is about 4.5 σ instead of 6.2 σ), so few rollouts make
//! the ratio larger, never smaller: the report errs towards calling a model loose.
//!
//! Reported over all pairs and per coordinate: the median and the 90th percentile (same
//! interpolation).

use serde::Serialize;

use crate::absint::IntervalBox;
use crate::rollout::Batch;

/// The lower and upper quantile levels of the real states' spread.
pub const SPREAD_QUANTILES: (f64, f64) = (0.001, 0.999);

/// Steps with fewer real states than this have no tightness ratio (their quantiles are noise).
pub const MIN_STATES: usize = 20;

/// The median and the 90th percentile of a set of tightness ratios (`None`: no ratios).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RatioStats {
    pub median: Option<f64>,
    pub p90: Option<f64>,
    /// Ratios the statistics are over.
    pub pairs: usize,
}

/// One coordinate's tightness over the steps.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CoordinateTightness {
    pub coord: String,
    #[serde(flatten)]
    pub stats: RatioStats,
}

/// The tightness of a model's boxes (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Tightness {
    /// Per step `t = 0..=H`: the real states' spread per coordinate (`NaN` where the step has no
    /// ratio), and the ratio per coordinate (`NaN` where none).
    pub spread_low: Vec<Vec<f64>>,
    pub spread_high: Vec<Vec<f64>>,
    pub ratio: Vec<Vec<f64>>,
    /// Over every (step, coordinate) pair with a ratio.
    pub overall: RatioStats,
    /// Per coordinate, over its steps.
    pub per_coordinate: Vec<RatioStats>,
    /// Steps `1..=H` left out for having fewer than [`MIN_STATES`] real states.
    pub steps_too_few_states: usize,
    /// Pairs of the steps kept whose real spread is zero or not finite.
    pub degenerate_pairs: usize,
}

/// The `p`-quantile of sorted finite values, by linear interpolation between order statistics
/// (Hyndman–Fan type 7, numpy's default). `None` for no values.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

fn stats(mut ratios: Vec<f64>) -> RatioStats {
    ratios.sort_by(f64::total_cmp);
    RatioStats {
        median: quantile_sorted(&ratios, 0.5),
        p90: quantile_sorted(&ratios, 0.9),
        pairs: ratios.len(),
    }
}

/// The tightness of `boxes` around the states of `batch` (see the module docs).
pub fn tightness(batch: &Batch, boxes: &[IntervalBox]) -> Tightness {
    let h = boxes.len().saturating_sub(1);
    let d = batch.state_dim;
    // Per step, per coordinate: the real values.
    let mut values: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); d]; h + 1];
    for i in 0..batch.n {
        let len = if batch.diverged[i] {
            batch.lengths[i].saturating_sub(1)
        } else {
            batch.lengths[i]
        };
        for (t, step) in values.iter_mut().enumerate().take(len.min(h) + 1).skip(1) {
            for (j, x) in batch.state(i, t).iter().enumerate() {
                if x.is_finite() {
                    step[j].push(*x);
                }
            }
        }
    }
    let nan = vec![vec![f64::NAN; d]; h + 1];
    let (mut spread_low, mut spread_high, mut ratio) = (nan.clone(), nan.clone(), nan);
    let mut all = Vec::new();
    let mut per_coordinate: Vec<Vec<f64>> = vec![Vec::new(); d];
    let (mut steps_too_few_states, mut degenerate_pairs) = (0, 0);
    for t in 1..=h {
        let states = values[t].iter().map(Vec::len).max().unwrap_or(0);
        if states < MIN_STATES {
            steps_too_few_states += 1;
            continue;
        }
        for j in 0..d {
            let v = &mut values[t][j];
            v.sort_by(f64::total_cmp);
            let (Some(lo), Some(hi)) = (
                quantile_sorted(v, SPREAD_QUANTILES.0),
                quantile_sorted(v, SPREAD_QUANTILES.1),
            ) else {
                degenerate_pairs += 1;
                continue;
            };
            spread_low[t][j] = lo;
            spread_high[t][j] = hi;
            let spread = hi - lo;
            let width = boxes[t].upper[j] - boxes[t].lower[j];
            if !(spread > 0.0 && spread.is_finite()) || width.is_nan() {
                degenerate_pairs += 1;
                continue;
            }
            let r = width / spread;
            ratio[t][j] = r;
            all.push(r);
            per_coordinate[j].push(r);
        }
    }
    Tightness {
        spread_low,
        spread_high,
        ratio,
        overall: stats(all),
        per_coordinate: per_coordinate.into_iter().map(stats).collect(),
        steps_too_few_states,
        degenerate_pairs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::Vector;

    /// `n` rollouts of 2 steps over 2 coordinates; coordinate 0 at step t of rollout i is
    /// `i / (n − 1)` (evenly spread over [0, 1]), coordinate 1 is `t` for every rollout.
    fn batch(n: usize) -> Batch {
        let (h, d) = (2, 2);
        let mut states = Vec::new();
        for i in 0..n {
            for t in 0..=h {
                states.push(i as f64 / (n - 1) as f64);
                states.push(t as f64);
            }
        }
        Batch {
            task: "t".into(),
            n,
            horizon: h,
            seed: 0,
            state_dim: d,
            obs_dim: d,
            act_dim: 1,
            states,
            observations: vec![0.0; n * (h + 1) * d],
            actions: vec![0.0; n * h],
            rewards: vec![0.0; n * h],
            lengths: vec![h; n],
            terminated: vec![false; n],
            diverged: vec![false; n],
        }
    }

    fn boxes(lo: f64, hi: f64) -> Vec<IntervalBox> {
        (0..3)
            .map(|_| IntervalBox {
                lower: Vector::from_element(2, lo),
                upper: Vector::from_element(2, hi),
            })
            .collect()
    }

    #[test]
    fn quantiles_interpolate_between_order_statistics_as_numpy_does() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile_sorted(&v, 0.5), Some(3.0));
        assert_eq!(quantile_sorted(&v, 0.9), Some(4.6));
        assert_eq!(quantile_sorted(&v, 0.0), Some(1.0));
        assert_eq!(quantile_sorted(&v, 1.0), Some(5.0));
        assert_eq!(quantile_sorted(&[], 0.5), None);
    }

    #[test]
    fn boxes_as_wide_as_the_real_spread_give_one_and_twice_as_wide_give_two() {
        // 1001 states evenly over [0, 1]: the quantile range is [0.001, 0.999], width 0.998.
        let b = batch(1001);
        let exact = tightness(&b, &boxes(0.001, 0.999));
        // Coordinate 1 is the same in every rollout: no spread, no ratio.
        assert_eq!(exact.degenerate_pairs, 2);
        assert_eq!(exact.steps_too_few_states, 0);
        assert_eq!(exact.overall.pairs, 2);
        let close = |x: Option<f64>, want: f64| (x.unwrap() - want).abs() < 1e-9;
        assert!(close(exact.overall.median, 1.0), "{:?}", exact.overall);
        assert!(close(exact.overall.p90, 1.0), "{:?}", exact.overall);
        assert!(close(exact.per_coordinate[0].median, 1.0));
        assert_eq!(exact.per_coordinate[1].median, None);
        let doubled = tightness(&b, &boxes(0.001 - 0.499, 0.999 + 0.499));
        assert!(close(doubled.overall.median, 2.0), "{:?}", doubled.overall);
        assert!(close(doubled.overall.p90, 2.0), "{:?}", doubled.overall);
        assert!((doubled.ratio[1][0] - 2.0).abs() < 1e-9 && doubled.ratio[1][1].is_nan());
    }

    #[test]
    fn steps_with_too_few_real_states_have_no_ratio() {
        let t = tightness(&batch(MIN_STATES - 1), &boxes(0.0, 1.0));
        assert_eq!(t.steps_too_few_states, 2);
        assert_eq!(t.overall.pairs, 0);
        assert_eq!(t.overall.median, None);
    }

    #[test]
    fn a_gaussian_models_five_sigma_box_is_about_one_point_six_wide() {
        // 20 000 standard normal states per step (inverse CDF at evenly spaced levels).
        let n = 20_000;
        let mut b = batch(n);
        for i in 0..n {
            let z = probit((i as f64 + 0.5) / n as f64);
            for t in 0..=2 {
                b.states[(i * 3 + t) * 2] = z;
            }
        }
        let t = tightness(&b, &boxes(-5.0, 5.0));
        let r = t.overall.median.unwrap();
        assert!((r - 5.0 / 3.090_232).abs() < 0.01, "{r}");
    }

    /// The standard normal quantile (Acklam's rational approximation, ~1e-9).
    fn probit(p: f64) -> f64 {
        const A: [f64; 6] = [
            -3.969_683_028_665_376e1,
            2.209_460_984_245_205e2,
            -2.759_285_104_469_687e2,
            1.383_577_518_672_69e2,
            -3.066_479_806_614_716e1,
            2.506_628_277_459_239,
        ];
        const B: [f64; 5] = [
            -5.447_609_879_822_406e1,
            1.615_858_368_580_409e2,
            -1.556_989_798_598_866e2,
            6.680_131_188_771_972e1,
            -1.328_068_155_288_572e1,
        ];
        const C: [f64; 6] = [
            -7.784_894_002_430_293e-3,
            -3.223_964_580_411_365e-1,
            -2.400_758_277_161_838,
            -2.549_732_539_343_734,
            4.374_664_141_464_968,
            2.938_163_982_698_783,
        ];
        const D: [f64; 4] = [
            7.784_695_709_041_462e-3,
            3.224_671_290_700_398e-1,
            2.445_134_137_142_996,
            3.754_408_661_907_416,
        ];
        let tail = |q: f64| {
            (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
                / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
        };
        if p < 0.02425 {
            tail((-2.0 * p.ln()).sqrt())
        } else if p > 1.0 - 0.02425 {
            -tail((-2.0 * (1.0 - p).ln()).sqrt())
        } else {
            let q = p - 0.5;
            let r = q * q;
            (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
                / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
        }
    }
}
