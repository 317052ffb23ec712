//! Odd command lines and odd files are bad input: exit code 2 and a message that says what
//! is wrong, never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

use phalanx_tests::process::cli;

const PHALANX: &str = env!("CARGO_BIN_EXE_phalanx");

/// A scratch directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("phalanx-cli-{}-{tag}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs `phalanx <args>`, asserts exit code 2, no panic and every part of `expect` in
/// stderr.
fn bad_input(args: &[&str], expect: &[&str]) {
    let output = Command::new(PHALANX)
        .args(args)
        .output()
        .expect("phalanx starts");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{args:?}: stderr {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    for part in expect {
        assert!(
            stderr.contains(part),
            "{args:?}: stderr lacks `{part}`: {stderr}"
        );
    }
}

/// [`bad_input`] of `phalanx simulate <args> --out <dir>/out`.
fn refused(dir: &TempDir, args: &[&str], expect: &[&str]) {
    let out = dir.path("out");
    let mut all = vec!["simulate"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--out", s(&out)]);
    bad_input(&all, expect);
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn negative_duration_is_refused() {
    let dir = TempDir::new("neg");
    refused(&dir, &["--duration=-1"], &["--duration -1", "(0, 86400]"]);
    // Without `=` the value looks like a flag to the argument parser: still exit 2.
    refused(&dir, &["--duration", "-1"], &["-1"]);
}

#[test]
fn non_finite_and_zero_durations_are_refused() {
    let dir = TempDir::new("nan");
    refused(
        &dir,
        &["--duration", "nan"],
        &["--duration NaN", "(0, 86400]"],
    );
    refused(
        &dir,
        &["--duration", "inf"],
        &["--duration inf", "(0, 86400]"],
    );
    refused(&dir, &["--duration", "0"], &["--duration 0", "(0, 86400]"]);
    refused(&dir, &["--duration", "ten"], &["ten", "--duration"]);
}

/// A scenario path that is a directory, missing, empty, binary or no TOML: exit 2, naming
/// the file and what is wrong with it.
#[test]
fn a_scenario_that_is_a_directory_missing_empty_or_no_toml_is_refused_naming_it() {
    let dir = TempDir::new("files");
    std::fs::create_dir_all(dir.path("a-directory.toml")).unwrap();
    std::fs::write(dir.path("empty.toml"), "").unwrap();
    let bytes: Vec<u8> = (0..=255u8).cycle().take(4096).collect();
    std::fs::write(dir.path("binary.toml"), bytes).unwrap();
    // Valid UTF-8 that is no TOML.
    std::fs::write(dir.path("garbled.toml"), "\u{0}\u{1}\u{7f}[[[\u{feff}===").unwrap();
    let cannot_read = "cannot read scenario file";
    for (name, says) in [
        ("a-directory.toml", &[cannot_read][..]),
        ("no-such-scenario.toml", &[cannot_read]),
        ("empty.toml", &["missing field `topology`"]),
        ("binary.toml", &[cannot_read, "UTF-8"]),
        ("garbled.toml", &[]),
    ] {
        refused(&dir, &[s(&dir.path(name))], &[&[name][..], says].concat());
    }
}

/// Runs phalanx with `args`, asserts exit code 2, no panic, every part of `expect` in
/// stderr, and that nothing was started: `out` was never created.
fn refused_before_starting(args: &[&str], out: &Path, expect: &[&str]) {
    bad_input(args, expect);
    assert!(!out.exists(), "{args:?} created {}", out.display());
}

#[test]
fn kill_with_a_bad_agent_or_time_is_refused_before_any_process_starts() {
    let dir = TempDir::new("kill");
    let out = dir.path("out");
    let run = |extra: &[&str], expect: &[&str]| {
        let mut args = vec!["run", "--quiet", "--duration", "5", "--out", s(&out)];
        args.extend_from_slice(extra);
        refused_before_starting(&args, &out, expect);
    };
    // The default scenario has agents 0, 1 and 2.
    run(&["--kill", "7@2"], &["--kill 7@2", "agents 0 to 2"]);
    run(&["--kill", "1@9"], &["--kill 1@9", "lasts 5 s", "[0, 5)"]);
    run(&["--kill", "1@-1"], &["--kill 1@-1", "[0, 5)"]);
    // A huge time is echoed as the user wrote it, not as 301 digits.
    run(
        &["--kill", "1@1e300"],
        &["--kill 1@1e300:", "1e300 s is not within"],
    );
    run(&["--kill", "1@2", "--kill", "3@1"], &["--kill 3@1"]);
    // Malformed values: the argument parser names the flag and the value.
    run(&["--kill", "1"], &["--kill", "'1'", "AGENT@SECONDS"]);
    run(&["--kill", "one@2"], &["'one@2'", "AGENT@SECONDS"]);
    run(&["--kill", "1@soon"], &["'1@soon'", "AGENT@SECONDS"]);
    run(&["--kill", "1@nan"], &["'1@nan'", "not finite"]);
}

#[test]
fn trace_seconds_with_a_bad_value_is_refused_before_any_process_starts() {
    let dir = TempDir::new("trace-seconds");
    let out = dir.path("out");
    for bad in ["-1", "10,2,1", "ten", "1,inf", ""] {
        refused_before_starting(
            &["run", "--quiet", "--trace-seconds", bad, "--out", s(&out)],
            &out,
            &["--trace-seconds", "FIRST[,LAST]", "0 for no trace", "all"],
        );
    }
}

#[test]
fn schedule_svg_draws_a_window_per_agent_and_the_policies_differ() {
    let dir = TempDir::new("schedule-svg");
    let draw = |policy: &str| {
        let svg = dir.path(&format!("{policy}.svg"));
        let out = Command::new(PHALANX)
            .args(["schedule", "--policy", policy, "--svg", s(&svg)])
            .output()
            .expect("phalanx starts");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::read_to_string(&svg).expect("the SVG is written")
    };
    let (spread, pipeline) = (draw("spread"), draw("pipeline"));
    for svg in [&spread, &pipeline] {
        assert!(svg.starts_with("<svg"));
        assert_eq!(svg.matches("class=\"window\"").count(), 3, "{svg}");
        assert_eq!(svg.matches("class=\"packet\"").count(), 2, "{svg}");
        assert!(svg.contains("budget"));
    }
    // Spread puts the followers a third and two thirds into the period, pipeline right
    // after the leader.
    assert!(spread.contains("offset 6.667 ms"), "{spread}");
    assert!(!pipeline.contains("offset 6.667 ms"), "{pipeline}");
    // Unusable output is bad input (exit 2), named before anything is planned.
    let missing = dir.path("no-such-dir/a.svg");
    for (path, says) in [
        (s(&missing), "does not exist"),
        (s(&dir.0), "is a directory"),
        ("/proc/a.svg", "cannot write"),
    ] {
        let out = Command::new(PHALANX)
            .args(["schedule", "--svg", path])
            .output()
            .expect("phalanx starts");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{path}: {stderr}");
        assert!(stderr.contains(&format!("--svg {path}: ")), "{stderr}");
        assert!(stderr.contains(says), "{path}: {stderr}");
        assert!(out.stdout.is_empty(), "planned before refusing {path}");
    }
}

#[test]
fn a_run_key_without_host_or_unsafe_is_refused_before_any_agent_starts() {
    let dir = TempDir::new("run-key");
    let out = dir.path("out");
    for (extra, expect) in [
        (&["--run-key", "../../etc"][..], "this run has no --host"),
        (&["--run-key", "tri-1"][..], "this run has no --host"),
        (
            &["--host", "a", "--start-at-unix-ms", "1", "--run-key", "a/b"][..],
            "run key \"a/b\" is not usable",
        ),
    ] {
        let mut args = vec!["run", "--quiet", "--duration", "1", "--out", s(&out)];
        args.extend_from_slice(extra);
        bad_input(&args, &[expect]);
        assert!(!out.join("summary.json").exists(), "{args:?} ran");
    }
}

#[test]
fn bench_hosts_names_the_feature_it_needs_in_a_build_without_it() {
    let output = Command::new(PHALANX)
        .args(["bench", "hosts", "--help-me-please"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    if cfg!(feature = "zenoh") {
        assert_eq!(output.status.code(), Some(2), "{stderr}");
        return;
    }
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("without the `zenoh` feature"), "{stderr}");
    assert!(stderr.contains("--features executor/zenoh"), "{stderr}");
    assert!(!stderr.contains("unrecognized subcommand"), "{stderr}");
}

#[test]
fn bench_fault_with_bad_flags_is_refused_before_any_process_starts() {
    let dir = TempDir::new("bench-fault");
    let out = dir.path("out");
    let bench = |extra: &[&str], expect: &[&str]| {
        let mut args = vec!["bench", "fault", "--out", s(&out)];
        args.extend_from_slice(extra);
        refused_before_starting(&args, &out, expect);
    };
    bench(&["--victim", "0"], &["--victim 0", "leader"]);
    bench(&["--victim", "3"], &["--victim 3", "agents 0 to 2"]);
    bench(
        &["--duration", "4", "--kill-at", "4"],
        &["--kill-at 4", "[0, 4)"],
    );
    bench(&["--rounds", "0"], &["--rounds 0", "1 to 100"]);
    bench(&["--duration", "0"], &["--duration 0", "(0, 86400]"]);
    let missing = dir.path("no-such-scenario.toml");
    bench(&[s(&missing)], &["cannot read scenario file"]);
}

#[test]
fn bench_scale_with_a_count_out_of_range_is_refused_before_any_process_starts() {
    let dir = TempDir::new("bench-scale");
    let out = dir.path("out");
    for (counts, expect) in [("1,4", "1 is out of range"), ("2,65", "65 is out of range")] {
        refused_before_starting(
            &["bench", "scale", "--counts", counts, "--out", s(&out)],
            &out,
            &["--counts", expect, "--max-agents 64"],
        );
    }
}

#[test]
fn bench_cost_with_a_bad_mismatch_is_refused_before_any_process_starts() {
    let dir = TempDir::new("bench-cost");
    let out = dir.path("out");
    for f in ["-1", "-1.5", "NaN", "inf", "10"] {
        refused_before_starting(
            &["bench", "cost", "--mismatch", f, "--out", s(&out)],
            &out,
            &[&format!("--mismatch {f}"), "(-1, 9]"],
        );
    }
}

#[test]
fn every_command_and_bench_refuses_bad_flags_with_exit_2_before_starting() {
    let dir = TempDir::new("flags");
    let out = dir.path("out");
    let cases: [(&str, &[&str]); 10] = [
        ("bench scale --rate 0 --out {}", &["--rate 0", "10000 Hz"]),
        (
            "bench scale --max-agents 1 --out {}",
            &["--max-agents 1", "2 (a leader"],
        ),
        (
            "bench scale --duration 0 --out {}",
            &["--duration 0", "above 0"],
        ),
        ("bench soak --agents 0 --out {}", &["--agents 0", "to 1024"]),
        (
            "bench soak --priority 120 --out {}",
            &["--priority 120", "1..=98"],
        ),
        ("bench cost --M 0 --out {}", &["--M holds 0", "at least 1"]),
        (
            "bench cost --sizes 100000 --out {}",
            &["--sizes 100000", "1024 agents"],
        ),
        (
            "bench cost --sizes 3 --M 100 --topologies chain --out {}",
            &["--sizes 3 --M 100", "choose smaller"],
        ),
        ("bench wakeup --core 99", &["--core 99", "give one of them"]),
        (
            "experiments --duration 0 --out {}",
            &["--duration 0", "(0, 86400]"],
        ),
    ];
    for (line, expect) in cases {
        let paths: &[&dyn AsRef<Path>] = if line.contains("{}") { &[&out] } else { &[] };
        refused_before_starting(&cli(line, paths), &out, expect);
    }
}

#[test]
fn bench_ipc_and_hosts_refuse_an_unknown_model_and_a_horizon_its_packet_lacks() {
    let dir = TempDir::new("bench-model");
    let out = dir.path("out");
    refused_before_starting(
        &["bench", "ipc", "--model", "bicycle"],
        &out,
        &[
            "--model \"bicycle\" is not a registered model",
            "\"unicycle\", \"double-integrator\"",
        ],
    );
    refused_before_starting(
        &cli("bench ipc --model double-integrator --horizon 3", &[]),
        &out,
        &["--horizon 3", "no horizon entries", "leave --horizon out"],
    );
    refused_before_starting(
        &["bench", "ipc", "--horizon", "300"],
        &out,
        &["--horizon 300", "H <= 255"],
    );
    #[cfg(feature = "zenoh")]
    {
        refused_before_starting(
            &["bench", "hosts", "--model", "bicycle"],
            &out,
            &["--model \"bicycle\" is not a registered model"],
        );
        // Seed 000 places every agent on one host: nothing would cross the bridges.
        refused_before_starting(
            &["bench", "hosts", "--model", "double-integrator"],
            &out,
            &["bench hosts --model double-integrator"],
        );
    }
}

#[test]
fn an_out_that_is_a_file_or_under_proc_is_bad_input() {
    let dir = TempDir::new("out-file");
    let file = dir.path("a-file");
    std::fs::write(&file, "x").unwrap();
    for cmd in ["simulate", "run"] {
        for (out, expect) in [
            (s(&file), "is a file"),
            ("/proc/phalanx-out", "under /proc"),
        ] {
            bad_input(
                &[cmd, "--duration", "1", "--out", out],
                &[&format!("--out {out}"), expect],
            );
        }
    }
}

#[test]
fn report_of_a_directory_without_a_run_is_bad_input() {
    let dir = TempDir::new("report-empty");
    let empty = dir.path("empty");
    std::fs::create_dir_all(&empty).unwrap();
    bad_input(&["report", s(&empty)], &["holds no run"]);
    // A summary that does not parse, or a run's file missing: not a complete run.
    std::fs::write(empty.join("summary.json"), "{").unwrap();
    bad_input(&["report", s(&empty)], &["not a complete run directory"]);
}

/// A pipe whose read end is closed, as `phalanx ... | true` leaves stdout.
fn closed_pipe() -> std::process::Stdio {
    use std::os::fd::FromRawFd;
    let mut fds = [0; 2];
    // SAFETY: pipe fills two fds; we close the read end and hand the write end on.
    unsafe {
        assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
        libc::close(fds[0]);
        std::process::Stdio::from(std::os::fd::OwnedFd::from_raw_fd(fds[1]))
    }
}

#[test]
fn a_closed_stdout_ends_quietly_with_141_and_a_full_one_with_1() {
    let dir = TempDir::new("stdout");
    let out = dir.path("out");
    for json in [false, true] {
        let mut cmd = Command::new(PHALANX);
        cmd.args(["simulate", "--duration", "2", "--out", s(&out)]);
        if json {
            cmd.arg("--json");
        }
        let output = cmd.stdout(closed_pipe()).output().expect("phalanx starts");
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(141), "json {json}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert_eq!(stderr.lines().count(), 1, "one line on stderr: {stderr}");
        assert!(
            out.join("summary.json").exists(),
            "the files were not written"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let output = Command::new(PHALANX)
        .args(["simulate", "--duration", "2", "--json", "--out", s(&out)])
        .stdout(full)
        .output()
        .expect("phalanx starts");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.join("summary.json").exists());
    // A closed stderr on top: still no panic, and the same exit code.
    let output = Command::new(PHALANX)
        .args(["simulate", "--duration", "2", "--out", s(&out)])
        .stdout(closed_pipe())
        .stderr(closed_pipe())
        .output()
        .expect("phalanx starts");
    assert_eq!(output.status.code(), Some(141));
}

#[test]
fn commands_a_model_does_not_support_refuse_its_scenarios_with_exit_2_and_a_reason() {
    let ring = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ring3-velocity.toml");
    let ring = s(&ring);
    for (args, expect) in [
        (
            vec!["schedule", ring, "--policy", "pipeline"],
            "pipeline offsets need an order of the agents",
        ),
        (
            vec!["run", ring, "--quiet", "--policy", "pipeline"],
            "this model's graphs have cycles",
        ),
        (
            vec!["run", ring, "--quiet", "--mode", "active"],
            "--mode and --horizon are unicycle settings",
        ),
        (
            vec!["bench", "fault", ring, "--victim", "0"],
            "--victim 0 is the leader",
        ),
    ] {
        // The message names the file.
        bad_input(&args, &[expect, ring]);
    }
}

#[test]
fn bench_loop_with_a_flag_out_of_range_is_refused_before_any_process_starts() {
    let dir = TempDir::new("bench-loop");
    let out = dir.path("out");
    for (flag, value, expect) in [
        ("--runs", "0", "1..=20"),
        ("--agents", "1", "2..=64"),
        ("--rate", "0", "0 < rate <= 10000 Hz"),
        ("--duration", "0", "0 < s <= 3600"),
    ] {
        refused_before_starting(
            &["bench", "loop", flag, value, "--out", s(&out)],
            &out,
            &[&format!("{flag} {value}"), expect],
        );
    }
}

#[test]
fn a_simulation_and_a_run_keep_their_own_folders_and_neither_replaces_the_other() {
    let dir = TempDir::new("own-folders");
    // By default they write to different folders.
    let output = Command::new(PHALANX)
        .args(["simulate", "--duration", "1"])
        .current_dir(&dir.0)
        .output()
        .expect("phalanx starts");
    assert_eq!(output.status.code(), Some(0), "{output:?}");
    let sim = dir.path("out/default-triangle-star-sim");
    assert!(sim.join("summary.json").is_file(), "{output:?}");
    assert!(!dir.path("out/default-triangle-star").exists());
    // A run into the simulation's folder is refused before anything starts; the
    // simulation's files stay.
    let before = std::fs::read(sim.join("summary.json")).unwrap();
    bad_input(
        &["run", "--duration", "1", "--out", s(&sim)],
        &["holds the results of `phalanx simulate`", "--overwrite"],
    );
    assert_eq!(std::fs::read(sim.join("summary.json")).unwrap(), before);
    assert!(!sim.join("agents").exists(), "the refused run started");
    // A simulation again replaces its own.
    let again = Command::new(PHALANX)
        .args(["simulate", "--duration", "1", "--out", s(&sim)])
        .output()
        .expect("phalanx starts");
    assert_eq!(again.status.code(), Some(0), "{again:?}");
}

#[test]
fn a_run_refused_before_it_starts_leaves_no_output_folder() {
    let dir = TempDir::new("refused-run");
    let out = dir.path("never");
    refused_before_starting(
        &["run", "--host", "nowhere", "--out", s(&out)],
        &out,
        &["--host \"nowhere\""],
    );
}

#[test]
fn a_run_whose_files_would_not_fit_is_refused_naming_the_sizes() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: mounting a small file system for the test needs root");
        return;
    }
    let dir = TempDir::new("no-room");
    let mount = dir.path("small");
    std::fs::create_dir_all(&mount).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=8m", "phalanx-test", s(&mount)])
        .status()
        .is_ok_and(|st| st.success());
    if !mounted {
        eprintln!("skipped: `mount -t tmpfs` refused (no mount namespace rights here)");
        return;
    }
    let out = mount.join("run");
    let output = Command::new(PHALANX)
        .args(["run", "--duration", "3600", "--out", s(&out)])
        .stdin(std::process::Stdio::null())
        .output()
        .expect("phalanx starts");
    let _ = Command::new("umount").arg(&mount).status();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("would take about") && stderr.contains("MB free"),
        "{stderr}"
    );
    assert!(!out.exists(), "a refused run left {}", out.display());
}

/// Every file under `dir` whose name holds `.tmp` (a temporary file left behind).
fn temporary_files(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = e.path();
        if path.is_dir() {
            found.extend(temporary_files(&path));
        } else if e.file_name().to_string_lossy().contains(".tmp") {
            found.push(path);
        }
    }
    found
}

#[test]
fn a_file_size_limit_gives_one_line_exit_1_and_leaves_no_temporary_file() {
    use std::os::unix::process::CommandExt;
    let dir = TempDir::new("fsize");
    let out = dir.path("out");
    let mut cmd = Command::new(PHALANX);
    cmd.args(["simulate", "--duration", "20", "--out", s(&out)]);
    // SAFETY: setrlimit only, between fork and exec: async-signal-safe.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit {
                rlim_cur: 64 * 1024,
                rlim_max: 64 * 1024,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let output = cmd.output().expect("phalanx starts");
    let stderr = String::from_utf8_lossy(&output.stderr);
    // Not killed by SIGXFSZ (no exit code, 153 in a shell): one error line and exit 1.
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error")).collect();
    assert_eq!(errors.len(), 1, "{stderr}");
    assert!(errors[0].contains("File too large"), "{stderr}");
    assert_eq!(temporary_files(&out), Vec::<PathBuf>::new(), "{stderr}");
}
