//! The models a `phalanx` binary runs, and the commands each one gets: a table of
//! monomorphised functions per model ([`ModelEntry`]), chosen once per command by the
//! scenario file's `model` key (the first registered model when the key is absent), so
//! nothing on the hot path goes through `dyn`. Every command is the same for every model;
//! a model adds only what is its own through [`Executable`].
//!
//! ```no_run
//! use agents::laplacian::sampled::DoubleIntegrator;
//! use agents::unicycle::Unicycle;
//!
//! executor::main_with(&[
//!     executor::model::<Unicycle>(),
//!     executor::model::<DoubleIntegrator>(),
//! ]);
//! ```

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use agents::laplacian::sampled::DoubleIntegrator;
use agents::scenario::Overrides;
use agents::unicycle::Unicycle;
use serde::Deserialize;

use crate::agent_process;
use crate::annotate::Completion;
use crate::exit::BadInput;
use crate::installed::Registered;
use crate::registry::{Executable, ScenarioFacts};
use crate::request::{RunOutcome, RunRequest, SimulateArgs};
use crate::scenario_file::{self, ScenarioText};

/// The models `phalanx` itself registers: seed 001 first (the default of a file without
/// a `model` key), then seed 000.
pub fn builtin() -> [ModelEntry; 2] {
    [model::<Unicycle>(), model::<DoubleIntegrator>()]
}

/// One registered model: its name and its monomorphised commands.
#[derive(Clone, Copy)]
pub struct ModelEntry {
    named: Registered,
    facts: fn(&ScenarioText, &Overrides) -> anyhow::Result<ScenarioFacts>,
    simulate: fn(&ScenarioText, &SimulateArgs) -> anyhow::Result<()>,
    preflight: fn(&ScenarioText, &Overrides) -> anyhow::Result<Vec<String>>,
    claims: fn(&ScenarioText, &serde_json::Value) -> anyhow::Result<crate::registry::Claims>,
    schedule: fn(&ScenarioText, &crate::cmd::schedule::Args) -> anyhow::Result<()>,
    run: fn(&ScenarioText, &RunRequest) -> anyhow::Result<RunOutcome>,
    agent: fn(&ScenarioText, &agent_process::Args) -> anyhow::Result<()>,
    #[cfg(feature = "zenoh")]
    bridge: fn(&ScenarioText, crate::cmd::bridge::Args) -> anyhow::Result<()>,
    scale_scenario: fn(usize, f64, f64) -> anyhow::Result<String>,
    report: fn(&Path) -> anyhow::Result<PathBuf>,
    rebuild: Rebuild,
    replay: fn(
        &ScenarioText,
        &crate::replay::ReplayRequest,
    ) -> anyhow::Result<crate::replay::ReplayOutcome>,
    bench_ipc: fn(crate::cmd::bench::ipc::Args) -> anyhow::Result<()>,
    bench_floors: fn(crate::cmd::bench::floors::Args) -> anyhow::Result<()>,
    #[cfg(feature = "zenoh")]
    bench_hosts: fn(crate::cmd::bench::hosts::Args) -> anyhow::Result<()>,
}

/// Rebuilds the outputs of a dead run in a directory from its agents' logs.
type Rebuild = fn(&Path, &ScenarioText) -> anyhow::Result<(PathBuf, Completion)>;

impl std::fmt::Debug for ModelEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelEntry")
            .field("name", &self.named.name)
            .finish_non_exhaustive()
    }
}

/// The same entry as [`model`], under the name of earlier releases.
pub fn generic_model<M: Executable>() -> ModelEntry {
    model::<M>()
}

/// The registry entry of model `M`, for [`crate::main_with`]: every command, for every
/// model, built-in or a user's: `executor::main_with(&[executor::model::<MyModel>()])`.
pub fn model<M: Executable>() -> ModelEntry {
    ModelEntry {
        named: Registered {
            name: M::NAME,
            default_scenario: M::DEFAULT_SCENARIO
                .map(|text| (M::default_source as fn() -> String, text)),
        },
        facts: M::facts,
        simulate: crate::cmd::run_model::simulate_model::<M>,
        preflight: M::preflight,
        claims: M::claims,
        schedule: crate::cmd::schedule::model::<M>,
        run: crate::cmd::run_model::run_model::<M>,
        agent: agent_process::run_model::<M>,
        #[cfg(feature = "zenoh")]
        bridge: crate::cmd::bridge::run_model::<M>,
        scale_scenario: M::scale_scenario,
        report: report_of::<M>,
        rebuild: crate::rebuild::rebuild_model::<M>,
        replay: crate::replay::replay_model::<M>,
        bench_ipc: crate::cmd::bench::ipc::run_model::<M>,
        bench_floors: crate::cmd::bench::floors::run_model::<M>,
        #[cfg(feature = "zenoh")]
        bench_hosts: crate::cmd::bench::hosts::run_model::<M>,
    }
}

