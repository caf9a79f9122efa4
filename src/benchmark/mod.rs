//! Benchmark files (TOML) for known-dynamics verification, and the registry of the files embedded
//! in the binary (`benchmarks/*.toml`, through `include_str!`).
//!
//! A benchmark names the state and action variables, the dynamics (linear matrices or expression
//! text with named constants), the action bounds, S0, φ_safe, optionally φ_reach, and the horizon
//! T. The format is documented in `docs/reference/benchmark.md`; the shortest valid file is
//!
//! ```toml
//! name = "double-integrator"
//! variables = ["x", "v"]
//! actions = ["u"]
//! horizon = 50
//! s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
//! safe = "-1 <= x <= 1"
//! [dynamics]
//! equations = "x' = x + 0.1*v; v' = v + 0.1*u"
//! ```
//!
//! To add an embedded benchmark: put the file into `benchmarks/` and add one line to [`EMBEDDED`].

pub mod layout;
pub mod mujoco;
pub mod paper;

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use sha2::{Digest, Sha256};

#[cfg(test)]
use crate::dynamics::Dynamics;
use crate::dynamics::{parse_dynamics, Discretization, LinearDynamics, SystemDynamics};
use crate::linalg::{Matrix, Vector};
use crate::spec::{parse_property, Property};

/// The benchmark files compiled into the binary: `(name, file text)`.
pub const EMBEDDED: &[(&str, &str)] = &[
    (
        "cartpole-linear",
        include_str!("../../benchmarks/cartpole-linear.toml"),
    ),
    ("cartpole", include_str!("../../benchmarks/cartpole.toml")),
    ("pendulum", include_str!("../../benchmarks/pendulum.toml")),
    // Synthesis benchmarks (paper Table 1, ACC, single pendulum); see `docs/reference/benchmark.md`.
    (
        "magnetic-sup",
        include_str!("../../benchmarks/magnetic-sup.toml"),
    ),
    (
        "lin-pendulum",
        include_str!("../../benchmarks/lin-pendulum.toml"),
    ),
    ("satellite", include_str!("../../benchmarks/satellite.toml")),
    (
        "helicopter",
        include_str!("../../benchmarks/helicopter.toml"),
    ),
    (
        "magnetic-ptr",
        include_str!("../../benchmarks/magnetic-ptr.toml"),
    ),
    (
        "inver-pendulum",
        include_str!("../../benchmarks/inver-pendulum.toml"),
    ),
    (
        "car-platoon-4",
        include_str!("../../benchmarks/car-platoon-4.toml"),
    ),
    ("acc", include_str!("../../benchmarks/acc.toml")),
    (
        "single-pendulum",
        include_str!("../../benchmarks/single-pendulum.toml"),
    ),
    // CartPole with its dynamics unknown to the learner (a TVLG model is learned; Sec. 2).
    (
        "cartpole-unknown",
        include_str!("../../benchmarks/cartpole-unknown.toml"),
    ),
    // Sec. 5.2 benchmarks with dynamics unknown to the learner (Revel, ARCH-COMP).
    (
        "acc-unknown",
        include_str!("../../benchmarks/acc-unknown.toml"),
    ),
    (
        "obstacle-unknown",
        include_str!("../../benchmarks/obstacle-unknown.toml"),
    ),
    (
        "airplane-unknown",
        include_str!("../../benchmarks/airplane-unknown.toml"),
    ),
];

/// Longest horizon accepted (the rollout stores one box per step).
pub const MAX_HORIZON: usize = 1_000_000;

