//! The key the hosts of one run share: packets travel between hosts on the Zenoh keys
//! `phalanx/<run key>/agent/<id>`, so it must be one chunk of a key expression, and it
//! must be safe as a file name too (no `/`, no `.` that could climb out of a folder).

/// Longest run key, in characters.
pub const MAX_LEN: usize = 64;

/// A run key that cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "run key {key:?} is not usable: it names the Zenoh keys phalanx/<key>/agent/<id> and may name files, so use 1 to {MAX_LEN} characters of A-Z, a-z, 0-9, _ and - (no `/`, `.`, `*`, `$`, `?`, `#` or spaces)"
)]
pub struct BadRunKey {
    pub key: String,
}

/// Checks a run key (see the module's documentation).
pub fn check(key: &str) -> Result<(), BadRunKey> {
    let ok = !key.is_empty()
        && key.len() <= MAX_LEN
        && key
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(BadRunKey {
            key: key.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_key_is_one_safe_chunk_of_letters_digits_underscores_and_dashes() {
        assert!(check("tri-1700000000000").is_ok());
        assert!(check(&"k".repeat(MAX_LEN)).is_ok());
        for bad in [
            "",
            "a/b",
            "*",
            "../../etc",
            "a.b",
            "a b",
            "$x",
            "k?",
            "é",
            &"k".repeat(65),
        ] {
            let e = check(bad).unwrap_err();
            assert!(
                e.to_string().contains("A-Z, a-z, 0-9, _ and -"),
                "{bad}: {e}"
            );
        }
    }
}
