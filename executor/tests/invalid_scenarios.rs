//! Every file in `tests/invalid-scenarios/` is refused by `phalanx simulate` as bad input
//! (exit 2), with a message that names the file, says what is wrong and, where the file
//! asks for it, the line; and never with a panic.
//!
//! Each file starts with `# expect: <part of the message>`, optionally followed by
//! `# line: N`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PHALANX: &str = env!("CARGO_BIN_EXE_phalanx");

/// What a file's header comments ask of its error message.
struct Expectation {
    message: String,
    line: Option<usize>,
}

fn scenario_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/invalid-scenarios")
}

fn expectation(path: &Path) -> Expectation {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let message = lines
        .next()
        .and_then(|l| l.strip_prefix("# expect: "))
        .unwrap_or_else(|| panic!("{}: first line must be `# expect: ...`", path.display()))
        .to_string();
    let line = lines
        .next()
        .and_then(|l| l.strip_prefix("# line: "))
        .map(|n| n.trim().parse().expect("`# line:` takes a number"));
    Expectation { message, line }
}

/// A scratch output directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir =
            std::env::temp_dir().join(format!("phalanx-invalid-{}-{tag}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn simulate(path: &Path, out: &Path) -> Output {
    Command::new(PHALANX)
        .arg("simulate")
        .arg(path)
        .arg("--out")
        .arg(out)
        .output()
        .expect("phalanx starts")
}

#[test]
fn every_invalid_scenario_is_refused_with_a_located_message() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(scenario_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 30,
        "only {} invalid scenarios in {}",
        files.len(),
        scenario_dir().display()
    );
    let out = TempDir::new("all");
    let mut failures = Vec::new();
    for path in &files {
        let name = path.file_name().unwrap().to_str().unwrap();
        let want = expectation(path);
        let output = simulate(path, &out.0.join(name));
        let stderr = String::from_utf8_lossy(&output.stderr);
        let mut wrong = Vec::new();
        if output.status.code() != Some(2) {
            wrong.push(format!("exit code {:?}, not 2", output.status.code()));
        }
        if !stderr.contains(name) {
            wrong.push("the message does not name the file".to_string());
        }
        if !stderr.contains(&want.message) {
            wrong.push(format!("the message lacks `{}`", want.message));
        }
        if let Some(line) = want.line
            && !stderr.contains(&format!("{name}:{line}:"))
        {
            wrong.push(format!("the message does not point at line {line}"));
        }
        if stderr.contains("panicked") {
            wrong.push("it panicked".to_string());
        }
        if !wrong.is_empty() {
            failures.push(format!(
                "{name}: {}\n    stderr: {stderr}",
                wrong.join("; ")
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} invalid scenarios were not refused as expected:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

#[test]
fn the_heading_limit_is_refused_unless_forced() {
    // The same file runs with --force: the refusal is a pre-flight check, not a parse error.
    let path = scenario_dir().join("preflight-heading-limit.toml");
    let out = TempDir::new("force");
    let output = Command::new(PHALANX)
        .arg("simulate")
        .arg(&path)
        .args(["--duration", "1", "--force", "--out"])
        .arg(&out.0)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}
