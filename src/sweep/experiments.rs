//! The paper's experiments as sweep files (`experiments/*.toml`), embedded so that
//! `marvel experiment NAME` and `marvel sweep plan NAME` work with no files beside the binary.

/// `(name, sweep-file text)`.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("table1", include_str!("../../experiments/table1.toml")),
    (
        "table1-lqr",
        include_str!("../../experiments/table1-lqr.toml"),
    ),
    ("acc", include_str!("../../experiments/acc.toml")),
    ("cartpole", include_str!("../../experiments/cartpole.toml")),
    ("accuracy", include_str!("../../experiments/accuracy.toml")),
    ("unknown", include_str!("../../experiments/unknown.toml")),
];

/// The embedded experiment of this name.
pub fn find(name: &str) -> Option<(&'static str, &'static str)> {
    EMBEDDED.iter().copied().find(|(n, _)| *n == name)
}

/// The names of the embedded experiments.
pub fn names() -> Vec<&'static str> {
    EMBEDDED.iter().map(|(n, _)| *n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_embedded_experiment_parses_and_is_named_as_its_file() {
        for (name, text) in EMBEDDED {
            let f = crate::sweep::SweepFile::parse(text, name).unwrap();
            assert_eq!(&f.name, name);
        }
    }
}