/// A parsed and checked benchmark.
#[derive(Debug, Clone)]
pub struct Benchmark {
    pub name: String,
    pub description: String,
    pub variables: Vec<String>,
    pub actions: Vec<String>,
    pub dynamics: SystemDynamics,
    /// Actuator limits: the closed loop clips every action to `[low, high]`.
    pub action_bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// The initial box S0 as `(lower, upper)`.
    pub s0: (Vec<f64>, Vec<f64>),
    pub safe: Property,
    /// `None`: no reach obligation, safety is checked at every step 1..=T.
    pub reach: Option<Property>,
    pub horizon: usize,
    /// The file text, embedded in certificates so they can be re-checked from themselves.
    pub source_text: String,
    /// The `[training]` table (policy shape, reward), as parsed with the file; its fields are
    /// read by `learn::TrainingSpec`.
    pub training: Option<toml::Table>,
    /// The `[tvlg]` table, as parsed with the file: it marks the dynamics as unknown to the
    /// learner (they only simulate the environment) and holds the Marvel loop's settings, read
    /// by `learn::unknown`.
    pub tvlg: Option<toml::Table>,
}

/// A benchmark file's text parsed once as TOML: every reader of the file (the known-dynamics
/// and the MuJoCo reader, and what they keep for `[training]` and `[tvlg]`) deserializes this
/// one document, and its errors keep their line and column.
pub struct Document<'t> {
    text: &'t str,
    file: String,
    root: toml::Spanned<toml::de::DeTable<'t>>,
}

impl<'t> Document<'t> {
    /// Parses `text` (`file` names it in errors).
    pub fn parse(text: &'t str, file: &str) -> Result<Document<'t>, BenchmarkError> {
        let root = toml::de::DeTable::parse(text).map_err(|e| toml_error(text, file, &e))?;
        Ok(Document {
            text,
            file: file.to_string(),
            root,
        })
    }

    /// Whether the file is a MuJoCo benchmark (it has a `[mujoco]` table).
    pub fn is_mujoco(&self) -> bool {
        self.root.get_ref().keys().any(|k| k.get_ref() == "mujoco")
    }

    /// The file name errors give.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The file text.
    pub fn text(&self) -> &'t str {
        self.text
    }

    /// The document as `T` (a file format's raw struct).
    pub(crate) fn deserialize<T: serde::de::DeserializeOwned>(self) -> Result<T, BenchmarkError> {
        let (text, file) = (self.text, self.file);
        T::deserialize(toml::de::Deserializer::from(self.root))
            .map_err(|e| toml_error(text, &file, &e))
    }
}

/// A TOML error as a benchmark-file error at its line and column.
fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> BenchmarkError {
    let (line, column) = e.span().map(|s| line_col(text, s.start)).unwrap_or((1, 1));
    BenchmarkError::Toml {
        file: file.to_string(),
        line,
        column,
        message: e.message().to_string(),
    }
}

/// A benchmark file of either kind, read once.
#[derive(Debug, Clone)]
pub enum AnyBenchmark {
    /// Known dynamics (a `[dynamics]` table).
    Known(Box<Benchmark>),
    /// A MuJoCo task (a `[mujoco]` table).
    Mujoco(Box<mujoco::MujocoBenchmark>),
}

impl AnyBenchmark {
    /// Parses a file of either kind (`file` names it in errors): its `[mujoco]` table decides
    /// which reader checks it.
    pub fn parse(text: &str, file: &str) -> Result<AnyBenchmark, mujoco::MujocoBenchmarkError> {
        let doc = Document::parse(text, file)?;
        Ok(if doc.is_mujoco() {
            AnyBenchmark::Mujoco(Box::new(mujoco::MujocoBenchmark::from_document(doc)?))
        } else {
            AnyBenchmark::Known(Box::new(Benchmark::from_document(doc)?))
        })
    }

    /// `spec` as a file path if such a file exists, else as the name of an embedded benchmark
    /// of either kind; the file is read once.
    pub fn resolve(spec: &str) -> Result<AnyBenchmark, mujoco::MujocoBenchmarkError> {
        let (text, file) = source(spec)?;
        AnyBenchmark::parse(&text, &file)
    }
}

