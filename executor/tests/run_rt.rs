//! `phalanx run` with real processes and real shared memory (issue 5). These tests start
//! SCHED_FIFO processes, so they are in the serialized `realtime` nextest group (binary
//! names ending in `_rt`); none is timed: each waits for its outcome and then asserts it.

mod common;

use common::{assert_no_leftovers, locked_dir, run_to_end, runs_root, summary, tmp_dir};
use phalanx_tests::process::cli;

use std::path::Path;
use std::process::{Command, Output, Stdio};

fn phalanx() -> Command {
    Command::new(env!("CARGO_BIN_EXE_phalanx"))
}

fn run(args: &[&str]) -> Output {
    run_with_pid(args).0
}

/// Runs phalanx and returns its output and its pid; prints the output when it failed.
fn run_with_pid(args: &[&str]) -> (Output, u32) {
    let (out, pid) = run_to_end(args);
    if !out.status.success() {
        eprintln!("stdout: {}", String::from_utf8_lossy(&out.stdout));
        eprintln!("stderr: {}", String::from_utf8_lossy(&out.stderr));
    }
    (out, pid)
}

/// Median distance error of `agent` from trajectories.csv over `t >= after_s`.
fn steady_median_error(dir: &Path, agent: u32, after_s: f64) -> f64 {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let mut e: Vec<f64> = text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let t: f64 = f[0].parse().ok()?;
            (f[1].parse::<u32>().ok()? == agent && t >= after_s).then_some(())?;
            Some(f[7].parse::<f64>().ok()?.hypot(f[8].parse::<f64>().ok()?))
        })
        .collect();
    assert!(!e.is_empty(), "no steady samples of agent {agent}");
    e.sort_by(f64::total_cmp);
    e[e.len() / 2]
}

