//! In a user's binary the command line speaks of that binary and its model: its name,
//! its default scenario, and none of the papers' own commands.

use std::process::Command;

const PLATOON: &str = env!("CARGO_BIN_EXE_platoon");

fn output(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(PLATOON).args(args).output().expect("platoon starts");
    let text =
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    (o.status.code(), text)
}

#[test]
fn the_help_names_the_binary_and_its_default_and_no_papers_command() {
    let (code, help) = output(&["--help"]);
    assert_eq!(code, Some(0), "{help}");
    assert!(help.contains("Usage: platoon"), "{help}");
    assert!(help.contains("8 vehicles under CACC"), "{help}");
    for paper in ["triangle", "analyze", "experiments", "seed 00"] {
        assert!(!help.contains(paper), "{paper} in {help}");
    }
    let (_, bench) = output(&["bench", "--help"]);
    assert!(!bench.contains("cost"), "{bench}");
    let (_, simulate) = output(&["simulate", "--help"]);
    assert!(simulate.contains("the embedded default (8 vehicles"), "{simulate}");
}

#[test]
fn the_papers_commands_are_refused_naming_their_model() {
    for (args, model) in [
        (&["experiments"][..], "unicycle"),
        (&["analyze", "ring:3"][..], "double-integrator"),
        (&["bench", "cost"][..], "unicycle"),
    ] {
        let (code, text) = output(args);
        assert_eq!(code, Some(2), "{args:?}: {text}");
        assert!(text.contains(&format!("model \"{model}\"")), "{args:?}: {text}");
        assert!(text.contains("`platoon "), "{args:?}: {text}");
    }
}
