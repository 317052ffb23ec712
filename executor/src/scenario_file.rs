//! Reading the scenario a command names, or the embedded default.

use std::path::{Path, PathBuf};

use agents::scenario::{self, Overrides, Scenario};

use crate::exit::BadInput;

/// The text of a scenario file and the name to use in messages.
#[derive(Clone, Debug)]
pub struct ScenarioText {
    pub name: String,
    pub text: String,
}

/// Reads `path`, or the embedded default when None: the binary's first model's own
/// ([`crate::registry::Executable::DEFAULT_SCENARIO`]), else seed 001's.
pub fn read(path: Option<&Path>) -> anyhow::Result<ScenarioText> {
    match path {
        None => Ok(match crate::registry::default_scenario() {
            Some((model, text)) => ScenarioText {
                name: format!("<embedded default of model \"{model}\">"),
                text: text.into(),
            },
            None => ScenarioText {
                name: scenario::DEFAULT_SOURCE.into(),
                text: scenario::DEFAULT_TOML.into(),
            },
        }),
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

/// Parses a unicycle scenario and applies overrides; errors are bad input (exit 2).
pub fn parse(st: &ScenarioText, overrides: &Overrides) -> anyhow::Result<Scenario> {
    let s = scenario::parse(&st.name, &st.text)
        .map_err(|e| anyhow::Error::new(BadInput(e.to_string())))?;
    s.with_overrides(overrides)
        .map_err(|e| anyhow::Error::new(BadInput(e)))
}

/// `out/<scenario name>` unless the user chose a directory.
pub fn out_dir(out: Option<PathBuf>, scenario_name: &str) -> PathBuf {
    out.unwrap_or_else(|| PathBuf::from("out").join(scenario_name))
}
