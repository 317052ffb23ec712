//! Shared by the real-time test binaries: one lock so that tests starting SCHED_FIFO
//! processes run one at a time, whatever runs them (nextest, cargo test, two checkouts),
//! a fresh output directory, and what a run left behind.
// Each test binary compiles this module and uses only part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The lock the channels process tests take too.
#[allow(unused_imports)]
pub use phalanx_tests::process::process_lock;

/// A fresh, empty directory for one test's outputs.
pub fn tmp_dir(name: &str) -> PathBuf {
    phalanx_tests::process::tmp_dir("phalanx-test", name)
}

/// The process lock and a fresh directory as [`tmp_dir`]'s, removed if the test passes.
pub fn locked_dir(name: &str) -> phalanx_tests::process::LockedDir {
    phalanx_tests::process::locked_tmp_dir("phalanx-test", name)
}

/// This user's runs root, where a run's directory is while it runs (the one place that
/// says where it is: `channels::domain::runs_root`).
pub fn runs_root() -> PathBuf {
    channels::domain::runs_root().expect("this user's runs root is usable")
}

/// Run directories and shared-memory files of the launcher with process id `pid` (run ids
/// are `r<launcher pid>_...`, so other runs on the box never count).
pub fn leftovers_of(pid: u32) -> Vec<String> {
    let prefix = format!("r{pid}_");
    let mut left = Vec::new();
    for root in [runs_root(), PathBuf::from(channels::domain::SHM_DIR)] {
        if let Ok(d) = std::fs::read_dir(root) {
            left.extend(
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&prefix) || n.starts_with(&format!("phx_{prefix}"))),
            );
        }
    }
    left
}

/// Starts `phalanx ARGS` with stdin closed and its output piped.
pub fn spawn_phalanx<S: AsRef<std::ffi::OsStr>>(args: impl IntoIterator<Item = S>) -> Child {
    Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("phalanx starts")
}

/// Runs `phalanx ARGS` to its end (stdin closed, output captured) and returns its output
/// and its pid, the launcher's for [`leftovers_of`].
pub fn run_to_end(args: &[&str]) -> (Output, u32) {
    let child = spawn_phalanx(args);
    let pid = child.id();
    (child.wait_with_output().expect("phalanx ends"), pid)
}

/// Runs `phalanx ARGS --out OUT` to its end and asserts that it succeeded (its stderr
/// shown when not); returns OUT.
pub fn write_into(out: PathBuf, args: &[&str]) -> PathBuf {
    let mut all = args.to_vec();
    all.extend(["--out", out.to_str().unwrap()]);
    let (o, _) = run_to_end(&all);
    assert_eq!(
        o.status.code(),
        Some(0),
        "phalanx {all:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// `summary.json` of the run in `dir`.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).unwrap()
}

/// `trace.json` of the run in `dir`, checked against the trace event format, and what it
/// holds.
pub fn trace(dir: &Path) -> (serde_json::Value, latency_tools::trace::TraceShape) {
    let text = std::fs::read_to_string(dir.join("trace.json")).expect("trace.json written");
    let trace: serde_json::Value = serde_json::from_str(&text).expect("trace.json is JSON");
    let shape = latency_tools::trace::validate(&trace)
        .unwrap_or_else(|e| panic!("trace.json breaks the format: {e}"));
    (trace, shape)
}

/// Pid of the process whose command line holds `needle`.
pub fn find_pid(needle: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline"))
            && String::from_utf8_lossy(&cmd)
                .replace('\0', " ")
                .contains(needle)
        {
            return Some(pid);
        }
    }
    None
}

/// Whether any process of the run in `dir` (by its command line) still runs.
pub fn agents_running(dir: &Path) -> bool {
    find_pid(&format!("{}/agents/", dir.display())).is_some()
}

/// Waits until agent `id`'s first incarnation has taken `samples` samples (the ring of its
/// sample log counts the records written), then returns its pid.
pub fn wait_for_agent(dir: &Path, id: usize, samples: u64) -> i32 {
    let needle = format!("{}/agents/agent-{id}.0", dir.display());
    let log = dir.join(format!("agents/agent-{id}.0.samples.ring"));
    let start = Instant::now();
    loop {
        let count = std::fs::read(&log)
            .ok()
            .filter(|b| b.len() >= 32)
            .map(|b| u64::from_ne_bytes(b[24..32].try_into().unwrap()));
        if count.is_some_and(|c| c >= samples)
            && let Some(pid) = find_pid(&needle)
        {
            return pid;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "agent {id} never got going"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Asserts that the launcher with process id `pid` left nothing behind ([`leftovers_of`]);
/// `context`, when not empty, says which case failed.
#[track_caller]
pub fn assert_no_leftovers(pid: u32, context: &str) {
    let left = leftovers_of(pid);
    assert!(left.is_empty(), "left behind: {left:?} {context}");
}

/// The kinds of the fault events about agent `agent` in `events` (`faults.json`'s
/// `events`, or `summary.json`'s `faults`), in their order.
pub fn event_kinds(events: &serde_json::Value, agent: u64) -> Vec<&str> {
    events
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["agent"].as_u64() == Some(agent))
        .map(|e| e["kind"].as_str().unwrap())
        .collect()
}

/// Asserts that `dir` holds every file of `files`; `context` goes into the message.
#[track_caller]
pub fn assert_files(dir: &Path, files: &[&str], context: &str) {
    for f in files {
        assert!(
            dir.join(f).is_file(),
            "no {f} in {}: {context}",
            dir.display()
        );
    }
}

/// The executor's CPU per sample in `t` (`executor_cpu_ns_per_sample`), asserted above 0
/// and within `tolerance` (a fraction) of the sum of its parts by phase of the loop
/// (`executor_cpu_breakdown_ns`).
#[track_caller]
pub fn assert_breakdown_adds_up(t: &serde_json::Value, tolerance: f64) {
    let executor = t["executor_cpu_ns_per_sample"].as_f64().unwrap();
    assert!(executor > 0.0, "{t}");
    let parts = &t["executor_cpu_breakdown_ns"];
    let sum: f64 = ["wake", "drain", "publish", "plant", "records", "other"]
        .iter()
        .map(|k| parts[k].as_f64().unwrap_or_else(|| panic!("no {k}: {t}")))
        .sum();
    assert!(
        (sum - executor).abs() <= tolerance * executor,
        "parts sum to {sum} ns against {executor} ns: {t}"
    );
}

/// Runs `phalanx ARGS` to its end and asserts that it succeeded (its stderr shown when
/// not) and left no shared memory behind.
pub fn phalanx(args: &[&str]) -> Output {
    let (out, pid) = run_to_end(args);
    assert!(
        out.status.success(),
        "phalanx {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_no_leftovers(pid, "the run left shared memory behind");
    out
}

/// A seed-000 `trajectories.csv`: (t_s text, agent) -> [position, velocity, reference,
/// estimate].
pub type Rows = std::collections::BTreeMap<(String, u32), [f64; 4]>;

/// The rows of the seed-000 `trajectories.csv` in `dir`.
pub fn seed_000_rows(dir: &Path) -> Rows {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,agent,position,velocity,reference,estimate")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v = |i: usize| f[i].parse().unwrap_or(f64::NAN);
            (
                (f[0].to_string(), f[1].parse().unwrap()),
                [v(2), v(3), v(4), v(5)],
            )
        })
        .collect()
}