impl ModelEntry {
    /// The scenario's `model = "..."` this entry answers to.
    pub fn name(&self) -> &'static str {
        self.named.name
    }

    pub(crate) fn simulate(&self, st: &ScenarioText, args: &SimulateArgs) -> anyhow::Result<()> {
        (self.simulate)(st, args)
    }

    /// The scenario's pre-flight problems ([`Executable::preflight`]).
    pub(crate) fn preflight(
        &self,
        st: &ScenarioText,
        overrides: &Overrides,
    ) -> anyhow::Result<Vec<String>> {
        (self.preflight)(st, overrides)
    }

    /// What the model's theory claims of a simulation's summary ([`Executable::claims`]).
    pub(crate) fn claims(
        &self,
        st: &ScenarioText,
        summary: &serde_json::Value,
    ) -> anyhow::Result<crate::registry::Claims> {
        (self.claims)(st, summary)
    }

    pub(crate) fn schedule(
        &self,
        st: &ScenarioText,
        args: &crate::cmd::schedule::Args,
    ) -> anyhow::Result<()> {
        (self.schedule)(st, args)
    }

    pub(crate) fn run(&self, st: &ScenarioText, req: &RunRequest) -> anyhow::Result<RunOutcome> {
        (self.run)(st, req)
    }

    pub(crate) fn agent(
        &self,
        st: &ScenarioText,
        args: &agent_process::Args,
    ) -> anyhow::Result<()> {
        (self.agent)(st, args)
    }

    /// `phalanx bridge` of this model's scenario: its packets between this host and the others.
    #[cfg(feature = "zenoh")]
    pub(crate) fn bridge(
        &self,
        st: &ScenarioText,
        args: crate::cmd::bridge::Args,
    ) -> anyhow::Result<()> {
        (self.bridge)(st, args)
    }

    /// `bench scale`'s scenario text of `n` agents at `rate_hz` for `duration_s`.
    pub(crate) fn scale_scenario(
        &self,
        n: usize,
        rate_hz: f64,
        duration_s: f64,
    ) -> anyhow::Result<String> {
        (self.scale_scenario)(n, rate_hz, duration_s)
    }

    /// `phalanx report DIR` of a finished run or simulation of this model.
    pub(crate) fn report(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        (self.report)(dir)
    }

    /// `phalanx report DIR` of a dead run of this model, from its agents' logs.
    pub(crate) fn rebuild(
        &self,
        dir: &Path,
        st: &ScenarioText,
    ) -> anyhow::Result<(PathBuf, Completion)> {
        (self.rebuild)(dir, st)
    }

    /// `phalanx replay` of a run of this model.
    pub(crate) fn replay(
        &self,
        st: &ScenarioText,
        req: &crate::replay::ReplayRequest,
    ) -> anyhow::Result<crate::replay::ReplayOutcome> {
        (self.replay)(st, req)
    }

    /// `bench ipc` (and its peers, `--role ...`) with this model's packet.
    pub(crate) fn bench_ipc(&self, args: crate::cmd::bench::ipc::Args) -> anyhow::Result<()> {
        (self.bench_ipc)(args)
    }

    /// The floors probe of `bench scale` and `bench loop` with this model's packet.
    pub(crate) fn bench_floors(&self, args: crate::cmd::bench::floors::Args) -> anyhow::Result<()> {
        (self.bench_floors)(args)
    }

    /// `bench hosts` with this model's packet.
    #[cfg(feature = "zenoh")]
    pub(crate) fn bench_hosts(&self, args: crate::cmd::bench::hosts::Args) -> anyhow::Result<()> {
        (self.bench_hosts)(args)
    }

    /// What the benchmarks need of the scenario (`overrides` applied).
    pub(crate) fn facts(
        &self,
        st: &ScenarioText,
        overrides: &Overrides,
    ) -> anyhow::Result<ScenarioFacts> {
        (self.facts)(st, overrides)
    }
}

