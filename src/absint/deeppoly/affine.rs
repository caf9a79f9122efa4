//! The affine layers of DeepPoly: the f64 error of a concrete pre-activation, the magnitude
//! bounds the slacks multiply, and the interval (IBP) bound every back-substituted bound is
//! intersected with (as ELINA does), so no bound is looser than interval propagation.

use super::IbpSaved;
use crate::absint::network::Layer;
use crate::absint::rounding::{dot_error, down, gamma, inflate, up, ETA};
use crate::absint::zonotope::zero_vector;
use crate::absint::IntervalBox;
use crate::linalg::Vector;

/// Per neuron of `layer`, a bound on `|fl(W y + b) − (W y + b)|` for every `y` with
/// `|y| ≤ mag` (the concrete f64 pre-activation, a dot product of `n + 1` terms), into `out`.
pub(super) fn concrete_affine_error_into(layer: &Layer, mag: &Vector, out: &mut Vec<f64>) {
    let (rows, n) = layer.weight.shape();
    let g = gamma(n + 1);
    out.clear();
    out.extend((0..rows).map(|i| {
        let s: f64 = layer.bias[i].abs()
            + (0..n)
                .map(|j| layer.weight[(i, j)].abs() * mag[j])
                .sum::<f64>();
        up(g * inflate(s, 2 * n + 1) + (n + 1) as f64 * ETA)
    }));
}

/// `max(|lower|, |upper|)` per coordinate, into `out`.
pub(super) fn magnitude_into(b: &IntervalBox, out: &mut Vector) {
    zero_vector(out, b.dims());
    for i in 0..b.dims() {
        out[i] = b.lower[i].abs().max(b.upper[i].abs());
    }
}

/// The interval (IBP) bound of a layer from the previous layer's post-activation box `pb` (its
/// midpoint and radius kept in `ib` for the backward), widened by the concrete f64 error
/// `concrete` of the pre-activation, intersected with the back-substitution bounds
/// `bs_lo`, `bs_hi` into `bk`; `chosen` records per neuron whether back-substitution (true) or
/// IBP gave the lower / upper bound.
#[allow(clippy::too_many_arguments)]
pub(super) fn intersect_with_ibp(
    layer: &Layer,
    pb: &IntervalBox,
    concrete: &[f64],
    bs_lo: &[f64],
    bs_hi: &[f64],
    ib: &mut IbpSaved,
    ibp_center: &mut Vector,
    bk: &mut IntervalBox,
    chosen: &mut (Vec<bool>, Vec<bool>),
) {
    let p = pb.dims();
    zero_vector(&mut ib.mid, p);
    zero_vector(&mut ib.rad, p);
    for i in 0..p {
        ib.mid[i] = 0.5 * (pb.lower[i] + pb.upper[i]);
    }
    for i in 0..p {
        ib.rad[i] = up(pb.upper[i] - ib.mid[i]).max(up(ib.mid[i] - pb.lower[i]));
    }
    let (mid, rad) = (&ib.mid, &ib.rad);
    // `W_k·mid + b_k` (the product as nalgebra's `*` computes it: a gemv).
    let rows = layer.weight.nrows();
    zero_vector(ibp_center, rows);
    ibp_center.gemv(1.0, &layer.weight, mid, 0.0);
    *ibp_center += &layer.bias;
    let c = &*ibp_center;
    zero_vector(&mut bk.lower, rows);
    zero_vector(&mut bk.upper, rows);
    let (ch_lo, ch_hi) = chosen;
    ch_lo.clear();
    ch_lo.resize(rows, true);
    ch_hi.clear();
    ch_hi.resize(rows, true);
    // `W_k` column-major (rows × p) as a slice: entry (i, j) at j·rows + i, read
    // without nalgebra's per-index shape checks.
    let ws = &layer.weight.as_slice()[..rows * p];
    let (rad, mid) = (&rad.as_slice()[..p], &mid.as_slice()[..p]);
    for i in 0..rows {
        let mut r = 0.0;
        let mut abs_c = layer.bias[i].abs();
        for j in 0..p {
            let wij = ws[j * rows + i];
            r += wij.abs() * rad[j];
            abs_c += (wij * mid[j]).abs();
        }
        let r = up(up(inflate(r, p) + dot_error(p + 1, abs_c)) + concrete[i]);
        let (ib_lo, ib_hi) = (down(c[i] - r), up(c[i] + r));
        ch_lo[i] = bs_lo[i] >= ib_lo;
        ch_hi[i] = bs_hi[i] <= ib_hi;
        bk.lower[i] = bs_lo[i].max(ib_lo);
        bk.upper[i] = bs_hi[i].min(ib_hi);
    }
}
