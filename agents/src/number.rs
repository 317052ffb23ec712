//! How a number a user gave (or one derived from it) is echoed in messages and tables.

/// `v` as the shortest text that reads back as `v`, in scientific notation when its
/// magnitude is below 1e-4 or at least 1e16, so `1e300` stays `1e300` instead of 301
/// digits and `1e-300` does not print 300 zeros.
pub fn number(v: f64) -> String {
    let magnitude = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e16).contains(&magnitude) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// `v` with `decimals` digits after the point, as `{:.N}` gives, but in scientific
/// notation (with as many digits) from a magnitude of 1e16 on, so a column of a table
/// stays a column when a run diverged.
pub fn fixed(v: f64, decimals: usize) -> String {
    if v.is_finite() && v.abs() >= 1e16 {
        format!("{v:.decimals$e}")
    } else {
        format!("{v:.decimals$}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_and_small_magnitudes_are_scientific_and_every_text_reads_back() {
        assert_eq!(number(1e300), "1e300");
        assert_eq!(number(-1e-300), "-1e-300");
        assert_eq!(number(6.283185307179586e300), "6.283185307179586e300");
        assert_eq!(number(188_495.559_215_387_6), "188495.5592153876");
        assert_eq!(number(0.25), "0.25");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::INFINITY), "inf");
        assert_eq!(number(f64::NAN), "NaN");
        for v in [
            1e300, 1e-300, 0.1, 86_400.0, 1e16, 9.999e15, 1e-4, 5e-5, -3.5,
        ] {
            assert_eq!(number(v).parse::<f64>().unwrap(), v, "{v}");
            assert!(number(v).len() <= 24, "{}", number(v));
        }
    }

    #[test]
    fn fixed_keeps_its_decimals_and_turns_scientific_for_huge_values() {
        assert_eq!(fixed(0.1234567, 6), "0.123457");
        assert_eq!(fixed(-2.0, 4), "-2.0000");
        assert_eq!(fixed(3.3548066e300, 6), "3.354807e300");
        assert_eq!(fixed(f64::NAN, 6), "NaN");
    }
}
