//! `phalanx replay` of real runs (issue 26): a run with delay and loss injection, a
//! follower killed and restarted and a leader that stops replays identical with either
//! plant clock; a record changed after the run is reported at its agent, sample and
//! column; a "what if" runs the iterated observers on the run's timing and refuses
//! another topology; a schedule that is missing, cut, of another format version or of another
//! model is refused (exit 2) naming the file, before anything is written.

mod common;

use std::path::{Path, PathBuf};

use agents::runner::Logged;
use agents::unicycle::UnicycleRecord;
use common::{locked_dir, run_to_end};

/// Runs `phalanx ARGS`: its exit code, stdout and stderr.
fn phalanx(args: &[&str]) -> (Option<i32>, String, String) {
    let (o, _) = run_to_end(args);
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A run of the default scenario (delay uniform up to M T, 10 % loss) into `out`.
fn run(out: &Path, extra: &[&str]) {
    let mut args = vec!["run", "--quiet", "--out", s(out)];
    args.extend(extra);
    let (code, _, stderr) = phalanx(&args);
    assert!(
        out.join("summary.json").exists(),
        "the run wrote no summary (exit {code:?}): {stderr}"
    );
}

fn replay(dir: &Path, out: &Path) -> (Option<i32>, String, String) {
    phalanx(&["replay", s(dir), "--out", s(out)])
}

#[test]
fn a_run_with_loss_a_restarted_follower_and_a_stopped_leader_replays_identical() {
    let dir = locked_dir("replay-faults");
    for clock in ["ideal", "wall"] {
        let run_dir = dir.join(clock);
        // Agent 1 is killed at 1 s and restarted; the leader is killed at 2.5 s and,
        // as the default scenario says, not restarted: the followers coast, stop
        // safely, and the run ends.
        let args = ["--duration", "4", "--plant-clock", clock];
        run(
            &run_dir,
            &[&args[..], &["--kill", "1@1", "--kill", "0@2.5"]].concat(),
        );
        let s_run = common::summary(&run_dir);
        assert_eq!(s_run["agents"][1]["restarts"], 1, "{clock}: {s_run}");
        let out = dir.join(format!("{clock}-replay"));
        let (code, stdout, stderr) = replay(&run_dir, &out);
        assert_eq!(code, Some(0), "{clock}: {stdout}{stderr}");
        assert!(stdout.starts_with("identical: "), "{clock}: {stdout}");
        // A normal run directory: the same restarts, and `report` reads it.
        let s_out = common::summary(&out);
        assert_eq!(s_out["agents"][1]["restarts"], 1, "{clock}: {s_out}");
        // Timing is the run's, not recomputed: its CPU per sample, and the launcher's
        // events (the kills, the restart, the leader lost).
        for a in 0..3 {
            let cpu = |s: &serde_json::Value| s["agents"][a]["cpu_per_sample"].clone();
            assert_eq!(cpu(&s_out), cpu(&s_run), "{clock}: agent {a}");
            assert!(
                cpu(&s_run)["total"]["mean_us"].as_f64() > Some(0.0),
                "{s_run}"
            );
        }
        let events = |d: &Path| {
            let text = std::fs::read_to_string(d.join("faults.json")).unwrap();
            serde_json::from_str::<serde_json::Value>(&text).unwrap()["events"].clone()
        };
        assert_eq!(events(&out), events(&run_dir), "{clock}");
        assert!(events(&run_dir).as_array().is_some_and(|e| e.len() >= 3));
        assert_eq!(s_out["scenario_file"], s(&run_dir.join("scenario.toml")));
        let (code, _, stderr) = phalanx(&["report", s(&out)]);
        assert_eq!(code, Some(0), "{clock}: {stderr}");
    }
}

/// Copies the run directory `from` to `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let (p, q) = (e.path(), to.join(e.file_name()));
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// The 64-byte header of a record log, then its records.
const LOG_HEADER: usize = 64;

/// Rewrites the `u32` word `i` of the schedule of `agent` in run `dir`.
fn edit_schedule_word(dir: &Path, agent: usize, i: usize, value: u32) {
    let path = dir.join(format!("agents/agent-{agent}.0.schedule"));
    let mut bytes = std::fs::read(&path).unwrap();
    let at = LOG_HEADER + 4 * i;
    bytes[at..at + 4].copy_from_slice(&value.to_ne_bytes());
    std::fs::write(&path, bytes).unwrap();
}

/// Changes column `x` of record `i` of `agent`'s samples in run `dir`; returns its k.
fn edit_x(dir: &Path, agent: usize, i: usize) -> u64 {
    let path = dir.join(format!("agents/agent-{agent}.0.samples"));
    let mut bytes = std::fs::read(&path).unwrap();
    let size = size_of::<Logged<UnicycleRecord>>();
    let record = LOG_HEADER + i * size;
    let k_at = record + std::mem::offset_of!(Logged<UnicycleRecord>, k);
    let k = u64::from_ne_bytes(bytes[k_at..k_at + 8].try_into().unwrap());
    let x_at = record
        + std::mem::offset_of!(Logged<UnicycleRecord>, record)
        + std::mem::offset_of!(UnicycleRecord, state);
    let x = f64::from_ne_bytes(bytes[x_at..x_at + 8].try_into().unwrap());
    bytes[x_at..x_at + 8].copy_from_slice(&(x + 1e-9).to_ne_bytes());
    std::fs::write(&path, bytes).unwrap();
    k
}

/// Replays the copy `name` of `run_dir` made bad by `spoil`: exit 2, an error naming
/// `file` and saying `says`, and no replay written.
fn refused(
    dir: &Path,
    run_dir: &Path,
    name: &str,
    spoil: impl Fn(&Path),
    (file, says): (&str, &str),
) {
    let bad = dir.join(name);
    copy_dir(run_dir, &bad);
    spoil(&bad);
    let out: PathBuf = dir.join(format!("{name}-replay"));
    let (code, stdout, stderr) = replay(&bad, &out);
    assert_eq!(code, Some(2), "{name}: {stdout}{stderr}");
    assert!(
        stderr.contains(file) && stderr.contains(says),
        "{name}: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    assert!(
        !out.exists(),
        "{name}: a refused replay wrote {}",
        out.display()
    );
}

#[test]
fn a_changed_record_diverges_at_its_agent_sample_and_column_and_bad_schedules_are_refused() {
    let dir = locked_dir("replay-checks");
    let run_dir = dir.join("run");
    run(&run_dir, &["--duration", "2"]);
    let changed = dir.join("changed");
    copy_dir(&run_dir, &changed);
    let k = edit_x(&changed, 2, 40);
    let (code, stdout, stderr) = replay(&changed, &dir.join("changed-replay"));
    assert_eq!(code, Some(1), "{stdout}{stderr}");
    assert!(
        stderr.contains(&format!("diverged: agent 2, sample {k} ")) && stderr.contains(", x: "),
        "{stderr}"
    );
    // "What if": the iterated observers on the run's timing, a normal run directory;
    // another topology is refused, naming why.
    let observer = dir.join("observer");
    let (code, stdout, stderr) = phalanx(&[
        "replay",
        s(&run_dir),
        "--mode",
        "observer",
        "--out",
        s(&observer),
    ]);
    assert_eq!(code, Some(0), "{stdout}{stderr}");
    assert!(stdout.starts_with("what if: "), "{stdout}");
    assert_eq!(common::summary(&observer)["mode"], "observer");
    // The other controller's own CPU is measured in the replay, not left at 0.
    let law = &common::summary(&observer)["agents"][1]["cpu_per_sample"]["total"]["mean_us"];
    assert!(law.as_f64() > Some(0.0), "{law}");
    let text = std::fs::read_to_string(run_dir.join("scenario.toml")).unwrap();
    let chain = dir.join("chain.toml");
    std::fs::write(&chain, text.replace("star:3", "chain:3")).unwrap();
    let (code, _, stderr) = phalanx(&[
        "replay",
        s(&run_dir),
        "--scenario",
        s(&chain),
        "--out",
        s(&dir.join("chain")),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("keeps the run's topology"), "{stderr}");
    let schedule = "agent-0.0.schedule";
    refused(
        &dir,
        &run_dir,
        "missing",
        |d| std::fs::remove_file(d.join("agents").join(schedule)).unwrap(),
        (schedule, "missing"),
    );
    refused(
        &dir,
        &run_dir,
        "version",
        |d| edit_schedule_word(d, 0, 2, 99),
        (schedule, "format version 99"),
    );
    // The model's name ("unicycle", words 14 and 15) made "xnicycle".
    refused(
        &dir,
        &run_dir,
        "model",
        |d| edit_schedule_word(d, 0, 14, u32::from_le_bytes(*b"xnic")),
        (schedule, "model \"xnicycle\""),
    );
    // Cut inside a row, flushed file and ring alike.
    refused(
        &dir,
        &run_dir,
        "cut",
        |d| {
            for f in [schedule.to_string(), format!("{schedule}.ring")] {
                let p = d.join("agents").join(f);
                let len = std::fs::metadata(&p).unwrap().len();
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(&p)
                    .unwrap()
                    .set_len(len - 6)
                    .unwrap();
            }
        },
        (schedule, "shorter"),
    );
}
