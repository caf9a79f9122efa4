//! Range checks of the numbers marvel reads, shared by benchmark files (TOML fields) and
//! command-line flags, so a value is accepted or refused the same way wherever it is given.
//! Each check returns the value or the message "expected ..., found ..."; the caller names the
//! field or the flag.

/// A finite number > 0 (learning rates, step sizes, regularisation).
pub fn positive(x: f64) -> Result<f64, String> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("expected a number > 0, found {x}"))
    }
}

/// A finite number >= 0 (margins, coverages, weights).
pub fn non_negative(x: f64) -> Result<f64, String> {
    if x.is_finite() && x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("expected a number >= 0, found {x}"))
    }
}

/// A number in [0, 1] (discount factors).
pub fn unit_interval(x: f64) -> Result<f64, String> {
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!("expected a number in [0, 1], found {x}"))
    }
}

/// A count of at least `min`.
pub fn at_least(n: usize, min: usize) -> Result<usize, String> {
    if n >= min {
        Ok(n)
    } else {
        Err(format!("expected at least {min}, found {n}"))
    }
}

/// Whether every parameter is finite (a learner whose step overflowed must not save it).
pub fn all_finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_refuses_nan_infinity_and_out_of_range_values() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -1.0] {
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert_eq!(positive(0.5), Ok(0.5));
        for bad in [f64::NAN, f64::INFINITY, -1e-9] {
            assert!(non_negative(bad).is_err(), "{bad}");
        }
        assert_eq!(non_negative(0.0), Ok(0.0));
        assert!(unit_interval(f64::NAN).is_err() && unit_interval(1.5).is_err());
        assert_eq!(at_least(0, 1), Err("expected at least 1, found 0".into()));
        assert_eq!(at_least(2, 2), Ok(2));
        assert!(!all_finite(&[1.0, f64::NAN]) && all_finite(&[1.0, -2.0]));
    }
}
