//! Parsers of numeric command-line flags: each parses the text and applies the check of
//! [`crate::numbers`] that the benchmark-file field of the same meaning gets. clap reports a
//! refusal before the command runs (so before any output exists), naming the flag:
//! `invalid value 'nan' for '--learning-rate <LEARNING_RATE>': expected a number > 0, found NaN`.

use crate::numbers;

fn float(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| format!("expected a number, found \"{s}\""))
}

fn count(s: &str) -> Result<usize, String> {
    s.trim()
        .parse::<usize>()
        .map_err(|_| format!("expected a whole number >= 0, found \"{s}\""))
}

/// A finite number > 0.
pub fn positive(s: &str) -> Result<f64, String> {
    numbers::positive(float(s)?)
}

/// A finite number >= 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    numbers::non_negative(float(s)?)
}

/// A whole number >= 1.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    numbers::at_least(count(s)?, 1)
}

/// A count of seeds >= 1.
pub fn seed_count(s: &str) -> Result<u64, String> {
    let n = s
        .trim()
        .parse::<u64>()
        .map_err(|_| format!("expected a whole number >= 1, found \"{s}\""))?;
    numbers::at_least(n as usize, 1).map(|_| n)
}

/// A whole number >= 2 (rollouts a model is fitted from).
pub fn at_least_two(s: &str) -> Result<usize, String> {
    numbers::at_least(count(s)?, 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_refuse_what_the_file_fields_refuse() {
        assert!(positive("nan").unwrap_err().contains("> 0"));
        assert!(positive("0").is_err() && positive("inf").is_err() && positive("x").is_err());
        assert_eq!(positive("1e-3"), Ok(1e-3));
        assert!(non_negative("-0.5").is_err());
        assert_eq!(
            at_least_one("0"),
            Err("expected at least 1, found 0".into())
        );
        assert!(at_least_one("-1").is_err());
        assert_eq!(at_least_two("2"), Ok(2));
    }
}