/// The text of `spec` and the name errors give it: the file at that path if there is one, else
/// the embedded benchmark of that name (MuJoCo benchmarks first); `Unknown` for neither.
pub fn source(spec: &str) -> Result<(String, String), BenchmarkError> {
    let path = Path::new(spec);
    if path.is_file() {
        let text = crate::io::input::read_text(path, crate::io::input::BENCHMARK_FILE)
            .map_err(|e| BenchmarkError::Read(spec.to_string(), e))?;
        return Ok((text, spec.to_string()));
    }
    mujoco::EMBEDDED_MUJOCO
        .iter()
        .chain(EMBEDDED)
        .find(|(n, _)| *n == spec)
        .map(|(name, text)| (text.to_string(), format!("<embedded {name}>")))
        .ok_or_else(|| BenchmarkError::Unknown(spec.to_string()))
}

/// A benchmark-file error: the file, the field (or line/column) and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum BenchmarkError {
    #[error("{0}: cannot read benchmark file: {1}")]
    Read(String, std::io::Error),
    #[error("{file}: line {line}, column {column}: {message}")]
    Toml {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{file}: field `{field}`: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
    #[error(
        "`{0}` is neither a benchmark file nor an embedded benchmark (embedded: {names})",
        names = EMBEDDED.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
    )]
    Unknown(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BenchmarkFile {
    name: String,
    #[serde(default)]
    description: String,
    variables: Vec<String>,
    actions: Vec<String>,
    #[serde(default)]
    action_low: Option<Vec<f64>>,
    #[serde(default)]
    action_high: Option<Vec<f64>>,
    horizon: usize,
    s0: String,
    safe: PropertyField,
    #[serde(default)]
    reach: Option<PropertyField>,
    dynamics: DynamicsFile,
    /// Kept on [`Benchmark::training`].
    #[serde(default)]
    training: Option<toml::Table>,
    /// Kept on [`Benchmark::tvlg`].
    #[serde(default)]
    tvlg: Option<toml::Table>,
}

/// A property as text, or as rows `a · s <= b` (a conjunction).
#[derive(Deserialize)]
#[serde(untagged)]
enum PropertyField {
    Text(String),
    Rows { a: Vec<Vec<f64>>, b: Vec<f64> },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DynamicsFile {
    /// Expression text (nonlinear systems).
    #[serde(default)]
    equations: Option<String>,
    #[serde(default)]
    constants: BTreeMap<String, f64>,
    /// Linear systems.
    #[serde(default, rename = "A")]
    a: Option<Vec<Vec<f64>>>,
    #[serde(default, rename = "B")]
    b: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    c: Option<Vec<f64>>,
    /// `"discrete"` (default) or `"continuous"` (then `dt` and `discretization` apply).
    #[serde(default)]
    time: Option<String>,
    #[serde(default)]
    dt: Option<f64>,
    /// `"euler"` (default) or `"exact"`.
    #[serde(default)]
    discretization: Option<String>,
}

impl Benchmark {
    /// Resolves `spec` as a file path if such a file exists, else as an embedded benchmark name.
    pub fn resolve(spec: &str) -> Result<Benchmark, BenchmarkError> {
        let path = Path::new(spec);
        if path.is_file() {
            let text = crate::io::input::read_text(path, crate::io::input::BENCHMARK_FILE)
                .map_err(|e| BenchmarkError::Read(spec.to_string(), e))?;
            return Benchmark::parse(&text, spec);
        }
        match EMBEDDED.iter().find(|(n, _)| *n == spec) {
            Some((name, text)) => Benchmark::parse(text, &format!("<embedded {name}>")),
            None => Err(BenchmarkError::Unknown(spec.to_string())),
        }
    }

    /// The built-in benchmark this one is, recognised by its content: the name of the
    /// [`EMBEDDED`] file whose text is exactly this benchmark's text. A file that only carries a
    /// built-in's `name` is not that built-in.
    pub fn builtin_name(&self) -> Option<&'static str> {
        EMBEDDED
            .iter()
            .find(|(_, text)| *text == self.source_text)
            .map(|(name, _)| *name)
    }

    /// How reports name this benchmark: "built-in `cartpole`" when its content is a built-in's,
    /// else its name with the start of its SHA-256, and a warning when the name is a built-in's
    /// but the content is not.
    pub fn label(&self) -> String {
        if let Some(name) = self.builtin_name() {
            return format!("built-in `{name}`");
        }
        let hash = self.content_hash();
        if EMBEDDED.iter().any(|(n, _)| *n == self.name) {
            format!(
                "`{}` (sha256 {}; NOT the built-in `{}`: its text differs)",
                self.name,
                &hash[..16],
                self.name
            )
        } else {
            format!("`{}` (sha256 {})", self.name, &hash[..16])
        }
    }

    /// SHA-256 of the file text, hex.
    pub fn content_hash(&self) -> String {
        hex(&Sha256::digest(self.source_text.as_bytes()))
    }

    /// Parses and checks a benchmark; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Benchmark, BenchmarkError> {
        Benchmark::from_document(Document::parse(text, file)?)
    }

    /// Checks a parsed file as a known-dynamics benchmark.
    pub fn from_document(doc: Document) -> Result<Benchmark, BenchmarkError> {
        let (text, file) = (doc.text(), doc.file().to_string());
        let file = file.as_str();
        let raw: BenchmarkFile = doc.deserialize()?;
        let field = |field: &str, message: String| BenchmarkError::Field {
            file: file.to_string(),
            field: field.to_string(),
            message,
        };
        let n = raw.variables.len();
        let m = raw.actions.len();
        if n == 0 {
            return Err(field(
                "variables",
                "expected at least one state variable".into(),
            ));
        }
        if m == 0 {
            return Err(field(
                "actions",
                "expected at least one action variable".into(),
            ));
        }
        check_names(&raw.variables, &raw.actions).map_err(|msg| field("variables", msg))?;
        if raw.horizon == 0 || raw.horizon > MAX_HORIZON {
            return Err(field(
                "horizon",
                format!("expected a number of steps from 1 to {MAX_HORIZON}"),
            ));
        }
        let action_bounds = match (raw.action_low, raw.action_high) {
            (None, None) => None,
            (Some(l), Some(h)) => {
                if l.len() != m || h.len() != m {
                    return Err(field(
                        "action_low",
                        format!(
                            "expected {m} numbers (one per action) in action_low and action_high"
                        ),
                    ));
                }
                if let Some(i) = (0..m).find(|&i| l[i].is_nan() || h[i].is_nan() || l[i] > h[i]) {
                    return Err(field(
                        "action_low",
                        format!(
                            "action_low[{i}] = {} is not <= action_high[{i}] = {}",
                            l[i], h[i]
                        ),
                    ));
                }
                Some((l, h))
            }
            _ => {
                return Err(field(
                    "action_low",
                    "give both action_low and action_high, or neither".into(),
                ))
            }
        };
        let s0_prop =
            parse_property(&raw.s0, &raw.variables).map_err(|e| field("s0", e.to_string()))?;
        let s0 = s0_prop.as_box(n).ok_or_else(|| {
            field(
                "s0",
                "expected a box: `lo <= v <= hi` for every state variable, joined by `&&`".into(),
            )
        })?;
        if let Some(i) = (0..n).find(|&i| s0.0[i] > s0.1[i]) {
            return Err(field(
                "s0",
                format!("the bounds of `{}` are empty", raw.variables[i]),
            ));
        }
        let safe = property_field(&raw.safe, &raw.variables, "safe", file)?;
        let reach = match &raw.reach {
            None => None,
            Some(PropertyField::Text(t)) if t.trim() == "S0" => {
                Some(Property::from_box(&s0.0, &s0.1))
            }
            Some(p) => Some(property_field(p, &raw.variables, "reach", file)?),
        };
        let dynamics = build_dynamics(&raw.dynamics, &raw.variables, &raw.actions, file)?;
        Ok(Benchmark {
            name: raw.name,
            description: raw.description,
            variables: raw.variables,
            actions: raw.actions,
            dynamics,
            action_bounds,
            s0,
            safe,
            reach,
            horizon: raw.horizon,
            source_text: text.to_string(),
            training: raw.training,
            tvlg: raw.tvlg,
        })
    }

    pub fn state_dim(&self) -> usize {
        self.variables.len()
    }

    pub fn action_dim(&self) -> usize {
        self.actions.len()
    }

    /// Whether φ_reach is the box S0 itself: then a verified rollout is an inductive proof of
    /// safety for unbounded time (paper Sec. 2.1).
    pub fn reach_is_s0(&self) -> bool {
        match &self.reach {
            Some(r) => r.as_box(self.state_dim()).as_ref() == Some(&self.s0),
            None => false,
        }
    }
}

