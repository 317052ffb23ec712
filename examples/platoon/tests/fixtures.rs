//! `platoon simulate` of its default scenario writes what `tests/fixtures/platoon-sim/`
//! holds, in every column and field that does not measure the host.

use std::path::Path;
use std::process::Command;

#[test]
fn the_platoons_simulation_keeps_its_outputs() {
    let out = std::env::temp_dir().join(format!("platoon-fixture-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_platoon"))
        .args(["simulate", "--duration", "1", "--out"])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("platoon runs");
    assert!(status.success(), "platoon simulate: {status}");
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/platoon-sim");
    phalanx_tests::fixtures::check(&fixture, &out);
    let _ = std::fs::remove_dir_all(&out);
}
