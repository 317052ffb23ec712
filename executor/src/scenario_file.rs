//! Reading the scenario a command names, or the embedded default.

use std::path::{Path, PathBuf};

use crate::exit::BadInput;

/// The text of a scenario file and the name to use in messages.
#[derive(Clone, Debug)]
pub struct ScenarioText {
    pub name: String,
    pub text: String,
}

/// Reads `path`, or when None the binary's first model's embedded default
/// ([`crate::registry::Executable::DEFAULT_SCENARIO`]).
pub fn read(path: Option<&Path>) -> anyhow::Result<ScenarioText> {
    match path {
        None => match crate::registry::default_scenario() {
            Some((name, text)) => Ok(ScenarioText {
                name,
                text: text.into(),
            }),
            None => Err(anyhow::Error::new(BadInput(format!(
                "model \"{}\" has no embedded default scenario: give a scenario file",
                crate::registry::first_name()
            )))),
        },
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                anyhow::Error::new(BadInput(format!(
                    "cannot read scenario file {}: {e}; give the path of a .toml scenario (see scenarios/)",
                    p.display()
                )))
            })?;
            Ok(ScenarioText {
                name: p.display().to_string(),
                text,
            })
        }
    }
}

/// A run's directory: `out/<scenario name>` unless the user chose one.
pub fn out_dir(out: Option<PathBuf>, scenario_name: &str) -> PathBuf {
    out.unwrap_or_else(|| PathBuf::from("out").join(scenario_name))
}

/// A simulation's directory: `out/<scenario name>-sim` unless the user chose one, so that
/// a run and a simulation of one scenario never share a folder by default.
pub fn sim_out_dir(out: Option<PathBuf>, scenario_name: &str) -> PathBuf {
    out.unwrap_or_else(|| PathBuf::from("out").join(format!("{scenario_name}-sim")))
}
