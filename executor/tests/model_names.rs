//! The executor names no model type outside the model API's folder (`executor/src/registry/`,
//! issue 15) and the one place the built-in models are registered
//! (`executor/src/cmd/models.rs`): every other module reaches a model through its generic
//! entry.

use std::path::{Path, PathBuf};

/// The names of the built-in models' types and modules: the models, their bodies,
/// records and configurations, their scenarios and the seed-specific output writers.
const MODEL_NAMES: [&str; 12] = [
    "Unicycle",
    "UnicycleBody",
    "UnicycleRecord",
    "DoubleIntegrator",
    "agents::unicycle",
    "agents::laplacian::sampled",
    "agents::laplacian::scenario",
    "agents::laplacian::consensus",
    "agents::laplacian::summary",
    "agents::scenario::Scenario",
    "latency_tools::consensus",
    "sim::simulate",
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("executor/src is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_module_outside_the_registry_names_a_model_type() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let registry = src.join("registry");
    let registration = src.join("cmd").join("models.rs");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut found = Vec::new();
    for file in (files.iter()).filter(|f| !f.starts_with(&registry) && **f != registration) {
        let text = std::fs::read_to_string(file).expect("a source file is readable");
        for (i, line) in text.lines().enumerate() {
            for name in MODEL_NAMES.iter().filter(|n| line.contains(**n)) {
                let at = file.strip_prefix(&src).unwrap_or(file).display();
                found.push(format!("src/{at}:{}: {name}", i + 1));
            }
        }
    }
    assert!(
        found.is_empty(),
        "model types named outside executor/src/registry/:\n{}",
        found.join("\n")
    );
}
