//! `phalanx new`: a model crate of your own, with every `phalanx` command, in one command.
//!
//! The crate's files are the templates in `executor/templates/model/`, written with the
//! crate's name and where Phalanx comes from filled in; `docs/own-agent.md` shows them
//! (a test holds the guide's blocks to them) and `tests/new_crate.rs` builds and tests a
//! crate written from them.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::exit::BadInput;

/// Write a new model crate NAME: a small model (agents on a ring reaching consensus),
/// its binary with every `phalanx` command, an embedded default scenario and a test. It
/// builds outside this workspace: its own `[workspace]`, Phalanx's release profile, and
/// Phalanx as a path dependency (see --phalanx).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The crate's name, also the model's (a scenario's `model = "NAME"`): lowercase ASCII
    /// letters, digits, `-` and `_`, starting with a letter.
    pub name: String,
    /// The crate's folder, which must not exist or be empty [default: ./NAME].
    #[arg(long, value_name = "DIR")]
    pub path: Option<PathBuf>,
    /// The Phalanx checkout the crate depends on (by path; its Cargo.lock is copied, so the
    /// crate builds with the same versions) [default: the source tree this binary was
    /// built from, if it is still there and not Cargo's own copy; otherwise a git
    /// dependency on Phalanx's repository].
    #[arg(long, value_name = "DIR")]
    pub phalanx: Option<PathBuf>,
}

