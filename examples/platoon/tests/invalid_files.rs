//! Every file in `examples/platoon/invalid-scenarios/` through the `platoon` binary, as a
//! user meets it: `platoon simulate FILE` and `platoon run FILE` exit 2 with the file's
//! `# expect:` text on stderr, and `run` refuses before it starts anything (no output
//! directory, no process).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

fn invalid_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("invalid-scenarios");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 8, "the invalid files are in {}", dir.display());
    files
}

/// The text after `# expect: ` on the file's first line.
fn expected(file: &Path) -> String {
    let text = std::fs::read_to_string(file).unwrap();
    let first = text.lines().next().unwrap_or_default();
    let want = first.strip_prefix("# expect: ");
    want.unwrap_or_else(|| panic!("{}: no `# expect:` first line", file.display())).to_string()
}

#[test]
fn every_invalid_platoon_file_exits_2_with_its_expected_message_and_starts_nothing() {
    let out = std::env::temp_dir().join(format!("platoon-invalid-{}", std::process::id()));
    for file in invalid_files() {
        let want = expected(&file);
        let name = file.file_name().unwrap().to_string_lossy().into_owned();
        for command in ["simulate", "run"] {
            let o = Command::new(PLATOON)
                .args([command, file.to_str().unwrap(), "--out", out.to_str().unwrap()])
                .stdin(Stdio::null())
                .output()
                .expect("platoon starts");
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "platoon {command} {name}: {err}");
            assert!(err.contains(&want), "platoon {command} {name}: want {want:?} in {err}");
            assert!(
                err.contains(&name),
                "platoon {command} {name}: the message names the file: {err}"
            );
            assert!(!err.contains("panicked"), "{err}");
            assert!(
                !out.exists(),
                "platoon {command} {name} wrote {} before refusing",
                out.display()
            );
        }
    }
}
