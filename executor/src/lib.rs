//! The Phalanx real-time executor as a library: agent processes, the launcher, the offset
//! scheduler, the RT primitives and the `phalanx` commands, for any model registered with
//! [`main_with`].
//!
//! A binary registers its models and hands over; it then has every `phalanx` command
//! (exit codes: 0 success, 1 a run or benchmark that failed (or a stdout that could not
//! be written), 2 bad input (scenario, graph, flags), 129 stopped by SIGHUP, 130 by
//! SIGINT or SIGTERM, 141 stdout closed (broken pipe)):
//!
//! ```no_run
//! executor::main_with(&executor::builtin_models());
//! ```
//!
//! A user's own model implements [`agents::agent::Model`] and [`Executable`] and is
//! registered beside (or instead of) the built-in ones with [`model`]; see
//! [`registry`].

// The template of `phalanx new` names the crate `executor`, as a model crate does; its
// model is compiled in this crate's tests (`cmd::new`).
#[cfg(test)]
extern crate self as executor;

#[macro_use]
mod stdio;
mod agent_file;
mod agent_log;
mod agent_process;
mod annotate;
mod cmd;
mod exit;
mod fault_policy;
mod installed;
mod launcher;
mod launcher_watch;
mod out_dir;
mod process;
mod rebuild;
pub mod registry;
mod replay;
mod request;
mod rt;
mod run_dir;
mod run_files;
mod run_logs;
mod run_start;
mod scenario_file;
mod schedule;
mod signals;
mod summary_file;
mod sweep;

pub use cmd::models::{ModelEntry, builtin as builtin_models, generic_model, model};
pub use cmd::run::run_model;
pub use cmd::run_model::{simulate_model, simulate_model_with};
pub use cmd::schedule::model as schedule_model;
pub use exit::BadInput;
pub use registry::timing_record;
pub use registry::{
    Executable, HostPlan, ModelFiles, RunSettings, model_and_tables, scaled_scenario, shared_tables,
};

/// The types in [`Executable`]'s signatures, for a model's own implementation of it.
pub mod api {
    pub use crate::cmd::schedule::Args as ScheduleArgs;
    pub use crate::cmd::simulate::Args as SimulateArgs;
    pub use crate::registry::ProcessScenario;
    pub use crate::request::{RunOutcome, RunRequest};
    pub use crate::scenario_file::ScenarioText;
}

/// Runs the `phalanx` command line with `models` registered (the first is the model of a
/// scenario without a `model` key) and exits the process with the command's exit code.
///
/// # Panics
/// If `models` is empty.
pub fn main_with(models: &[ModelEntry]) -> ! {
    assert!(!models.is_empty(), "main_with needs at least one model");
    // First of all, so that no stop signal ever takes the default action.
    if let Err(e) = signals::install() {
        errln!("error: cannot handle the stop signals: {e}");
        std::process::exit(1);
    }
    // iceoryx2 warns, e.g., that no config file was loaded (Phalanx configures it in code);
    // users should see its messages only when something is wrong. IOX2_LOG_LEVEL still
    // chooses another level.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    cmd::models::install(models);
    let result = cmd::dispatch();
    std::process::exit(stdio::exit_code(exit::code(result)));
}
