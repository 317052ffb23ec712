//! The visibility rule kept on real processes: with the ideal plant clock, a run of a
//! model whose input uses the neighbours' newest packets, over a network that delays,
//! reorders and loses them, writes what `simulate` writes, value for value, up to the
//! first packet the run reports late (a host stall); without one, everywhere.

mod common;

use std::path::{Path, PathBuf};

use common::{locked_dir, phalanx, seed_000_rows as rows, summary};
use phalanx_tests::process::cli;

/// Seed 000's velocity consensus in a ring of three (each agent's input is a sum over
/// its neighbours' newest velocities), for 4 s at T = 10 ms, with random offsets and a
/// uniform delay of up to 30 ms with 10 % loss on every edge.
fn scenario(dir: &Path) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ring3-velocity.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.replace("duration_s = 40.0", "duration_s = 4.0");
    assert!(
        text.contains("duration_s = 4.0"),
        "the scenario changed: {text}"
    );
    let network = "\n[offsets]\npolicy = \"random\"\nseed = 5\n\n[network]\ndelay = { kind = \"uniform\", min_ms = 0.0, max_ms = 30.0 }\nloss = 0.1\nseed = 3\n";
    let file = dir.join("ring3-lossy.toml");
    std::fs::write(&file, text + network).unwrap();
    file
}

/// The earliest instant, s, at which some agent's `simulate` would have used a packet
/// the run reports late (infinity when none was), and how many it reports.
fn first_late_s(dir: &Path) -> (f64, u64) {
    let s = summary(dir);
    let period_s = s["T_s"].as_f64().unwrap_or(0.01);
    let mut first = f64::INFINITY;
    let mut count = 0;
    for a in s["agents"].as_array().unwrap() {
        count += a["late_packets"].as_u64().expect("late_packets per agent");
        let offset_s = a["offset_ns"].as_f64().unwrap() * 1e-9;
        for l in a["late_packets_first"].as_array().unwrap() {
            let due = l["due_sample"].as_f64().unwrap() * period_s + offset_s;
            first = first.min(due);
        }
    }
    (first, count)
}

#[test]
fn with_the_ideal_plant_a_run_over_a_lossy_network_uses_the_packets_simulate_uses() {
    let dir = locked_dir("visibility");
    let file = scenario(&dir);
    let (real, sim) = (dir.join("real"), dir.join("sim"));
    phalanx(&cli("simulate {} --out {}", &[&file, &sim]));
    let b = rows(&sim);
    // A host stall early in the run leaves little to compare: run again, at most twice.
    let (mut late_s, mut late) = (0.0, 0);
    for attempt in 1..=3 {
        let _ = std::fs::remove_dir_all(&real);
        phalanx(&cli(
            "run {} --plant-clock ideal --quiet --out {}",
            &[&file, &real],
        ));
        (late_s, late) = first_late_s(&real);
        if late_s >= 1.0 {
            break;
        }
        eprintln!("attempt {attempt}: {late} late packet(s), the first due at {late_s:.3} s");
    }
    let a = rows(&real);
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        b.keys().collect::<Vec<_>>(),
        "the run and the simulation took different samples"
    );
    let (mut same, mut differ_before) = (0, Vec::new());
    for (key, row) in &a {
        let t_s: f64 = key.0.parse().unwrap();
        // Bit for bit (an empty cell reads as NaN, the same in both).
        let bits = |r: &[f64; 4]| r.map(f64::to_bits);
        if t_s < late_s - 1e-6 {
            if bits(row) == bits(&b[key]) {
                same += 1;
            } else {
                differ_before.push((key.clone(), *row, b[key]));
            }
        }
    }
    eprintln!("{same} samples identical; {late} late packet(s), the first due at {late_s} s");
    assert!(
        differ_before.is_empty(),
        "{} samples differ before the first late packet (due at {late_s} s), the first {:?}",
        differ_before.len(),
        differ_before.first()
    );
    // Without a stall in the first second, over a hundred samples per agent compared.
    assert!(late_s < 1.0 || same > 300, "only {same} samples compared");
    // The network mattered: packets were lost, and reordered or held back past a sample
    // (fewer made visible than sent).
    let run = summary(&real);
    let counters = |a: &serde_json::Value, c: &str| a["counters"][c].as_u64().unwrap();
    let agents = run["agents"].as_array().unwrap();
    assert!(
        agents.iter().any(|a| counters(a, "drops") > 0),
        "nothing lost"
    );
    let shown: u64 = agents
        .iter()
        .map(|a| counters(a, "packets_delivered"))
        .sum();
    let sent = agents
        .iter()
        .map(|a| 2 * counters(a, "samples"))
        .sum::<u64>();
    assert!(shown < sent * 3 / 4, "{shown} of {sent} packets shown");
}