fn check_names(vars: &[String], actions: &[String]) -> Result<(), String> {
    let mut all: Vec<&String> = vars.iter().chain(actions).collect();
    for name in &all {
        let ok = name
            .chars()
            .next()
            .is_some_and(|c| c.is_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_alphanumeric() || c == '_');
        if !ok {
            return Err(format!("`{name}` is not a name (letters, digits, `_`)"));
        }
    }
    all.sort();
    if let Some(w) = all.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!("`{}` is declared twice", w[0]));
    }
    Ok(())
}

fn property_field(
    p: &PropertyField,
    vars: &[String],
    name: &str,
    file: &str,
) -> Result<Property, BenchmarkError> {
    let err = |message: String| BenchmarkError::Field {
        file: file.to_string(),
        field: name.to_string(),
        message,
    };
    match p {
        PropertyField::Text(t) => parse_property(t, vars).map_err(|e| err(e.to_string())),
        PropertyField::Rows { a, b } => {
            if a.len() != b.len() {
                return Err(err(format!(
                    "{} rows in `a` but {} numbers in `b`",
                    a.len(),
                    b.len()
                )));
            }
            let mut atoms = Vec::new();
            for (i, row) in a.iter().enumerate() {
                if row.len() != vars.len() {
                    return Err(err(format!(
                        "a[{i}] has {} numbers, expected {} (one per state variable)",
                        row.len(),
                        vars.len()
                    )));
                }
                atoms.push(Property::Atom(crate::spec::Atom {
                    coeffs: row.clone(),
                    bound: b[i],
                }));
            }
            Ok(Property::And(atoms))
        }
    }
}