/// Where the crate takes Phalanx from.
#[derive(Clone, Debug, PartialEq)]
enum Source {
    /// A checkout: `path` dependencies on its `agents` and `executor`.
    Checkout(PathBuf),
    /// The repository (`git` dependencies).
    Git(&'static str),
}

/// The template files: the crate's path of each, and its text.
const TEMPLATES: [(&str, &str); 7] = [
    (
        "Cargo.toml",
        include_str!("../../templates/model/Cargo.toml.in"),
    ),
    (
        ".gitignore",
        include_str!("../../templates/model/gitignore"),
    ),
    (
        "rustfmt.toml",
        include_str!("../../templates/model/rustfmt.toml"),
    ),
    (
        "src/lib.rs",
        include_str!("../../templates/model/src/lib.rs"),
    ),
    (
        "src/main.rs",
        include_str!("../../templates/model/src/main.rs"),
    ),
    (
        "src/default.toml",
        include_str!("../../templates/model/src/default.toml"),
    ),
    (
        "tests/simulate.rs",
        include_str!("../../templates/model/tests/simulate.rs"),
    ),
];

/// Names the crate's code uses for its dependencies, names Cargo or Rust reserve, and the
/// keys every scenario shares (docs/scenario-reference.md), which the model's own table,
/// `[NAME]`, would collide with.
const TAKEN: &[&str] = &[
    "agents",
    "executor",
    "anyhow",
    "serde",
    "toml",
    "std",
    "core",
    "alloc",
    "proc_macro",
    "proc-macro",
    "test",
    "build",
    "self",
    "super",
    "crate",
    "model",
    "name",
    "description",
    "period_ms",
    "duration_s",
    "seed",
    "offsets",
    "network",
    "plant",
    "report",
    "hosts",
];

pub fn run(args: Args) -> anyhow::Result<()> {
    check_name(&args.name)?;
    let dir = args
        .path
        .clone()
        .unwrap_or_else(|| PathBuf::from(&args.name));
    check_folder(&dir)?;
    let source = match &args.phalanx {
        Some(given) => Source::Checkout(checkout(given)?),
        None => default_source(),
    };
    for (path, text) in render(&args.name, &source) {
        let file = dir.join(path);
        std::fs::create_dir_all(file.parent().unwrap_or(&dir))
            .with_context(|| format!("creating {}", dir.display()))?;
        std::fs::write(&file, text).with_context(|| format!("writing {}", file.display()))?;
    }
    if let Source::Checkout(root) = &source
        && root.join("Cargo.lock").is_file()
    {
        let lock = dir.join("Cargo.lock");
        std::fs::copy(root.join("Cargo.lock"), &lock)
            .with_context(|| format!("writing {}", lock.display()))?;
    }
    outln!("wrote model crate \"{}\" in {}", args.name, dir.display());
    outln!(
        "  cd {} && cargo run --release -- simulate   # then `-- run`",
        dir.display()
    );
    Ok(())
}

/// A valid crate name of this template: lowercase ASCII letters, digits, `-`, `_`, first a
/// letter, and none of the names the crate's code or Cargo already use.
fn check_name(name: &str) -> Result<(), BadInput> {
    let rule = "a crate name: lowercase ASCII letters, digits, `-` and `_`, starting with a letter";
    let valid = name.starts_with(|c: char| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_');
    if !valid {
        return Err(BadInput(format!(
            "phalanx new {name:?}: NAME must be {rule}"
        )));
    }
    if TAKEN.contains(&name) {
        return Err(BadInput(format!(
            "phalanx new {name:?}: NAME must not be one of {}: the crate's dependencies, names Cargo or Rust reserve, and the scenario's shared keys",
            TAKEN.join(", ")
        )));
    }
    Ok(())
}

/// The crate's folder must not exist, or be an empty folder.
fn check_folder(dir: &Path) -> Result<(), BadInput> {
    let refuse = |what: &str| {
        BadInput(format!(
            "phalanx new: {} {what}: give a new or empty folder (--path DIR)",
            dir.display()
        ))
    };
    match std::fs::read_dir(dir).map(|mut entries| entries.next().is_none()) {
        Ok(true) => Ok(()),
        Ok(false) => Err(refuse("is not empty")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(_) if dir.exists() => Err(refuse("exists and is not a readable folder")),
        Err(e) => Err(refuse(&format!("cannot be read ({e})"))),
    }
}

/// A Phalanx checkout given with `--phalanx`, made absolute.
fn checkout(dir: &Path) -> Result<PathBuf, BadInput> {
    let holds = |d: &Path| {
        ["agents", "executor"]
            .iter()
            .all(|c| d.join(c).join("Cargo.toml").is_file())
    };
    match std::fs::canonicalize(dir) {
        Ok(root) if holds(&root) => Ok(root),
        _ => Err(BadInput(format!(
            "phalanx new --phalanx {}: not a Phalanx checkout: a folder with agents/Cargo.toml and executor/Cargo.toml",
            dir.display()
        ))),
    }
}

/// The source tree this binary was built from, if it still holds the crates and is not a
/// copy Cargo made (a git or registry checkout, marked `.cargo-ok`, which Cargo may remove);
/// otherwise Phalanx's repository.
fn default_source() -> Source {
    let built_from = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    match checkout(&built_from) {
        Ok(root) if !root.join(".cargo-ok").exists() => Source::Checkout(root),
        _ => Source::Git(env!("CARGO_PKG_REPOSITORY")),
    }
}

/// The crate's files for `name` with Phalanx from `source`: (path in the crate, text).
fn render(name: &str, source: &Source) -> Vec<(&'static str, String)> {
    let phalanx = match source {
        Source::Checkout(root) => format!(
            "# Phalanx from the checkout {root} (`phalanx new --phalanx DIR` picks another);\n\
             # Cargo.lock is a copy of its lock file, so the crate builds with Phalanx's versions.\n\
             agents = {{ path = \"{agents}\" }}\n\
             executor = {{ path = \"{executor}\" }}",
            root = root.display(),
            agents = root.join("agents").display(),
            executor = root.join("executor").display(),
        ),
        Source::Git(repository) => format!(
            "# Phalanx from its repository (the source tree `phalanx new` was built from was not\n\
             # found; `phalanx new --phalanx DIR` takes a checkout); pin it with `rev = \"...\"`.\n\
             agents = {{ git = \"{repository}\" }}\n\
             executor = {{ git = \"{repository}\" }}"
        ),
    };
    TEMPLATES
        .iter()
        .map(|&(path, text)| {
            let text = text
                .replace("{{phalanx}}", &phalanx)
                .replace("{{crate_name}}", &name.replace('-', "_"))
                .replace("{{name}}", name);
            debug_assert!(!text.contains("{{"), "{path}: a placeholder is left");
            (path, text)
        })
        .collect()
}

/// The template's model compiled against this crate's seam (`extern crate self as
/// executor`), so that a change of the seam breaks this crate's own build, not only the
/// slow test that builds a generated crate.
#[cfg(test)]
#[allow(dead_code)]
#[rustfmt::skip] // formatted by the template's own rustfmt.toml, as in a generated crate
#[path = "../../templates/model/src/lib.rs"]
mod template_model;

#[cfg(test)]
mod tests {
    use super::*;

    fn error_of(name: &str) -> String {
        check_name(name).unwrap_err().to_string()
    }

    #[test]
    fn a_name_outside_the_rule_is_refused_naming_the_value_and_the_rule() {
        for bad in ["", "9lives", "My-Model", "a b", "-x", "ünï", "a.b"] {
            let e = error_of(bad);
            assert!(
                e.contains(&format!("{bad:?}")) && e.contains("lowercase ASCII"),
                "{e}"
            );
        }
        for taken in ["executor", "agents", "test", "self"] {
            assert!(error_of(taken).contains("must not be one of"), "{taken}");
        }
        for good in ["kuramoto", "my-model", "ring_3", "a"] {
            assert!(check_name(good).is_ok(), "{good}");
        }
    }

    #[test]
    fn a_folder_that_holds_anything_is_refused_and_an_empty_one_is_taken() {
        let root = std::env::temp_dir().join(format!("phalanx-new-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        assert!(check_folder(&root).is_ok(), "a folder that does not exist");
        std::fs::create_dir_all(&root).unwrap();
        assert!(check_folder(&root).is_ok(), "an empty folder");
        std::fs::write(root.join("x"), "").unwrap();
        let e = check_folder(&root).unwrap_err().to_string();
        assert!(
            e.contains(&root.display().to_string()) && e.contains("not empty"),
            "{e}"
        );
        let e = check_folder(&root.join("x")).unwrap_err().to_string();
        assert!(e.contains("not a readable folder"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn the_files_name_the_crate_and_the_source_and_leave_no_placeholder() {
        let files = render("my-model", &Source::Git("https://example.invalid/phalanx"));
        let file = |p: &str| &files.iter().find(|(q, _)| *q == p).unwrap().1;
        assert!(file("Cargo.toml").contains("name = \"my-model\"\n"));
        assert!(
            file("Cargo.toml").contains("executor = { git = \"https://example.invalid/phalanx\" }")
        );
        assert!(file("src/main.rs").contains("my_model::Consensus"));
        assert!(file("src/default.toml").contains("model = \"my-model\"\n"));
        assert!(file("tests/simulate.rs").contains("CARGO_BIN_EXE_my-model"));
        let here = checkout(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))).unwrap();
        let files = render("m", &Source::Checkout(here.clone()));
        let agents = format!(
            "agents = {{ path = \"{}\" }}",
            here.join("agents").display()
        );
        assert!(files[0].1.contains(&agents), "{}", files[0].1);
        assert!(files.iter().all(|(_, text)| !text.contains("{{")));
    }

    #[test]
    fn every_file_of_the_template_folder_is_written() {
        fn count(dir: &Path) -> usize {
            let entries = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path());
            entries
                .map(|p| if p.is_dir() { count(&p) } else { 1 })
                .sum()
        }
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/templates/model"));
        assert_eq!(count(dir), TEMPLATES.len());
    }

    #[test]
    fn a_folder_without_the_crates_is_not_a_checkout() {
        let e = checkout(&std::env::temp_dir()).unwrap_err().to_string();
        assert!(e.contains("not a Phalanx checkout"), "{e}");
    }

    #[test]
    fn the_template_model_reads_its_own_table() {
        use crate::Executable;
        use agents::agent::Model;
        use template_model::Consensus;
        // Compiled here its NAME is this crate's, `executor`: the table is `[executor]`.
        let scenario = |gain: &str| crate::api::ScenarioText {
            name: "s.toml".into(),
            text: format!("[executor]\ngain = {gain}\ninitial = [0.0, 1.0, 2.0]\n"),
        };
        let model = Consensus::from_scenario(&scenario("2.0"), 20_000_000, 5).unwrap();
        assert_eq!((model.agents(), model.neighbours(0)), (3, &[2, 1][..]));
        let e = Consensus::from_scenario(&scenario("30.0"), 20_000_000, 5).unwrap_err();
        assert!(
            format!("{e:#}").contains("s.toml: executor.gain = 30: "),
            "{e:#}"
        );
        let _ = crate::generic_model::<Consensus>();
    }

    /// The guide's code blocks: (the marker line before the block, if any, its language,
    /// its text).
    fn blocks(guide: &str) -> Vec<(Option<&str>, &str, String)> {
        let lines: Vec<&str> = guide.lines().collect();
        let mut blocks = Vec::new();
        let mut i = 0;
        while i < lines.len() {
            if let Some(lang) = lines[i].strip_prefix("```") {
                let end = (i + 1..lines.len()).find(|&j| lines[j] == "```").unwrap();
                let marker = i
                    .checked_sub(1)
                    .map(|m| lines[m])
                    .filter(|l| l.starts_with("<!--"));
                let text = lines[i + 1..end].iter().map(|l| format!("{l}\n")).collect();
                blocks.push((marker, lang, text));
                i = end;
            }
            i += 1;
        }
        blocks
    }

    /// Whether `block` is a run of whole lines of `file`, both without their common indent.
    fn is_excerpt(block: &str, file: &str) -> bool {
        fn dedent<'a>(lines: &[&'a str]) -> Vec<&'a str> {
            let text = lines.iter().filter(|l| !l.trim().is_empty());
            let indent = text
                .map(|l| l.len() - l.trim_start().len())
                .min()
                .unwrap_or(0);
            lines
                .iter()
                .map(|l| l.get(indent..).unwrap_or(""))
                .collect()
        }
        let want: Vec<&str> = block.lines().collect();
        let file: Vec<&str> = file.lines().collect();
        file.windows(want.len().max(1)).any(|w| dedent(w) == want)
    }

    #[test]
    fn the_guide_shows_the_files_phalanx_new_writes_and_excerpts_of_compiled_files() {
        let guide = include_str!("../../../docs/own-agent.md");
        let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
        let files = render("consensus", &Source::Checkout("/path/to/phalanx".into()));
        let mut shown = Vec::new();
        for (marker, lang, text) in blocks(guide) {
            let marker = marker.and_then(|m| m.strip_prefix("<!-- ")?.strip_suffix(" -->"));
            if let Some(path) = marker.and_then(|m| m.strip_prefix("phalanx new consensus: ")) {
                let written = files.iter().find(|(p, _)| *p == path);
                let written = &written.unwrap_or_else(|| panic!("{path} is not written")).1;
                assert!(
                    text == *written,
                    "the guide's {path} is not the file `phalanx new` writes:\n{written}"
                );
                shown.push(path);
            } else if let Some(path) = marker.and_then(|m| m.strip_prefix("excerpt: ")) {
                let file = std::fs::read_to_string(root.join(path)).unwrap();
                assert!(
                    is_excerpt(&text, &file),
                    "the guide's block is not in {path}:\n{text}"
                );
            } else {
                assert!(lang != "rust", "a Rust block with no marker:\n{text}");
            }
        }
        for (path, _) in files
            .iter()
            .filter(|(p, _)| !matches!(*p, ".gitignore" | "rustfmt.toml"))
        {
            assert!(shown.contains(path), "the guide does not show {path}");
        }
    }
}
