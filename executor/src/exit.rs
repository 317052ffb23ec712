//! Exit codes, so scripts can tell bad input from a failed run.

/// An error caused by the user's input (scenario, graph, flags): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// `--fail-on-regression` found a regression: exit code 3.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Regressed(pub String);

/// The run was stopped by SIGINT, SIGTERM or SIGHUP: exit code 130, or 129 after SIGHUP.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by {}", crate::signals::received_name())]
pub struct Interrupted;

/// What a failed write that the system's error text leaves unexplained means: a full file
/// system (ENOSPC) and the file size limit (EFBIG; SIGXFSZ is ignored, so the write fails
/// instead of killing the process) alike.
fn write_hint(err: &anyhow::Error) -> &'static str {
    let io = err.chain().find_map(|e| e.downcast_ref::<std::io::Error>());
    match io.map(std::io::Error::kind) {
        Some(std::io::ErrorKind::StorageFull) => {
            " (the file system is full: free some space, or give another --out)"
        }
        Some(std::io::ErrorKind::FileTooLarge) => {
            " (the file reached this process's file size limit: raise it, `ulimit -f`)"
        }
        _ => "",
    }
}

/// Prints the error chain and maps it to the exit code.
pub fn code(result: anyhow::Result<()>) -> i32 {
    match result {
        Ok(()) => 0,
        Err(err) => {
            errln!("error: {err:#}{}", write_hint(&err));
            if err.downcast_ref::<Interrupted>().is_some() {
                crate::signals::interrupted_exit_code()
            } else if err.chain().any(is_bad_input) {
                2
            } else if err.downcast_ref::<Regressed>().is_some() {
                3
            } else {
                1
            }
        }
    }
}

/// Bad input, or a runs root the user must fix (another user's, or open to others): both
/// refused before anything starts.
fn is_bad_input(e: &(dyn std::error::Error + 'static)) -> bool {
    e.downcast_ref::<BadInput>().is_some()
        || matches!(
            e.downcast_ref::<channels::ChannelError>(),
            Some(channels::ChannelError::UnsafeRunsRoot { .. })
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_keeps_its_code_through_context_and_a_failed_write_says_why() {
        let stopped = anyhow::Error::new(Interrupted).context("stopped while starting");
        assert_eq!(code(Err(stopped)), crate::signals::interrupted_exit_code());
        for (errno, says) in [(libc::EFBIG, "ulimit -f"), (libc::ENOSPC, "is full")] {
            let e =
                anyhow::Error::new(std::io::Error::from_raw_os_error(errno)).context("writing x");
            assert!(write_hint(&e).contains(says), "{errno}: {}", write_hint(&e));
            assert_eq!(code(Err(e)), 1);
        }
        assert_eq!(write_hint(&anyhow::anyhow!("other")), "");
    }

    #[test]
    fn a_regression_is_exit_3_and_bad_input_stays_2() {
        let regressed = anyhow::Error::new(Regressed("all lateness p99".into()));
        assert_eq!(code(Err(regressed.context("comparing"))), 3);
        assert_eq!(code(Err(BadInput("x".into()).into())), 2);
    }
}