fn matrix(rows: &[Vec<f64>], nrows: usize, ncols: usize, name: &str) -> Result<Matrix, String> {
    if rows.len() != nrows || rows.iter().any(|r| r.len() != ncols) {
        return Err(format!(
            "expected a {nrows}x{ncols} matrix (list of {nrows} rows of {ncols} numbers) for `{name}`"
        ));
    }
    Ok(Matrix::from_fn(nrows, ncols, |i, j| rows[i][j]))
}

fn build_dynamics(
    d: &DynamicsFile,
    vars: &[String],
    actions: &[String],
    file: &str,
) -> Result<SystemDynamics, BenchmarkError> {
    let err = |field: &str, message: String| BenchmarkError::Field {
        file: file.to_string(),
        field: format!("dynamics.{field}"),
        message,
    };
    let (n, m) = (vars.len(), actions.len());
    match (&d.equations, &d.a) {
        (Some(text), None) => {
            if d.b.is_some() || d.c.is_some() || d.time.is_some() || d.discretization.is_some() {
                return Err(err(
                    "equations",
                    "expression dynamics take only `equations` and `constants`".into(),
                ));
            }
            let mut constants: Vec<(String, f64)> =
                d.constants.iter().map(|(k, v)| (k.clone(), *v)).collect();
            if let Some(dt) = d.dt {
                constants.push(("dt".into(), dt));
            }
            for (name, _) in &constants {
                if vars.contains(name) || actions.contains(name) {
                    return Err(err(
                        "constants",
                        format!("constant `{name}` has the name of a variable"),
                    ));
                }
            }
            parse_dynamics(text, vars, actions, &constants)
                .map(SystemDynamics::Expr)
                .map_err(|e| err("equations", e.to_string()))
        }
        (None, Some(a_rows)) => {
            let a = matrix(a_rows, n, n, "A").map_err(|e| err("A", e))?;
            let b_rows =
                d.b.as_ref()
                    .ok_or_else(|| err("B", "required with `A`".into()))?;
            let b = matrix(b_rows, n, m, "B").map_err(|e| err("B", e))?;
            let c = match &d.c {
                Some(c) if c.len() != n => {
                    return Err(err("c", format!("expected {n} numbers, found {}", c.len())))
                }
                Some(c) => Vector::from_vec(c.clone()),
                None => Vector::zeros(n),
            };
            if a.iter()
                .chain(b.iter())
                .chain(c.iter())
                .any(|v| !v.is_finite())
            {
                return Err(err("A", "expected finite numbers".into()));
            }
            match d.time.as_deref().unwrap_or("discrete") {
                "discrete" => {
                    if d.dt.is_some() || d.discretization.is_some() {
                        return Err(err(
                            "time",
                            "`dt` and `discretization` need time = \"continuous\"".into(),
                        ));
                    }
                    Ok(SystemDynamics::Linear(LinearDynamics::discrete(a, b, c)))
                }
                "continuous" => {
                    let dt =
                        d.dt.filter(|dt| *dt > 0.0 && dt.is_finite())
                            .ok_or_else(|| err("dt", "a positive step is required".into()))?;
                    let method = match d.discretization.as_deref().unwrap_or("euler") {
                        "euler" => Discretization::Euler,
                        "exact" => Discretization::Exact,
                        other => {
                            return Err(err(
                                "discretization",
                                format!("expected \"euler\" or \"exact\", found \"{other}\""),
                            ))
                        }
                    };
                    Ok(SystemDynamics::Linear(LinearDynamics::continuous(
                        &a, &b, &c, dt, method,
                    )))
                }
                other => Err(err(
                    "time",
                    format!("expected \"discrete\" or \"continuous\", found \"{other}\""),
                )),
            }
        }
        (Some(_), Some(_)) => Err(err(
            "equations",
            "give either `equations` or `A`/`B`, not both".into(),
        )),
        (None, None) => Err(err(
            "equations",
            "expected `equations = \"...\"` or the matrices `A` and `B`".into(),
        )),
    }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_parsed_once_into_its_kind_with_its_extra_tables_kept() {
        let hopper = mujoco::EMBEDDED_MUJOCO[0].1;
        match AnyBenchmark::parse(hopper, "h.toml").unwrap() {
            AnyBenchmark::Mujoco(b) => assert_eq!(b.task.name, "hopper"),
            other => panic!("{other:?}"),
        }
        let (_, unknown) = EMBEDDED
            .iter()
            .find(|(n, _)| *n == "cartpole-unknown")
            .unwrap();
        match AnyBenchmark::parse(unknown, "c.toml").unwrap() {
            AnyBenchmark::Known(b) => {
                let tvlg = b.tvlg.as_ref().expect("the [tvlg] table is kept");
                assert!(tvlg.contains_key("rollouts"), "{tvlg:?}");
            }
            other => panic!("{other:?}"),
        }
        let b = Benchmark::resolve("cartpole-linear").unwrap();
        assert!(b.tvlg.is_none());
        // Errors of either reader keep the line and column of the one parse.
        let bad = hopper.replacen("horizon = ", "horizon = \"x\" #", 1);
        let line = bad.lines().position(|l| l.starts_with("horizon")).unwrap() + 1;
        let e = AnyBenchmark::parse(&bad, "h.toml").unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("h.toml: line {line}, column 11")),
            "{e}"
        );
        let e = AnyBenchmark::parse("name = 1e400", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.toml: line 1, column "), "{e}");
        assert!(matches!(
            AnyBenchmark::resolve("no-such-benchmark"),
            Err(mujoco::MujocoBenchmarkError::Format(
                BenchmarkError::Unknown(_)
            ))
        ));
    }

    #[test]
    fn a_benchmark_file_over_the_size_limit_is_refused_before_it_is_read() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("big.toml");
        let limit = crate::io::input::BENCHMARK_FILE.limit;
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(10 * limit).unwrap();
        let started = std::time::Instant::now();
        let e = Benchmark::resolve(p.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(started.elapsed().as_secs_f64() < 1.0);
        assert_eq!(
            e,
            format!(
                "{}: cannot read benchmark file: the file is {} bytes, larger than the limit of \
                 {limit} bytes for a benchmark file",
                p.display(),
                10 * limit
            )
        );
    }

    #[test]
    fn every_embedded_benchmark_parses() {
        for (name, _) in EMBEDDED {
            let b = Benchmark::resolve(name).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(b.name, *name);
            assert_eq!(b.dynamics.state_dim(), b.state_dim());
        }
        assert!(Benchmark::resolve("cartpole").unwrap().reach_is_s0());
    }

    const SMALL: &str = r#"
