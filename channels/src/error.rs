//! What can fail in the transport, said so that the message names the value and the fix.

use agents::agent::BodyError;

#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    #[error(
        "run id {run_id:?} is not usable: {why} (use 1 to {max} characters of A-Z, a-z, 0-9 and _)",
        max = crate::domain::RUN_ID_MAX_LEN
    )]
    BadRunId { run_id: String, why: &'static str },

    /// The caller's runs root is not private: another user could change a run in it.
    #[error(
        "the runs root {path} is not safe to use: {why}; remove it (as its owner or root: `rm -rf {path}`) and run again, and phalanx makes it private (0700)"
    )]
    UnsafeRunsRoot { path: String, why: String },

    #[error("{what} {path}: {source}")]
    Io {
        what: &'static str,
        path: String,
        #[source]
        source: std::io::Error,
    },

    #[error("iceoryx2 could not {op} `{target}`: {detail}{hint}")]
    Iceoryx {
        op: &'static str,
        target: String,
        detail: String,
        hint: &'static str,
    },

    #[error("agent {agent} is outside the run's agents 0..{n_agents}")]
    AgentOutOfRange { agent: u32, n_agents: u32 },

    #[error("the packet body this agent filled cannot be sent: {0}")]
    Body(#[from] BodyError),
}

impl ChannelError {
    pub(crate) fn iceoryx(
        op: &'static str,
        target: impl Into<String>,
        detail: impl std::fmt::Debug,
    ) -> Self {
        ChannelError::Iceoryx {
            op,
            target: target.into(),
            detail: format!("{detail:?}"),
            hint: "",
        }
    }

    pub(crate) fn with_hint(mut self, text: &'static str) -> Self {
        if let ChannelError::Iceoryx { hint, .. } = &mut self {
            *hint = text;
        }
        self
    }
}
