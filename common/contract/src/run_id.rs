//! The run-id rule. A run id names the run directory (`<runs-dir>/<id>`) and is on every role's
//! command line, so it is 1 to [`MAX_LEN`] letters, digits, `-` or `_`, not starting with `-`
//! (`--run-id=-x` would reach each role as `--run-id -x`, an option).

/// The longest run id.
pub const MAX_LEN: usize = 64;

/// Whether `c` may appear in a run id (and in the sweep and condition names run ids are made of).
pub fn is_id_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '-' || c == '_'
}

/// Why a string is not a run id; shown as `"<id>": <reason>`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    /// Empty, too long, or a character outside the alphabet.
    #[error("{0:?}: use 1 to 64 letters, digits, '-' or '_'")]
    Alphabet(String),
    /// Starts with `-`.
    #[error("{0:?}: must not start with '-'")]
    Dash(String),
}

/// Check `id` against the rule.
pub fn check_run_id(id: &str) -> Result<(), RunIdError> {
    if id.is_empty() || id.len() > MAX_LEN || !id.chars().all(is_id_char) {
        return Err(RunIdError::Alphabet(id.to_string()));
    }
    if id.starts_with('-') {
        return Err(RunIdError::Dash(id.to_string()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule() {
        for good in ["a", "run-1", "a_b", "x-", "_x", "0", &"x".repeat(MAX_LEN)] {
            assert_eq!(check_run_id(good), Ok(()), "{good:?}");
        }
        for bad in ["", "a/b", "a b", "é", "a.b", "..", &"x".repeat(MAX_LEN + 1)] {
            assert!(
                matches!(check_run_id(bad), Err(RunIdError::Alphabet(_))),
                "{bad:?}"
            );
        }
        for bad in ["-x", "--help", "-"] {
            assert_eq!(check_run_id(bad), Err(RunIdError::Dash(bad.into())));
        }
        assert_eq!(
            check_run_id("-x").unwrap_err().to_string(),
            "\"-x\": must not start with '-'"
        );
        assert_eq!(
            check_run_id("a/b").unwrap_err().to_string(),
            "\"a/b\": use 1 to 64 letters, digits, '-' or '_'"
        );
    }
}
