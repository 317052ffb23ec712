//! `simulate` of the embedded default through the binary, in virtual time: its files are
//! written and the agents agree at the end.

use std::collections::BTreeMap;
use std::process::Command;

#[test]
fn simulate_writes_its_files_and_the_agents_reach_consensus() {
    let out = std::env::temp_dir().join(format!(
        "{}-test-{}",
        env!("CARGO_PKG_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_{{name}}"))
        .arg("simulate")
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(out.join("summary.json").is_file());
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let mut rows = csv.lines();
    assert_eq!(rows.next(), Some("t_s,agent,state,input,disagreement,safe_stop"));
    // Each agent's last state: within 1 % of the initial spread (9) of each other.
    let last: BTreeMap<&str, f64> = rows
        .map(|row| row.split(',').collect::<Vec<_>>())
        .map(|cells| (cells[1], cells[2].parse().unwrap()))
        .collect();
    assert_eq!(last.len(), 6, "{last:?}");
    let (lo, hi) = last.values().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    assert!(hi - lo < 0.09, "{last:?}");
    let _ = std::fs::remove_dir_all(&out);
}
