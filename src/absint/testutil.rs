//! Test helpers: random sets and nets, double-double reference arithmetic, finite differences.

use super::network::{Activation, Layer};
use super::zonotope::{Zonotope, ZonotopeAdjoint};
use crate::linalg::{Matrix, Vector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A double-double number `hi + lo` (about 106 bits), for reference values in soundness tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dd {
    pub hi: f64,
    pub lo: f64,
}

impl Dd {
    pub fn new(x: f64) -> Dd {
        Dd { hi: x, lo: 0.0 }
    }

    fn two_sum(a: f64, b: f64) -> Dd {
        let s = a + b;
        let bb = s - a;
        let err = (a - (s - bb)) + (b - bb);
        Dd { hi: s, lo: err }
    }

    pub fn add(self, o: Dd) -> Dd {
        let s = Dd::two_sum(self.hi, o.hi);
        let lo = s.lo + self.lo + o.lo;
        Dd::two_sum(s.hi, lo)
    }

    pub fn add_f(self, x: f64) -> Dd {
        self.add(Dd::new(x))
    }

    /// `self · x` for an f64 `x` (exact product of the high part via FMA).
    pub fn mul_f(self, x: f64) -> Dd {
        let p = self.hi * x;
        let e = self.hi.mul_add(x, -p);
        let lo = e + self.lo * x;
        Dd::two_sum(p, lo)
    }

    /// `self · o`.
    pub fn mul(self, o: Dd) -> Dd {
        let p = self.hi * o.hi;
        let e = self.hi.mul_add(o.hi, -p) + self.hi * o.lo + self.lo * o.hi;
        Dd::two_sum(p, e)
    }

    /// `f(self)` to first order: `f(hi) + f'(hi)·lo` (the reference for a libm function).
    pub fn apply(self, f: impl Fn(f64) -> f64, df: impl Fn(f64) -> f64) -> Dd {
        Dd::new(f(self.hi)).add_f(df(self.hi) * self.lo)
    }

    pub fn sub(self, o: Dd) -> Dd {
        self.add(Dd {
            hi: -o.hi,
            lo: -o.lo,
        })
    }

    pub fn to_f64(self) -> f64 {
        self.hi + self.lo
    }
}

/// `c + G ε` in double-double, per row.
pub fn dd_eval(z: &Zonotope, eps: &[f64]) -> Vec<Dd> {
    (0..z.dims())
        .map(|i| {
            let mut s = Dd::new(z.center[i]);
            for j in 0..z.num_generators() {
                s = s.add(Dd::new(z.generators[(i, j)]).mul_f(eps[j]));
            }
            s
        })
        .collect()
}

/// `W x + b` in double-double.
pub fn dd_affine(w: &Matrix, x: &[Dd], b: Option<&Vector>) -> Vec<Dd> {
    (0..w.nrows())
        .map(|i| {
            let mut s = Dd::new(b.map_or(0.0, |b| b[i]));
            for (k, xk) in x.iter().enumerate() {
                s = s.add(xk.mul_f(w[(i, k)]));
            }
            s
        })
        .collect()
}

/// Random matrix with entries of magnitude ~`scale`.
pub fn random_matrix(r: &mut ChaCha8Rng, n: usize, m: usize, scale: f64) -> Matrix {
    Matrix::from_fn(n, m, |_, _| scale * r.gen_range(-1.0..1.0))
}

pub fn random_vector(r: &mut ChaCha8Rng, n: usize, scale: f64) -> Vector {
    Vector::from_fn(n, |_, _| scale * r.gen_range(-1.0..1.0))
}

/// A random zonotope: wide, narrow or near-degenerate generators.
pub fn random_zonotope(r: &mut ChaCha8Rng, n: usize, m: usize) -> Zonotope {
    let width = match r.gen_range(0..4) {
        0 => 10f64.powf(r.gen_range(-12.0..-6.0)),
        1 => 10f64.powf(r.gen_range(-3.0..-1.0)),
        _ => r.gen_range(0.1..2.0),
    };
    Zonotope::new(random_vector(r, n, 2.0), random_matrix(r, n, m, width))
}

/// Symbol samples: the corners `±1` on every symbol, then uniform points.
pub fn sample_eps(r: &mut ChaCha8Rng, m: usize, k: usize) -> Vec<f64> {
    (0..m)
        .map(|_| match k {
            0 => 1.0,
            1 => -1.0,
            2 | 3 => {
                if r.gen_bool(0.5) {
                    1.0
                } else {
                    -1.0
                }
            }
            _ => r.gen_range(-1.0..=1.0),
        })
        .collect()
}

/// Random MLP `in → hidden… → out` with the given hidden activation and a linear output.
pub fn random_layers(
    r: &mut ChaCha8Rng,
    dims: &[usize],
    hidden: Activation,
    last: Activation,
    scale: f64,
) -> Vec<Layer> {
    (0..dims.len() - 1)
        .map(|k| Layer {
            weight: random_matrix(r, dims[k + 1], dims[k], scale),
            bias: random_vector(r, dims[k + 1], 0.5 * scale),
            activation: if k + 2 == dims.len() { last } else { hidden },
        })
        .collect()
}

/// The concrete network output.
pub fn net_eval(layers: &[Layer], x: &[f64]) -> Vec<f64> {
    let mut v = x.to_vec();
    for l in layers {
        v = (0..l.weight.nrows())
            .map(|i| {
                let s: f64 = l.bias[i] + (0..v.len()).map(|j| l.weight[(i, j)] * v[j]).sum::<f64>();
                l.activation.apply(s)
            })
            .collect();
    }
    v
}

/// Checks that the concrete value `y` can be written as `center + G_shared ε + (new part)` with
/// the given shared symbols: `|y − (c + G[:, :m] ε)| ≤ Σ_{j ≥ m} |G_j| + rounding` per row.
pub fn assert_shared_containment(out: &Zonotope, m: usize, eps: &[f64], y: &[f64], what: &str) {
    let y: Vec<Dd> = y.iter().map(|v| Dd::new(*v)).collect();
    assert_shared_containment_dd(out, m, eps, &y, what);
}

/// [`assert_shared_containment`] with a double-double reference value.
pub fn assert_shared_containment_dd(out: &Zonotope, m: usize, eps: &[f64], y: &[Dd], what: &str) {
    let b = out.concretize();
    for (i, yd) in y.iter().enumerate() {
        let yi = yd.to_f64();
        let mut s = Dd::new(out.center[i]);
        for (j, e) in eps.iter().enumerate().take(m) {
            s = s.add(Dd::new(out.generators[(i, j)]).mul_f(*e));
        }
        let dev = yd.sub(s).to_f64().abs();
        let new_r: f64 = (m..out.num_generators())
            .map(|j| out.generators[(i, j)].abs())
            .sum::<f64>()
            + out.rounding[i];
        assert!(
            dev <= new_r * (1.0 + 1e-14),
            "{what}: row {i}: deviation {dev:e} exceeds new-symbol radius {new_r:e}"
        );
        assert!(
            b.lower[i] <= yi && yi <= b.upper[i],
            "{what}: row {i}: {yi} outside concretization"
        );
    }
}

/// A random linear functional of a zonotope: `L = ⟨R_c, c⟩ + ⟨R_G, G⟩`; its adjoint is `(R_c, R_G)`.
pub struct Functional {
    pub adj: ZonotopeAdjoint,
}

impl Functional {
    pub fn random(r: &mut ChaCha8Rng, n: usize, m: usize) -> Functional {
        Functional {
            adj: ZonotopeAdjoint {
                center: random_vector(r, n, 1.0),
                generators: random_matrix(r, n, m, 1.0),
            },
        }
    }

    pub fn value(&self, z: &Zonotope) -> f64 {
        let mut v = self.adj.center.dot(&z.center);
        for j in 0..self.adj.generators.ncols().min(z.num_generators()) {
            for i in 0..z.dims() {
                v += self.adj.generators[(i, j)] * z.generators[(i, j)];
            }
        }
        v
    }
}

/// Central difference of `f` in `x` with step `h`.
pub fn central_diff(f: &mut dyn FnMut(f64) -> f64, x: f64, h: f64) -> f64 {
    (f(x + h) - f(x - h)) / (2.0 * h)
}

/// `|a − b| ≤ tol · max(|a|, |b|) + abs_floor`.
pub fn assert_close(fd: f64, an: f64, what: &str) {
    let tol = 1e-5 * fd.abs().max(an.abs()) + 1e-8;
    assert!(
        (fd - an).abs() <= tol,
        "{what}: finite difference {fd:e} vs adjoint {an:e}"
    );
}

/// The bit patterns of `xs` (for bit-for-bit comparisons: `-0.0 ≠ 0.0`, NaN equals itself).
pub fn bits(xs: &[f64]) -> Vec<u64> {
    xs.iter().map(|x| x.to_bits()).collect()
}

/// Asserts that two backward sweeps gave the same adjoints bit for bit: the input zonotope's
/// (center, generators) and every layer's (weight, bias).
pub fn assert_same_adjoints(
    (in_a, la_a): (&ZonotopeAdjoint, &[super::LayerAdjoint]),
    (in_b, la_b): (&ZonotopeAdjoint, &[super::LayerAdjoint]),
    what: &str,
) {
    assert_eq!(
        bits(in_a.center.as_slice()),
        bits(in_b.center.as_slice()),
        "{what}: input center"
    );
    assert_eq!(
        bits(in_a.generators.as_slice()),
        bits(in_b.generators.as_slice()),
        "{what}: input generators"
    );
    assert_eq!(la_a.len(), la_b.len(), "{what}: layers");
    for (a, b) in la_a.iter().zip(la_b) {
        assert_eq!(
            bits(a.weight.as_slice()),
            bits(b.weight.as_slice()),
            "{what}: weight"
        );
        assert_eq!(
            bits(a.bias.as_slice()),
            bits(b.bias.as_slice()),
            "{what}: bias"
        );
    }
}

/// Asserts that two zonotopes are the same bit for bit (center, generators with their shape,
/// rounding).
pub fn assert_same_zonotope(a: &Zonotope, b: &Zonotope, what: &str) {
    assert_eq!(a.generators.shape(), b.generators.shape(), "{what}: shape");
    assert_eq!(
        bits(a.center.as_slice()),
        bits(b.center.as_slice()),
        "{what}: center"
    );
    assert_eq!(
        bits(a.generators.as_slice()),
        bits(b.generators.as_slice()),
        "{what}: generators"
    );
    assert_eq!(
        bits(a.rounding.as_slice()),
        bits(b.rounding.as_slice()),
        "{what}: rounding"
    );
}