fn runs_now() -> Vec<String> {
    std::fs::read_dir(runs_root())
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

/// The executor's own CPU per sample of one agent of `summary.json`: measured, one value per
/// undisturbed sample, broken down into the loop's phases that add up to it.
fn assert_executor_cpu_measured(a: &serde_json::Value) {
    // The executor's own time per sample is measured in every agent, apart from the
    // control code's (no bound: awake time on a VM carries the host's stalls).
    let executor = &a["cpu_per_sample"]["executor"];
    assert!(executor["p50_us"].as_f64().is_some_and(|v| v > 0.0), "{a}");
    // One executor value per sample: both figures are read on the one monotonic clock.
    let counted = a["metrics"]["cpu_executor"]["count"].as_u64().unwrap();
    let samples = a["samples"].as_u64().unwrap();
    assert!(
        counted <= samples && counted * 10 >= samples * 9,
        "one executor CPU value per undisturbed sample: {counted} of {samples}: {a}"
    );
    assert!(a["executor_cpu_ns_per_sample"].as_u64().is_some(), "{a}");
    // Where it goes: the loop's phases, adding up to it; the whole process's CPU too.
    // Medians of the parts need not add up to the median of the whole: within a fifth
    // (a loaded 2-core box moves them apart by about a tenth).
    common::assert_breakdown_adds_up(a, 0.2);
    assert!(
        a["process_cpu_ns_per_sample"]
            .as_u64()
            .is_some_and(|v| v > 0),
        "{a}"
    );
}

#[test]
fn default_scenario_converges_on_real_processes_in_10_s() {
    let dir = locked_dir("default");
    let (out, launcher) = run_with_pid(&cli("run --out {} --duration 10 --quiet", &[&dir]));
    assert!(out.status.success(), "phalanx run failed");
    let s = summary(&dir);
    assert_eq!(s["agents"].as_array().unwrap().len(), 3);
    for a in s["agents"].as_array().unwrap() {
        assert!(
            a["pid"].as_u64().is_some(),
            "every agent ran as its own process: {a}"
        );
        // Every release of the 10 s is accounted for: taken, or skipped after an overrun.
        let taken = a["samples"].as_u64().unwrap() + a["skipped_releases"].as_u64().unwrap();
        assert!(taken >= 490, "{a}");
        assert_executor_cpu_measured(a);
        // With the wall plant clock a VM stall (tens to hundreds of ms here under load)
        // moves the plant off its prediction for a few samples, so peaks and even the RMS
        // say more about the host than about the formation; the median error over the
        // steady window says whether the formation holds.
        let id = a["id"].as_u64().unwrap() as u32;
        let median = steady_median_error(&dir, id, s["steady_after_s"].as_f64().unwrap());
        assert!(median < 0.01, "agent {id} steady median error {median} m");
    }
    // trace.json: a 10 s run lies in the default windows (the first 10 s, the last 2 s)
    // whole, so every sample has its slice, with the loop's phases inside.
    let (trace, shape) = common::trace(&dir);
    assert_eq!(shape.named, vec![0, 1, 2]);
    for a in s["agents"].as_array().unwrap() {
        let id = a["id"].as_u64().unwrap() as u32;
        assert_eq!(
            shape.samples.get(&id).copied().unwrap_or(0) as u64,
            a["samples"].as_u64().unwrap(),
            "one sample slice per recorded sample of agent {id}"
        );
    }
    assert!(shape.flows > 0, "no packet flow in the trace");
    let phases = trace["traceEvents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["ph"] == "X" && e["name"] == "step")
        .count();
    assert_eq!(phases as u64, s["totals"]["samples"].as_u64().unwrap());
    assert!(
        s["files"]
            .as_array()
            .unwrap()
            .contains(&"trace.json".into())
    );
    let pids: Vec<u64> = s["agents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["pid"].as_u64().unwrap())
        .collect();
    assert!(pids[0] != pids[1] && pids[1] != pids[2]);
    assert_no_leftovers(launcher, "");
}

#[test]
fn agent_refused_sched_fifo_still_runs_and_says_so() {
    let _lock = common::process_lock();
    // RLIMIT_RTPRIO 0 and no CAP_SYS_NICE: sched_setscheduler is refused even for root
    // once the capability is dropped, so drop it with setpriv when it exists.
    let setpriv = Path::new("/usr/bin/setpriv");
    if !setpriv.exists() {
        panic!("/usr/bin/setpriv is needed (Debian package util-linux)");
    }
    let dir = tmp_dir("nofifo");
    let out = Command::new(setpriv)
        .args(["--inh-caps=-sys_nice", "--bounding-set=-sys_nice", "--"])
        .arg(env!("CARGO_BIN_EXE_phalanx"))
        .args([
            "run",
            "--out",
            dir.to_str().unwrap(),
            "--duration",
            "2",
            "--quiet",
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "run failed: {stderr}");
    assert!(
        stderr.contains("running SCHED_OTHER"),
        "no warning: {stderr}"
    );
    let s = summary(&dir);
    for a in s["agents"].as_array().unwrap() {
        assert!(a["priority"].is_null(), "{a}");
        assert!(a["samples"].as_u64().unwrap() > 50);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// (agent, t) -> (v, w) from a trajectories.csv.
fn inputs(dir: &Path) -> std::collections::BTreeMap<(u32, String), (f64, f64)> {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, agent, v, w) = (col("t"), col("agent"), col("v"), col("w"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[agent].parse().unwrap(), f[t].to_string()),
                (f[v].parse().unwrap(), f[w].parse().unwrap()),
            )
        })
        .collect()
}

#[test]
fn ideal_plant_clock_reproduces_the_simulator_inputs() {
    let _lock = common::process_lock();
    let (real, sim) = (tmp_dir("ideal-real"), tmp_dir("ideal-sim"));
    let common = ["--duration", "4", "--seed", "11"];
    let out = run(&[
        &cli("run --plant-clock ideal --quiet --out {}", &[&real])[..],
        &common,
    ]
    .concat());
    assert!(out.status.success());
    let out = run(&[&["simulate", "--out", sim.to_str().unwrap()][..], &common].concat());
    assert!(out.status.success());
    let (a, b) = (inputs(&real), inputs(&sim));
    assert_eq!(
        a.len(),
        b.len(),
        "the real run and the simulation took different samples"
    );
    let mut worst: f64 = 0.0;
    for (key, (v, w)) in &a {
        let (v2, w2) = b
            .get(key)
            .unwrap_or_else(|| panic!("sample {key:?} missing in the simulation"));
        worst = worst.max((v - v2).abs()).max((w - w2).abs());
    }
    assert!(worst < 1e-9, "inputs differ by {worst}");
    let _ = std::fs::remove_dir_all(&real);
    let _ = std::fs::remove_dir_all(&sim);
}

fn mean_age_us(s: &serde_json::Value) -> f64 {
    let mut ages = Vec::new();
    for a in s["agents"].as_array().unwrap() {
        for (name, m) in a["metrics"].as_object().unwrap() {
            if name.starts_with("age_from_") {
                ages.push(m["mean_us"].as_f64().unwrap());
            }
        }
    }
    assert!(!ages.is_empty(), "no packet ages recorded");
    ages.iter().sum::<f64>() / ages.len() as f64
}

#[test]
fn pipeline_offsets_give_younger_packets_than_spread() {
    let _lock = common::process_lock();
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/triangle-chain-local.toml"
    );
    let mut means = Vec::new();
    for policy in ["pipeline", "spread"] {
        let dir = tmp_dir(policy);
        let out = run(&[
            "run",
            scenario,
            "--policy",
            policy,
            "--duration",
            "3",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{policy} run failed");
        means.push(mean_age_us(&summary(&dir)));
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(
        means[0] < means[1],
        "pipeline {} us vs spread {} us",
        means[0],
        means[1]
    );
}

/// `--warm-us`: every agent wakes early and spins to its release, and says how long; the
/// check samples compare the figures with the thread clock; a lead above 10 ms is refused.
#[test]
fn a_warmed_run_counts_its_warm_up_and_checks_its_figures() {
    let dir = locked_dir("warm");
    let out = run(&cli(
        "run --duration 3 --warm-us 200 --quiet --trace-seconds 0 --out {}",
        &[&dir],
    ));
    assert!(out.status.success());
    let s = summary(&dir);
    assert_eq!(
        s["schema_version"], 2,
        "cpu figures are awake time: schema 2"
    );
    for a in s["agents"].as_array().unwrap() {
        let warm = a["warm_ns_per_sample"].as_u64().unwrap();
        // At most the lead (a wake-up later than it spins not at all).
        assert!(warm <= 200_000, "{a}");
        let check = &a["cpu_check"];
        // 3 s at 50 Hz: 150 samples, one in 32 checked.
        assert!(check["samples"].as_u64().is_some_and(|n| n >= 4), "{check}");
        assert!(
            check["thread_ns"].as_u64().is_some_and(|n| n > 0),
            "{check}"
        );
        assert!(a["metrics"]["cpu_check_gap"]["count"].as_u64() == check["samples"].as_u64());
    }
    let warmed: u64 = (s["agents"].as_array().unwrap().iter())
        .map(|a| a["warm_ns_per_sample"].as_u64().unwrap())
        .sum();
    assert!(warmed > 0, "some agent woke before its release and spun");
    let refused = run(&["run", "--warm-us", "20000", "--duration", "1"]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--warm-us"));
}

#[test]
fn sigint_stops_every_agent_and_removes_shared_memory() {
    let dir = locked_dir("sigint");
    let mut child = phalanx()
        .args([
            "run",
            "--duration",
            "60",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the run's domain exists and its agents have started.
    let started = std::time::Instant::now();
    let launcher = child.id();
    loop {
        let new: Vec<String> = runs_now()
            .into_iter()
            .filter(|r| r.starts_with(&format!("r{launcher}_")))
            .collect();
        let has_agents = new.iter().any(|r| {
            std::fs::read_dir(runs_root().join(r))
                .map(|d| d.count() > 1)
                .unwrap_or(false)
        });
        if has_agents && started.elapsed().as_secs() >= 3 {
            break;
        }
        assert!(started.elapsed().as_secs() < 60, "the run never started");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "exit code says interrupted");
    let s = summary(&dir);
    for a in s["agents"].as_array().unwrap() {
        let pid = a["pid"].as_u64().expect("pid recorded") as i32;
        // SAFETY: signal 0 only asks whether the process exists.
        let alive = unsafe { libc::kill(pid, 0) } == 0;
        assert!(!alive, "agent process {pid} still alive");
        assert!(
            a["samples"].as_u64().unwrap() > 0,
            "records of the interrupted run were kept"
        );
    }
    assert_no_leftovers(launcher, "");
}

#[test]
fn phalanx_without_a_command_runs_the_default_scenario_with_every_file_of_phalanx_run() {
    let _lock = common::process_lock();
    let cwd = tmp_dir("bare-command");
    let child = phalanx()
        .current_dir(&cwd)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The README's main job: the default scenario into out/default-triangle-star/. Stopped
    // once its agents have run a second; a stopped run writes every file all the same.
    let dir = cwd.join("out/default-triangle-star");
    let ring = dir.join("agents/agent-0.0.samples.ring");
    let started = std::time::Instant::now();
    loop {
        let samples = std::fs::read(&ring)
            .ok()
            .filter(|b| b.len() >= 32)
            .map_or(0, |b| u64::from_ne_bytes(b[24..32].try_into().unwrap()));
        if samples >= 50 {
            break;
        }
        assert!(started.elapsed().as_secs() < 60, "the run never started");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    let files = [
        "summary.json",
        "report.html",
        "trajectories.csv",
        "trace.json",
    ];
    common::assert_files(&dir, &files, &stderr);
    let s = summary(&dir);
    assert_eq!(s["trace"]["span"], "10,2", "{}", s["trace"]);
    let _ = std::fs::remove_dir_all(&cwd);
}

/// Runs `phalanx ARGS` to its end and returns its exit code and the peak resident memory
/// of the launcher (`ru_maxrss` of the process, whose agents are far smaller), kB.
fn run_with_peak_rss(args: &[&str]) -> (Option<i32>, i64) {
    let child = phalanx()
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut status = 0;
    // SAFETY: a zeroed rusage for wait4 to fill, for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32, "wait4");
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    (code, usage.ru_maxrss)
}

#[test]
fn the_launchers_memory_does_not_grow_with_the_runs_length() {
    let _lock = common::process_lock();
    // 16 agents at 1 kHz: the launcher held about 700 B per sample it merged, so 10 s more
    // made it about 110 MB larger; streaming the logs into the files keeps it flat. The short
    // run lasts 3 s because the first second is still the launcher's warm-up (release build on
    // the test box: 128 MB after 1 s, 151 MB after 4 s and 8 s, 144 MB after 41 s).
    let dir = tmp_dir("memory-flat");
    let mut peaks = Vec::new();
    for duration_s in [3.0, 13.0] {
        let text = <agents::unicycle::Unicycle as executor::Executable>::scale_scenario(
            16, 1000.0, duration_s,
        )
        .unwrap();
        let file = dir.join(format!("star16-{duration_s}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = dir.join(format!("out-{duration_s}"));
        let (code, peak_kb) = run_with_peak_rss(&cli(
            "run {} --quiet --trace-seconds 0 --on-fault abandon --out {}",
            &[&file, &out],
        ));
        assert!(
            matches!(code, Some(0 | 1)),
            "the {duration_s} s run: {code:?}"
        );
        let samples: u64 = summary(&out)["agents"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a["samples"].as_u64().unwrap())
            .sum();
        eprintln!("{duration_s} s: {samples} samples, launcher peak {peak_kb} kB");
        peaks.push((samples, peak_kb));
    }
    let (short, long) = (peaks[0], peaks[1]);
    // A loaded box runs fewer samples than planned (a CI run merged 95,521 more, not 160,000),
    // so the bound is per sample merged: the old leak was about 700 B, flat is noise of a few
    // MB over the whole run.
    let extra = long.0.saturating_sub(short.0);
    assert!(extra > 50_000, "too few samples to tell: {peaks:?}");
    let grown_b = long.1.saturating_sub(short.1) as f64 * 1024.0;
    assert!(
        grown_b / (extra as f64) < 250.0,
        "the launcher grew by {} kB for {extra} samples more ({:.0} B each): {peaks:?}",
        long.1 - short.1,
        grown_b / extra as f64
    );
    let _ = std::fs::remove_dir_all(&dir);
}