static REGISTRY: OnceLock<Vec<ModelEntry>> = OnceLock::new();

/// Installs the binary's models (and their names below the commands,
/// [`crate::installed::install`]); the first call wins (one registry per process).
pub(crate) fn install(models: &[ModelEntry]) {
    let _ = REGISTRY.set(models.to_vec());
    crate::installed::install(models.iter().map(|m| m.named).collect());
}

/// Whether the binary registered model `name` (commands that belong to one model's
/// extension are offered only then).
pub(crate) fn registered(name: &str) -> bool {
    find(name).is_some()
}

/// The installed model `name`, if there is one.
fn find(name: &str) -> Option<ModelEntry> {
    installed().iter().find(|m| m.named.name == name).copied()
}

/// The installed models' names, quoted and separated by commas, for messages.
fn quoted_names() -> String {
    let names: Vec<String> = (installed().iter())
        .map(|m| format!("\"{}\"", m.named.name))
        .collect();
    names.join(", ")
}

/// The installed models (the built-in ones if none were installed, as in unit tests).
fn installed() -> &'static [ModelEntry] {
    REGISTRY.get_or_init(|| builtin().to_vec())
}

/// The installed model `name`; exit 2 naming the registered models when there is none.
pub(crate) fn named(name: &str, what: &str) -> anyhow::Result<ModelEntry> {
    find(name).ok_or_else(|| {
        anyhow::Error::new(BadInput(format!(
            "{what} \"{name}\" is not a registered model: use one of {}",
            quoted_names()
        )))
    })
}

/// Only the `model` key of a scenario file, with its place in the file.
#[derive(Deserialize)]
struct ModelKey {
    model: Option<toml::Spanned<toml::Value>>,
}

/// The entry for the scenario's `model` key: the first registered model when the key is
/// absent or the file is not TOML (its own parser then says where); exit 2 naming the
/// registered models when the key names none of them.
pub(crate) fn for_scenario(st: &ScenarioText) -> anyhow::Result<ModelEntry> {
    let Ok(ModelKey { model: Some(key) }) = toml::from_str::<ModelKey>(&st.text) else {
        return Ok(installed()[0]);
    };
    let line = line_of(&st.text, &key.span());
    let refuse = |what: String| {
        anyhow::Error::new(BadInput(format!(
            "{}:{line}: `model` {what}: use one of the registered models {}",
            st.name,
            quoted_names()
        )))
    };
    let Some(name) = key.get_ref().as_str() else {
        return Err(refuse(format!("= {} is not a string", key.get_ref())));
    };
    find(name).ok_or_else(|| refuse(format!("= \"{name}\" is not a registered model")))
}

/// The 1-based line of the byte offset where `span` starts.
fn line_of(text: &str, span: &Range<usize>) -> usize {
    text[..span.start.min(text.len())].matches('\n').count() + 1
}

/// `phalanx simulate` of the scenario, by its model.
pub(crate) fn simulate(args: SimulateArgs) -> anyhow::Result<()> {
    let st = scenario_file::read(args.scenario.as_deref())?;
    for_scenario(&st)?.simulate(&st, &args)
}

/// `phalanx schedule` of the scenario, by its model.
pub(crate) fn schedule(args: crate::cmd::schedule::Args) -> anyhow::Result<()> {
    if let Some(path) = &args.svg {
        crate::cmd::schedule::check_svg(path)?;
    }
    let st = scenario_file::read(args.scenario.as_deref())?;
    for_scenario(&st)?.schedule(&st, &args)
}

/// One run of the scenario `req` names, by its model's entry in the registry. Stop signals
/// are the run's to handle from here on: one that comes while the run starts ends it
/// before any agent starts, with nothing written ([`stopped_starting`]); later, the
/// launcher stops the agents and the report is written.
pub fn run_scenario(req: &RunRequest) -> anyhow::Result<RunOutcome> {
    crate::signals::stop_flag();
    let st = match &req.text {
        Some(t) => t.clone(),
        None => scenario_file::read(req.scenario.as_deref())?,
    };
    for_scenario(&st)?.run(&st, req)
}

/// `phalanx bridge`: the bridge of the scenario's registered model.
#[cfg(feature = "zenoh")]
pub(crate) fn bridge(args: crate::cmd::bridge::Args) -> anyhow::Result<()> {
    let st = scenario_file::read(Some(&args.scenario))?;
    for_scenario(&st)?.bridge(&st, args)
}

