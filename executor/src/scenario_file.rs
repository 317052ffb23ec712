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
        None => match crate::installed::default_scenario() {
            Some((name, text)) => Ok(ScenarioText {
                name,
                text: text.into(),
            }),
            None => Err(anyhow::Error::new(BadInput(format!(
                "model \"{}\" has no embedded default scenario: give a scenario file",
                crate::installed::first_name()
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

impl ScenarioText {
    /// The model's own table `[key]` of the scenario (e.g. `[platoon]`), read into `T`
    /// (with `#[serde(deny_unknown_fields)]` an unknown key is refused too). A file that
    /// is not TOML, a missing or unknown key or a value of the wrong type is bad input
    /// (exit 2) naming the file, the line and the key; the other tables are not looked at.
    pub fn model_table<T: serde::de::DeserializeOwned>(&self, key: &str) -> anyhow::Result<T> {
        let text = &self.text;
        let seed = TableOf {
            key,
            _t: std::marker::PhantomData,
        };
        let de = toml::Deserializer::parse(text).map_err(|e| self.bad_line(&e))?;
        match serde::de::DeserializeSeed::deserialize(seed, de) {
            Ok(Some(t)) => Ok(t),
            Ok(None) => Err(anyhow::Error::new(BadInput(format!(
                "{}: no `[{key}]` table: the model reads its settings from it",
                self.name
            )))),
            Err(e) => Err(self.bad_line(&e)),
        }
    }

    /// [`ScenarioText::model_table`], then `check` of what it read: an error of `check` (one
    /// that names the field, the value and what would be valid) is bad input (exit 2) with
    /// the file's name in front.
    pub fn checked_table<T, E>(
        &self,
        key: &str,
        check: impl FnOnce(&T) -> Result<(), E>,
    ) -> anyhow::Result<T>
    where
        T: serde::de::DeserializeOwned,
        E: std::fmt::Display,
    {
        let table = self.model_table(key)?;
        check(&table).map_err(|e| BadInput(format!("{}: {e}", self.name)))?;
        Ok(table)
    }

    /// A TOML error as bad input naming the file, the line and its text.
    fn bad_line(&self, e: &toml::de::Error) -> anyhow::Error {
        let text = &self.text;
        let line = text[..e.span().map_or(0, |s| s.start.min(text.len()))]
            .matches('\n')
            .count()
            + 1;
        let quoted = text.lines().nth(line - 1).unwrap_or("").trim();
        anyhow::Error::new(BadInput(format!(
            "{}: line {line}: `{quoted}`: {}",
            self.name,
            e.message()
        )))
    }
}

/// Reads the table `key` of a document into `T`, passing over every other key.
struct TableOf<'k, T> {
    key: &'k str,
    _t: std::marker::PhantomData<T>,
}

impl<'de, T: serde::de::DeserializeOwned> serde::de::DeserializeSeed<'de> for TableOf<'_, T> {
    type Value = Option<T>;

    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Option<T>, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, T: serde::de::DeserializeOwned> serde::de::Visitor<'de> for TableOf<'_, T> {
    type Value = Option<T>;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a scenario with a `[{}]` table", self.key)
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Option<T>, A::Error> {
        let mut found = None;
        while let Some(k) = map.next_key::<String>()? {
            if k == self.key {
                found = Some(map.next_value::<T>()?);
            } else {
                map.next_value::<serde::de::IgnoredAny>()?;
            }
        }
        Ok(found)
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

#[cfg(test)]
mod tests {
    use super::ScenarioText;
    use crate::exit::BadInput;

    #[derive(Debug, serde::Deserialize)]
    struct Table {
        gain: f64,
    }

    fn gain_positive(t: &Table) -> Result<(), String> {
        if t.gain > 0.0 {
            Ok(())
        } else {
            Err(format!("m.gain = {}: > 0", t.gain))
        }
    }

    #[test]
    fn a_checked_table_is_refused_as_bad_input_naming_the_file() {
        let st = |text: &str| ScenarioText {
            name: "s.toml".into(),
            text: text.into(),
        };
        let good = st("x = 1\n[m]\ngain = 0.5\n").checked_table("m", gain_positive);
        assert_eq!(good.unwrap().gain, 0.5);
        let e = st("[m]\ngain = -1.0\n")
            .checked_table("m", gain_positive)
            .unwrap_err();
        assert!(e.downcast_ref::<BadInput>().is_some());
        assert_eq!(e.to_string(), "s.toml: m.gain = -1: > 0");
        let e = st("[m]\ngain = true\n")
            .checked_table("m", gain_positive)
            .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("s.toml: line 2: `gain = true`: invalid type"),
            "{e}"
        );
    }
}
