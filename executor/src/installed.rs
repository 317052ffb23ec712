//! The names of the binary's models and the binary's own name, as the modules below the
//! commands need them: the first model's embedded default scenario (a command given no
//! file), the first model's name, the program's name in messages. Installed once at
//! start ([`crate::cmd::models::install`]).

use std::sync::OnceLock;

/// A registered model as the modules below the commands know it: its name and its
/// embedded default scenario (the name to give it, and its text).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Registered {
    pub(crate) name: &'static str,
    pub(crate) default_scenario: Option<(fn() -> String, &'static str)>,
}

static NAMES: OnceLock<Vec<Registered>> = OnceLock::new();
static PROGRAM: OnceLock<String> = OnceLock::new();

/// Installs the binary's models' names and defaults ([`crate::cmd::models::install`]),
/// and its name from the command line for messages; the first call wins.
pub(crate) fn install(models: Vec<Registered>) {
    let _ = NAMES.set(models);
    let name = std::env::args_os()
        .next()
        .map(std::path::PathBuf::from)
        .and_then(|p| Some(p.file_name()?.to_string_lossy().into_owned()));
    let _ = PROGRAM.set(name.unwrap_or_else(|| "phalanx".into()));
}

/// The binary's name as the user typed it (`phalanx`, `platoon`, ...), for messages that
/// tell the user what to run; `phalanx` where none was installed (unit tests).
pub(crate) fn program() -> &'static str {
    PROGRAM.get().map_or("phalanx", String::as_str)
}

/// The installed models (the built-in ones if none were installed, as in unit tests).
fn names() -> &'static [Registered] {
    NAMES.get_or_init(builtin)
}

/// Before any install (the unit tests of the modules below the commands): the built-in
/// models as `phalanx` registers them, seed 001 first with its embedded default (held
/// to [`crate::cmd::models::builtin`] by its test).
pub(crate) fn builtin() -> Vec<Registered> {
    fn default_source() -> String {
        agents::scenario::DEFAULT_SOURCE.into()
    }
    vec![
        Registered {
            name: "unicycle",
            default_scenario: Some((default_source, agents::scenario::DEFAULT_TOML)),
        },
        Registered {
            name: "double-integrator",
            default_scenario: None,
        },
    ]
}

/// The first installed model's name and embedded default scenario, if it has one.
pub(crate) fn default_scenario() -> Option<(String, &'static str)> {
    names()[0]
        .default_scenario
        .map(|(source, text)| (source(), text))
}

/// The first installed model's name (the model of `bench scale` without `--model`).
pub(crate) fn first_name() -> &'static str {
    names()[0].name
}
