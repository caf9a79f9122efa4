//! The DeepPoly lines of an activation: a neuron `y = g(x)`, `x ∈ [l, u]`, gets a lower and an
//! upper `Line` `y ⋚ s·x + (g(p) − s·p)` through an endpoint `p`, with `∂s/∂(l, u)`. The
//! operator's file chooses the lines for its cases; [`deeppoly`](mod@crate::absint::deeppoly)
//! widens their intercepts by their rounding and back-substitutes them.

/// Which endpoint of `[l, u]` a DeepPoly line passes through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Anchor {
    Lower = 0,
    Upper = 1,
}

/// One DeepPoly line `y ⋚ s·x + (g(p) − s·p)` through `(p, g(p))`, `p` the anchor endpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Line {
    pub(crate) slope: f64,
    pub(crate) anchor: Anchor,
    /// `∂s/∂l`, `∂s/∂u`.
    pub(crate) ds: [f64; 2],
}

/// An activation's values at its range endpoints, computed once (two libm calls for tanh):
/// `g`, `g'`, `g''` at `l` (index 0) and `u` (index 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Endpoints {
    pub(crate) x: [f64; 2],
    pub(crate) g: [f64; 2],
    pub(crate) d: [f64; 2],
    pub(crate) dd: [f64; 2],
}

impl Endpoints {
    /// The endpoints of `[l, u]` with `point(x) = (g(x), g'(x), g''(x))`.
    #[inline]
    pub(crate) fn new(point: impl Fn(f64) -> (f64, f64, f64), l: f64, u: f64) -> Endpoints {
        let (gl, dl, ddl) = point(l);
        let (gu, du, ddu) = point(u);
        Endpoints {
            x: [l, u],
            g: [gl, gu],
            d: [dl, du],
            dd: [ddl, ddu],
        }
    }
}

impl Line {
    /// The line of slope `slope` through the endpoint `anchor`, with `∂s/∂(l, u) = ds`.
    pub(crate) fn new(slope: f64, anchor: Anchor, ds: [f64; 2]) -> Line {
        Line { slope, anchor, ds }
    }

    /// `y ≥ g(l)`, `y ≤ g(u)` (slope 0): the lines of a monotone `g` on a degenerate range.
    pub(crate) fn flat() -> (Line, Line) {
        (
            Line::new(0.0, Anchor::Lower, [0.0; 2]),
            Line::new(0.0, Anchor::Upper, [0.0; 2]),
        )
    }

    /// `y = x` as both lines.
    pub(crate) fn identity() -> (Line, Line) {
        (
            Line::new(1.0, Anchor::Lower, [0.0; 2]),
            Line::new(1.0, Anchor::Upper, [0.0; 2]),
        )
    }

    /// The chord through `(l, g(l))` and `(u, g(u))`, anchored at `anchor`.
    pub(crate) fn chord(e: &Endpoints, anchor: Anchor) -> Line {
        let w = e.x[1] - e.x[0];
        let s = (e.g[1] - e.g[0]) / w;
        Line::new(s, anchor, [(s - e.d[0]) / w, (e.d[1] - s) / w])
    }

    /// Intercept `g(p) − s·p`.
    pub(crate) fn intercept(&self, e: &Endpoints) -> f64 {
        let q = self.anchor as usize;
        e.g[q] - self.slope * e.x[q]
    }

    /// `∂intercept/∂(l, u)`: `[p = q](g'(p) − s) − p·∂s/∂q`.
    pub(crate) fn intercept_d(&self, e: &Endpoints) -> [f64; 2] {
        let q = self.anchor as usize;
        let p = e.x[q];
        let mut d = [-p * self.ds[0], -p * self.ds[1]];
        d[q] += e.d[q] - self.slope;
        d
    }
}

/// A DeepPoly neuron over `[l, u]`: the endpoint values `point(x) = (g, g', g'')`, and the
/// operator's `lines` unless the range is degenerate (`u − l ≤ 1e-9·(1 + |l| + |u|)`), where
/// the flat lines `g(l) ≤ y ≤ g(u)` of a monotone `g` are taken.
#[inline]
pub(crate) fn deeppoly_neuron(
    point: impl Fn(f64) -> (f64, f64, f64),
    lines: impl Fn(&Endpoints) -> (Line, Line),
    l: f64,
    u: f64,
) -> (Endpoints, Line, Line) {
    let e = Endpoints::new(point, l, u);
    let (lo, hi) = if u - l <= 1e-9 * (1.0 + l.abs() + u.abs()) {
        Line::flat()
    } else {
        lines(&e)
    };
    (e, lo, hi)
}