name = "di"
variables = ["x", "v"]
actions = ["u"]
horizon = 10
s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
safe = "-1 <= x <= 1"
[dynamics]
A = [[1, 0.1], [0, 1]]
B = [[0], [0.1]]
"#;

    #[test]
    fn a_minimal_linear_file_parses() {
        let b = Benchmark::parse(SMALL, "small.toml").unwrap();
        assert!(b.reach.is_none());
        assert_eq!(b.s0.0, vec![-0.1, -0.1]);
    }

    #[test]
    fn properties_can_be_given_as_rows() {
        let text = SMALL.replace(
            "safe = \"-1 <= x <= 1\"",
            "safe = { a = [[1, 0], [-1, 0]], b = [1, 1] }",
        );
        let b = Benchmark::parse(&text, "rows.toml").unwrap();
        assert!(b.safe.holds(&[0.9, 5.0]) && !b.safe.holds(&[-1.1, 0.0]));
        let bad = SMALL.replace("safe = \"-1 <= x <= 1\"", "safe = { a = [[1]], b = [1] }");
        let e = Benchmark::parse(&bad, "rows.toml").unwrap_err();
        assert!(
            e.to_string()
                .contains("field `safe`: a[0] has 1 numbers, expected 2"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_name_the_field_and_position() {
        let e = Benchmark::parse(&SMALL.replace("-1 <= x", "-1 <= q"), "f.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("f.toml: field `safe`: column 7: unknown variable `q`"),
            "{e}"
        );
        let e = Benchmark::parse(&SMALL.replace("[[0], [0.1]]", "[[0]]"), "f.toml").unwrap_err();
        assert!(
            e.to_string()
                .contains("field `dynamics.B`: expected a 2x1 matrix"),
            "{e}"
        );
        let e = Benchmark::parse(&SMALL.replace("horizon = 10", "horizon = \"x\""), "f.toml")
            .unwrap_err();
        assert!(
            e.to_string().starts_with("f.toml: line 5, column 11"),
            "{e}"
        );
        let e = Benchmark::parse(&SMALL.replace("&& -0.1 <= v <= 0.1", ""), "f.toml").unwrap_err();
        assert!(e.to_string().contains("field `s0`: expected a box"), "{e}");
        let e =
            Benchmark::parse(&SMALL.replace("horizon = 10", "horizon = 0"), "f.toml").unwrap_err();
        assert!(
            e.to_string()
                .contains("field `horizon`: expected a number of steps"),
            "{e}"
        );
        let e = Benchmark::resolve("no-such-bench").unwrap_err();
        assert!(e.to_string().contains("embedded: cartpole-linear"), "{e}");
    }
}
