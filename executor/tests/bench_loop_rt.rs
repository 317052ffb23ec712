//! `bench ipc`'s ping-pong paths on real processes: the fields are there. Behaviour only:
//! speed is what the benchmarks measure; `bench ipc` and `bench wakeup` keep what
//! `compare` and baselines read; and `bench loop`'s breakdown adds up.

mod common;

use phalanx_tests::process::cli;

fn json_of(args: &[&str]) -> serde_json::Value {
    let (out, _) = common::run_to_end(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

#[test]
fn bench_ipc_measures_both_ping_pong_paths() {
    let _lock = common::process_lock();
    let v = json_of(&cli(
        "bench ipc --samples 300 --throughput-ms 50 --json",
        &[],
    ));
    assert_eq!(
        v["model"], "unicycle",
        "the first registered model by default"
    );
    assert_eq!(
        (v["horizon"].as_u64(), v["entries"].as_u64()),
        (Some(20), Some(21))
    );
    for path in ["iceoryx2_pingpong", "packet_pingpong"] {
        let p = &v[path];
        assert!(p["p50_ns"].as_u64().is_some_and(|x| x > 0), "{path}: {p}");
        assert!(
            p["mean_ns"].as_f64().is_some_and(|x| x > 0.0),
            "{path}: {p}"
        );
        assert_eq!(p["count"].as_u64(), Some(300), "{path}: {p}");
        assert_eq!(p["bytes"], v["valid_bytes"], "{path}: {p}");
    }
    assert!(
        v["targets"]["packet_pingpong_over_iceoryx2_pingpong_p50"]
            .as_f64()
            .is_some()
    );
}
#[test]
fn bench_ipc_and_wakeup_keep_their_figures_for_compare_and_baselines() {
    let cwd = common::locked_dir("bench-kept");
    let phalanx = |line: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_phalanx"))
            .args(line.split(' '))
            .current_dir(&*cwd)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "phalanx {line}: {err}");
        (String::from_utf8_lossy(&o.stdout).into_owned(), err)
    };
    let ipc = "bench ipc --samples 200 --throughput-ms 20 --json";
    phalanx(&format!("{ipc} --save-baseline ipc"));
    let kept = cwd.join("out/baselines/ipc");
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(kept.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["model"], "bench ipc");
    assert!(
        summary["bench"]["packet_pingpong"]["p50_ns"]
            .as_u64()
            .is_some()
    );
    let hlog = std::fs::read_to_string(kept.join("histograms.hlog")).unwrap();
    // A tenth of a path's messages per interval.
    assert_eq!(
        hlog.matches("Tag=a0.packet_pingpong,").count(),
        10,
        "{hlog}"
    );
    // Run again against it: the table on stderr (stdout holds the JSON).
    let (json, table) = phalanx(&format!("{ipc} --baseline ipc"));
    assert!(serde_json::from_str::<serde_json::Value>(&json).is_ok());
    assert!(table.contains("packet_pingpong"), "{table}");
    phalanx("bench wakeup --duration-s 1 --mode alternate --rounds 2 --out w");
    let hlog = std::fs::read_to_string(cwd.join("w/histograms.hlog")).unwrap();
    assert_eq!(hlog.matches("Tag=a0.lateness,").count(), 2, "one per round");
    let (table, _) = phalanx("compare w w");
    assert!(
        table.contains("lateness") && table.contains("within noise"),
        "{table}"
    );
}

