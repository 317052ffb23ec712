//! `phalanx simulate --continuous` of seed-000 scenarios (`model = "double-integrator"`):
//! the whole network integrated by RK4, the reference the sampled agents (simulated
//! through the one path, as every model) are held to.

use std::fmt::Write as _;
use std::path::Path;

use agents::laplacian::scenario::Scenario;
use agents::laplacian::summary::ConsensusSummary;
use agents::number::{fixed, number};
use anyhow::Context as _;

use crate::scenario_file::ScenarioText;

/// The RK4 reference of the scenario's network, its files in `out/<file stem>-sim`.
pub fn continuous(st: &ScenarioText, args: &crate::request::SimulateArgs) -> anyhow::Result<()> {
    let dir = crate::scenario_file::sim_out_dir(args.out.clone(), &crate::request::stem(&st.name));
    let _claim = args.claim(&dir)?;
    // `--duration` and `--seed` apply as on processes; the seed-001 flags are refused.
    let scenario = super::seed_000(st, &args.overrides.overrides())?;
    write(&st.name, scenario, &dir, args.json)
}

/// Integrates `scenario` and writes `summary.json`, `trajectories.csv` and `report.html`
/// into `out_dir`; prints a short table, or the summary as JSON when `json` is set.
fn write(
    path_for_messages: &str,
    scenario: Scenario,
    out_dir: &Path,
    json: bool,
) -> anyhow::Result<()> {
    crate::out_dir::create(out_dir)?;
    let trajectory = scenario.run();
    let summary = ConsensusSummary::new(&scenario, &trajectory);
    let written = latency_tools::consensus::write_outputs(
        out_dir,
        &summary,
        &scenario.description,
        &trajectory,
    )
    .with_context(|| format!("writing the outputs of scenario '{path_for_messages}'"))?;
    if json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        out!("{}", table(&summary));
        for path in written {
            outln!("wrote {}", path.display());
        }
    }
    Ok(())
}

pub(super) fn table(s: &ConsensusSummary) -> String {
    let mut out = String::new();
    let observer = match &s.observer_gain {
        Some(g) => format!("Luenberger observer, G = {g:?}"),
        None => "full state".into(),
    };
    let _ = writeln!(
        out,
        "{}: {} consensus on {} (N = {}, leader {}, k = {}, sat {}), {observer}",
        s.scenario,
        s.consensus,
        s.graph,
        s.n,
        s.leader,
        number(s.gain),
        number(s.saturation)
    );
    let _ = writeln!(
        out,
        "t = {} s: centre {}, reference {}, centre error {:.3e}, peak |u| {}",
        number(s.duration_s),
        fixed(s.final_centre, 6),
        fixed(s.final_reference, 6),
        s.centre_tracking_error,
        fixed(s.peak_input, 4)
    );
    let _ = writeln!(
        out,
        "{:>5} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "agent", "position", "velocity", "consensus", "tracking", "observer"
    );
    for a in &s.agents {
        let [agent, rest @ ..] = a.cells();
        let rest: Vec<String> = rest.iter().map(|c| format!("{c:>12}")).collect();
        let _ = writeln!(out, "{agent:>5} {}", rest.join(" "));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    use agents::laplacian::scenario::SEED_000 as SCENARIOS;

    fn out_dir(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("phalanx-{name}-{}", std::process::id()))
    }

    /// `phalanx simulate` of `text` into `dir` with `--json`: sampled through the one
    /// path (every `decimate`th sample written), or the RK4 reference when `continuous`.
    fn simulate(
        name: &str,
        text: &str,
        dir: &Path,
        (continuous, decimate): (bool, u64),
    ) -> anyhow::Result<()> {
        let st = ScenarioText {
            name: name.into(),
            text: text.into(),
        };
        let args = crate::request::SimulateArgs {
            out: Some(dir.to_path_buf()),
            overwrite: true,
            json: true,
            decimate,
            continuous,
            ..Default::default()
        };
        crate::cmd::run_model::simulate_model::<agents::laplacian::sampled::DoubleIntegrator>(
            &st, &args,
        )
    }

    #[test]
    fn ring3_scenarios_of_figs_2_to_5_run_and_write_their_three_files() {
        for (name, text) in SCENARIOS {
            let dir = out_dir(name);
            simulate(name, text, &dir, (true, 1)).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            for file in ["summary.json", "trajectories.csv", "report.html"] {
                assert!(dir.join(file).is_file(), "{name}: {file} missing");
            }
            let summary: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                    .unwrap();
            assert_eq!(summary["model"], "double-integrator");
            // Constant references (the position cases) are reached exactly (Lemma 2); the
            // sine of the velocity cases leaves the small bias of section V.
            let bound = if name.contains("position") { 1e-6 } else { 0.5 };
            let consensus = summary["max_consensus_error"].as_f64().unwrap();
            assert!(consensus < bound, "{name}: {summary}");
            if name.contains("observer") {
                assert!(
                    summary["max_observer_error"].as_f64().unwrap() < 1e-9,
                    "{name}"
                );
                assert_eq!(
                    summary["observer_gain"],
                    serde_json::json!([9.0, 26.0, 25.0])
                );
            }
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn sampled_runs_write_the_reference_files_and_approach_it() {
        for (name, text) in SCENARIOS {
            let (dir, reference) = (out_dir(&format!("s-{name}")), out_dir(&format!("c-{name}")));
            simulate(name, text, &dir, (false, 5)).unwrap();
            simulate(name, text, &reference, (true, 1)).unwrap();
            let summary = |d: &std::path::Path| -> serde_json::Value {
                serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap())
                    .unwrap()
            };
            let (s, c) = (summary(&dir), summary(&reference));
            assert_eq!(s["integration"], "sampled");
            assert_eq!(c["integration"], "continuous");
            assert_eq!(
                s["schema_version"],
                agents::laplacian::summary::SCHEMA_VERSION
            );
            for key in [
                "agents",
                "max_consensus_error",
                "max_tracking_error",
                "peak_input",
            ] {
                assert!(s.get(key).is_some(), "{name}: summary lacks {key}");
            }
            let gap =
                (s["final_centre"].as_f64().unwrap() - c["final_centre"].as_f64().unwrap()).abs();
            assert!(
                gap < 0.01,
                "{name}: sampled centre {gap} from the reference"
            );
            let csv = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
            let mut lines = csv.lines();
            assert_eq!(
                lines.next(),
                Some("t_s,agent,position,velocity,reference,estimate")
            );
            // 40 s at T = 10 ms: samples 0, 5, 10, ... and the last, three agents each.
            assert_eq!(lines.count(), 3 * (4000_usize.div_ceil(5) + 1), "{name}");
            std::fs::remove_dir_all(&dir).unwrap();
            std::fs::remove_dir_all(&reference).unwrap();
        }
    }

    #[test]
    fn bad_scenario_is_bad_input_naming_the_file_and_field() {
        let text = SCENARIOS[0].1.replacen("gain = 1.0", "gain = -2.0", 1);
        let err = simulate("my.toml", &text, &out_dir("bad"), (true, 1)).unwrap_err();
        assert!(err.downcast_ref::<crate::exit::BadInput>().is_some());
        let message = err.to_string();
        assert!(
            message.contains("my.toml") && message.contains("gain = -2"),
            "{message}"
        );
    }
}
