//! A bounded fuzz run over every parser of user input: random and mutated inputs, seeded from
//! the real files (benchmarks/, models/, a certificate and policies), a fixed number of cases
//! per target and a fixed seed, so the run is reproducible and takes seconds. Each input must
//! give `Ok` or an error, never a panic, and the whole run must stay within a memory bound.
//! (The open-ended fuzzers are the cargo-fuzz targets under `fuzz/`.)

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use marvel::benchmark::mujoco::MujocoBenchmark;
use marvel::benchmark::Benchmark;
use marvel::dynamics::parse_dynamics;
use marvel::policy::Policy;
use marvel::sim::model::Model;
use marvel::spec::parse_property;
use marvel::verify::certificate::Certificate;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Tokens a mutation splices in: the syntax of every format, extreme numbers, deep nesting.
const DICTIONARY: &[&str] = &[
    "(",
    ")",
    "((((((((",
    "))))",
    "[",
    "]",
    "{",
    "}",
    ",",
    ";",
    "=",
    "'",
    "\"",
    "\"\"\"",
    "+",
    "-",
    "*",
    "/",
    "^2",
    "^",
    "<=",
    ">=",
    "==",
    "&&",
    "||",
    "<",
    ">",
    "sin(",
    "cos(",
    "tanh(",
    "exp(",
    "clip(",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "0",
    "-0",
    "0.0",
    "1e999",
    "99999999999999999999",
    "18446744073709551616",
    "-1",
    "\n",
    "#",
    "[[",
    "]]",
    "[dynamics]",
    "[training]",
    "[tvlg]",
    "theta",
    "x",
    "u",
    "dt",
    "null",
    "true",
    "{\"a\":",
    "<",
    "/>",
    "</",
    "<body>",
    "<geom",
    "<joint",
    "<!--",
    "-->",
    "&amp;",
    "\u{0}",
    "\u{feff}",
    "é",
    "𝜃",
];

fn mutate(rng: &mut ChaCha8Rng, seed: &[u8]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..rng.gen_range(1..=4) {
        let len = v.len();
        let at = if len == 0 { 0 } else { rng.gen_range(0..=len) };
        match rng.gen_range(0..7) {
            0 if len > 0 => {
                let i = rng.gen_range(0..len);
                v[i] ^= 1 << rng.gen_range(0..8);
            }
            1 if len > 0 => {
                let end = (at + rng.gen_range(1..64)).min(len);
                v.drain(at.min(end)..end);
            }
            2 if len > 0 => {
                let start = rng.gen_range(0..len);
                let end = (start + rng.gen_range(1..256)).min(len);
                let piece = v[start..end].to_vec();
                for _ in 0..rng.gen_range(1..4) {
                    v.splice(at..at, piece.iter().copied());
                }
            }
            3 => v.truncate(at),
            4 => {
                let i = rng.gen_range(0..255);
                v.insert(at, i);
            }
            _ => {
                let t = DICTIONARY[rng.gen_range(0..DICTIONARY.len())];
                v.splice(at..at, t.bytes());
            }
        }
    }
    v
}

/// A random string of dictionary tokens and characters.
fn random_text(rng: &mut ChaCha8Rng) -> String {
    let mut s = String::new();
    for _ in 0..rng.gen_range(0..40) {
        if rng.gen_bool(0.6) {
            s.push_str(DICTIONARY[rng.gen_range(0..DICTIONARY.len())]);
        } else {
            s.push(rng.gen_range(' '..='~'));
        }
        if rng.gen_bool(0.3) {
            s.push(' ');
        }
    }
    s
}

