//! `bench ipc`'s ping-pong paths on real processes: the fields are there. Behaviour only:
//! speed is what the benchmarks measure. (`bench loop`'s test of issue 17 is not ported yet.)

mod common;

use std::process::Command;

fn json_of(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_phalanx"))
        .args(args)
        .output()
        .expect("phalanx starts");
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
    let v = json_of(&[
        "bench",
        "ipc",
        "--samples",
        "300",
        "--throughput-ms",
        "50",
        "--json",
    ]);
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