/// `bench ipc` of the `--model` (the binary's first model when not given): exit 2 naming
/// the registered models for one that is not.
pub(crate) fn bench_ipc(args: crate::cmd::bench::ipc::Args) -> anyhow::Result<()> {
    let name = (args.model.clone()).unwrap_or_else(|| crate::installed::first_name().to_string());
    named(&name, "--model")?.bench_ipc(args)
}

/// `bench hosts` of the `--model` (the binary's first model when not given): exit 2
/// naming the registered models for one that is not.
#[cfg(feature = "zenoh")]
pub(crate) fn bench_hosts(args: crate::cmd::bench::hosts::Args) -> anyhow::Result<()> {
    crate::cmd::bench::hosts::check(&args)?;
    let name = (args.model.clone()).unwrap_or_else(|| crate::installed::first_name().to_string());
    named(&name, "--model")?.bench_hosts(args)
}

/// The floors probe process, with the binary's first registered model's packet.
pub(crate) fn bench_floors(args: crate::cmd::bench::floors::Args) -> anyhow::Result<()> {
    named(crate::installed::first_name(), "the first model")?.bench_floors(args)
}

/// `phalanx report DIR` of a finished run or simulation of model `M`: its own page
/// ([`Executable::report`]), or the default files' page drawn again.
fn report_of<M: Executable>(dir: &Path) -> anyhow::Result<PathBuf> {
    M::report(dir).unwrap_or_else(|| crate::run_files::redraw_model::<M>(dir))
}

/// `phalanx agent`: this agent of the scenario, with the scenario's registered model.
pub(crate) fn agent(args: agent_process::Args) -> anyhow::Result<()> {
    let st = scenario_file::read(Some(&args.scenario))?;
    for_scenario(&st)?.agent(&st, &args)
}

/// Writes `summary.json`, the report and every other output of the dead run in `dir`, by
/// the model of the scenario its agents ran. Returns the path of the report and the
/// completion written into the summary.
pub(crate) fn rebuild(dir: &Path) -> anyhow::Result<(PathBuf, Completion)> {
    let st = scenario_file::read(Some(&dir.join("scenario.toml")))?;
    for_scenario(&st)?.rebuild(dir, &st)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(t: &str) -> ScenarioText {
        ScenarioText {
            name: "s.toml".into(),
            text: t.into(),
        }
    }

    #[test]
    fn the_names_below_the_commands_are_the_built_in_models() {
        let names: Vec<(&str, Option<String>)> = crate::installed::builtin()
            .iter()
            .map(|r| {
                (
                    r.name,
                    r.default_scenario.map(|(s, t)| format!("{}{t}", s())),
                )
            })
            .collect();
        let entries: Vec<(&str, Option<String>)> = builtin()
            .iter()
            .map(|e| {
                let r = e.named;
                (
                    r.name,
                    r.default_scenario.map(|(s, t)| format!("{}{t}", s())),
                )
            })
            .collect();
        assert_eq!(names, entries);
    }

    #[test]
    fn the_model_key_picks_the_entry_and_its_absence_the_first() {
        assert_eq!(
            for_scenario(&text("period_ms = 10\n")).unwrap().name(),
            "unicycle"
        );
        let di = text("model = \"double-integrator\"\n");
        assert_eq!(for_scenario(&di).unwrap().name(), "double-integrator");
        // A commented-out or nested `model` is not the key.
        let nested = text("# model = \"double-integrator\"\n[x]\nmodel = \"y\"\n");
        assert_eq!(for_scenario(&nested).unwrap().name(), "unicycle");
    }

    #[test]
    fn an_unknown_model_is_refused_with_its_line_and_the_registered_names() {
        let e = for_scenario(&text("\n\nmodel = \"bicycle\"\n")).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("s.toml:3: "), "{msg}");
        assert!(
            msg.contains("\"bicycle\" is not a registered model"),
            "{msg}"
        );
        assert!(msg.contains("\"unicycle\", \"double-integrator\""), "{msg}");
        assert!(e.downcast_ref::<BadInput>().is_some());
        let e = for_scenario(&text("model = 3\n")).unwrap_err();
        assert!(e.to_string().contains("= 3 is not a string"), "{e}");
    }
}