/// Peak resident memory of this process, in bytes.
fn peak_rss() -> u64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    usage.ru_maxrss as u64 * 1024
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &str, ext: &str) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = std::fs::read_dir(root().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .map(|p| {
            (
                p.display().to_string(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

/// Runs `target` on `cases` inputs (mutations of `seeds` and random text); a panic fails the
/// test with the input that caused it. Returns the number of inputs run.
fn fuzz(
    name: &str,
    rng: &mut ChaCha8Rng,
    seeds: &[String],
    cases: usize,
    target: &dyn Fn(&str),
) -> usize {
    for case in 0..cases {
        let input = if seeds.is_empty() || case % 8 == 7 {
            random_text(rng)
        } else {
            let seed = &seeds[rng.gen_range(0..seeds.len())];
            String::from_utf8_lossy(&mutate(rng, seed.as_bytes())).into_owned()
        };
        if catch_unwind(AssertUnwindSafe(|| target(&input))).is_err() {
            panic!("{name}: case {case} panicked on input {input:?}");
        }
    }
    cases
}

fn strings_of(texts: &[(String, String)], key: &str) -> Vec<String> {
    texts
        .iter()
        .filter_map(|(_, t)| t.parse::<toml::Table>().ok())
        .filter_map(|t| {
            match t.get(key).or_else(|| {
                t.get("dynamics")
                    .and_then(|d| d.as_table())
                    .and_then(|d| d.get(key))
            }) {
                Some(toml::Value::String(s)) => Some(s.clone()),
                _ => None,
            }
        })
        .collect()
}

fn certificate_seed(dir: &Path) -> String {
    let policy = dir.join("lqr.json");
    std::fs::write(
        &policy,
        r#"{ "kind": "linear", "obs_dim": 4, "act_dim": 1,
  "gain": [[9.403, 9.534, -57.299, -14.788]], "bias": [0.0] }"#,
    )
    .unwrap();
    let cert = dir.join("cert.json");
    let (ok, out, err) = common::marvel(&[
        "verify",
        "cartpole-linear",
        "--policy",
        policy.to_str().unwrap(),
        "--out",
        cert.to_str().unwrap(),
    ]);
    assert!(ok, "{out}{err}");
    std::fs::read_to_string(cert).unwrap()
}

#[test]
fn every_input_parser_survives_mutated_and_random_inputs_in_bounded_memory() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let tmp = tempfile::tempdir().unwrap();
    let benchmarks = files("benchmarks", "toml");
    let models = files("models", "xml");
    let cert = certificate_seed(tmp.path());
    let before = peak_rss();
    let started = std::time::Instant::now();
    let mut total = 0;

    let vars: Vec<String> = ["theta", "omega", "x", "v"].map(String::from).to_vec();
    let actions: Vec<String> = vec!["u".into()];
    let mut properties = strings_of(&benchmarks, "s0");
    properties.extend(strings_of(&benchmarks, "safe"));
    total += fuzz("property", &mut rng, &properties, 3000, &|t| {
        let _ = parse_property(t, &vars);
    });

    let equations = strings_of(&benchmarks, "equations");
    assert!(equations.len() >= 5, "{} equations found", equations.len());
    let constants: Vec<(String, f64)> = [("dt", 0.02), ("g", 9.81), ("m", 0.25), ("l", 2.0)]
        .map(|(n, v)| (n.to_string(), v))
        .to_vec();
    total += fuzz("expression", &mut rng, &equations, 3000, &|t| {
        let _ = parse_dynamics(t, &vars, &actions, &constants);
    });

    let tomls: Vec<String> = benchmarks.iter().map(|(_, t)| t.clone()).collect();
    total += fuzz("benchmark", &mut rng, &tomls, 3000, &|t| {
        let _ = Benchmark::parse(t, "fuzz.toml");
        let _ = MujocoBenchmark::parse(t, "fuzz.toml");
    });

    let policies: Vec<String> = [
        r#"{ "kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[-1, -1]], "bias": [0],
             "action_low": [-1], "action_high": [1], "log_std": [-0.5] }"#,
        r#"{ "kind": "mlp", "obs_dim": 2, "act_dim": 1, "layers": [
             { "weight": [[1, 0], [0, 1], [1, 1]], "bias": [0, 0, 0], "activation": "relu" },
             { "weight": [[1, -1, 0.5]], "bias": [0.1], "activation": "tanh" } ] }"#,
        r#"{ "kind": "zero", "obs_dim": 3, "act_dim": 2 }"#,
    ]
    .map(String::from)
    .to_vec();
    total += fuzz("policy", &mut rng, &policies, 3000, &|t| {
        if let Ok(p) = Policy::from_json_str(t, "fuzz.json") {
            let _ = p.to_json_string();
        }
    });

    // Parsing every mutated certificate; checking (which recomputes the proof) the first ones
    // that parse.
    let checked = std::cell::Cell::new(0);
    total += fuzz("certificate", &mut rng, &[cert], 1500, &|t| {
        let path = tmp.path().join("fuzz-cert.json");
        std::fs::write(&path, t).unwrap();
        if let Ok(c) = Certificate::load(&path) {
            if checked.get() < 40 {
                checked.set(checked.get() + 1);
                let _ = c.check();
            }
        }
    });

    let xml: Vec<String> = models.iter().map(|(_, t)| t.clone()).collect();
    total += fuzz("mjcf", &mut rng, &xml, 300, &|t| {
        let _ = Model::load_from_str("fuzz.xml", t);
    });

    let grown = peak_rss().saturating_sub(before);
    eprintln!(
        "fuzzed {total} inputs ({} certificates checked) in {:.1} s; peak memory grew by {} MB",
        checked.get(),
        started.elapsed().as_secs_f64(),
        grown >> 20
    );
    assert_eq!(total, 13_800);
    assert!(grown < 1 << 30, "peak memory grew by {} MB", grown >> 20);
}