#[test]
fn bench_ipc_measures_another_registered_models_packet() {
    let _lock = common::process_lock();
    let v = json_of(&cli(
        "bench ipc --model double-integrator --samples 100 --throughput-ms 20 --json",
        &[],
    ));
    assert_eq!(v["model"], "double-integrator");
    // Seed 000's packet has no horizon entries: it is sent whole.
    assert!(v["horizon"].is_null() && v["entries"].is_null(), "{v}");
    let valid = v["valid_bytes"].as_u64().unwrap();
    assert!(
        valid > 0 && valid < v["packet_bytes"].as_u64().unwrap(),
        "{v}"
    );
    for path in ["packet_busy", "packet_pingpong", "udp", "uds"] {
        let p = &v[path];
        assert!(p["p50_ns"].as_u64().is_some_and(|x| x > 0), "{path}: {p}");
        assert_eq!(p["bytes"].as_u64(), Some(valid), "{path}: {p}");
    }
    assert_eq!(v["packet_pingpong"]["count"].as_u64(), Some(100), "{v}");
    let t = &v["throughput"][0];
    assert!(t["sent"].as_u64().is_some_and(|x| x > 0), "{t}");
    assert_eq!(t["lost"].as_u64(), Some(0), "{t}");
}

#[test]
fn bench_loop_breaks_the_executor_cpu_down_next_to_floors_and_the_baseline() {
    let _lock = common::process_lock();
    let dir = common::tmp_dir("bench-loop");
    let v = json_of(&cli(
        "bench loop --rate 200 --duration 2 --json --no-syscalls --out {}",
        &[&dir],
    ));
    let run = &v["runs"][0];
    let t = &run["executor"];
    // Medians over the two agents per part against the mean of their medians.
    common::assert_breakdown_adds_up(t, 0.1);
    let floors = &t["floors_ns"];
    for k in [
        "receive",
        "publish",
        "monotonic",
        "thread_cpu",
        "histogram",
        "sum",
    ] {
        assert!(floors[k].as_f64().is_some_and(|x| x >= 0.0), "{k}: {t}");
    }
    assert!(floors["samples"].as_u64().unwrap() > 0, "{t}");
    // With a second core, the same raw receive and publish across the cores too.
    if std::thread::available_parallelism().is_ok_and(|n| n.get() > 1) {
        for k in ["receive_cross_core", "publish_cross_core"] {
            assert!(floors[k].as_f64().is_some_and(|x| x > 0.0), "{k}: {t}");
        }
    }
    // The follower reads one packet per sample: its drain, per packet.
    assert!(
        t["drain_ns_per_packet"].as_f64().is_some_and(|x| x > 0.0),
        "{t}"
    );
    assert!(
        t["process_cpu_ns_per_sample"].as_f64().unwrap() > 0.0,
        "{t}"
    );
    assert!(
        run["baseline"]["process_cpu_ns_per_sample"]
            .as_f64()
            .unwrap()
            > 0.0
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The sample loop makes no system call per sample but its sleep: counted under strace
/// (which `.ci/run` installs), each agent's loop thread reads the thread CPU clock (two
/// `clock_gettime`) and its context switches (one `getrusage`) on one sample in 32 only,
/// and nothing else but what set-up leaves in the first second.
#[test]
fn the_loop_thread_calls_nothing_per_sample_but_its_sleep() {
    let _lock = common::process_lock();
    let dir = common::tmp_dir("bench-loop-syscalls");
    let v = json_of(&cli(
        "bench loop --rate 500 --duration 1 --json --out {}",
        &[&dir],
    ));
    let threads = v["syscalls_per_sample"]
        .as_array()
        .unwrap_or_else(|| panic!("not counted: {}", v["syscalls_not_counted"]));
    assert_eq!(threads.len(), 2, "one loop thread per agent: {v}");
    for t in threads {
        let calls = t["per_sample"].as_object().unwrap();
        let per = |name: &str| calls.get(name).and_then(|n| n.as_f64()).unwrap_or(0.0);
        assert_eq!(per("clock_nanosleep"), 1.0, "{t}");
        assert!(per("clock_gettime") <= 2.0 / 32.0 + 0.01, "{t}");
        assert!(per("getrusage") <= 1.0 / 32.0 + 0.01, "{t}");
        let rest: f64 = (calls.iter())
            .filter(|(n, _)| {
                !["clock_nanosleep", "clock_gettime", "getrusage"].contains(&n.as_str())
            })
            .map(|(_, n)| n.as_f64().unwrap())
            .sum();
        assert!(rest <= 0.02, "{rest} other calls per sample: {t}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
