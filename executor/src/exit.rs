//! Exit codes, so scripts can tell bad input from a failed run.

/// An error caused by the user's input (scenario, graph, flags): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// The run was stopped by SIGINT, SIGTERM or SIGHUP: exit code 130, or 129 after SIGHUP.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by {}", crate::signals::received_name())]
pub struct Interrupted;

/// Prints the error chain and maps it to the exit code.
pub fn code(result: anyhow::Result<()>) -> i32 {
    match result {
        Ok(()) => 0,
        Err(err) => {
            errln!("error: {err:#}");
            if err.downcast_ref::<Interrupted>().is_some() {
                crate::signals::interrupted_exit_code()
            } else if err.chain().any(is_bad_input) {
                2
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
