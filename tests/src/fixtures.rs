//! A simulation's deterministic outputs held against committed fixtures.
//!
//! A fixture is a folder of files a `simulate` wrote (`tests/fixtures/<name>/`). Every
//! column of every CSV file, every field of `summary.json` and every `.hgrm` file in it
//! must come out the same, except what measures the host: a column, field or metric whose
//! name holds `cpu` (thread CPU time), and the fields `machine`, `phalanx_version` and
//! `scenario_file` (a path on this machine). New columns, fields and files may appear
//! beside them; rows and array entries stay as many and in the same order.
//!
//! To write a fixture anew (a change that alters the outputs on purpose, said in its
//! commit), run the test with `PHALANX_WRITE_FIXTURES=1`: it copies the outputs it holds
//! over the fixture instead of comparing.

use std::fmt::Write as _;
use std::path::Path;

use serde_json::Value;

/// The environment variable that makes [`check`] write the fixture instead.
pub const WRITE: &str = "PHALANX_WRITE_FIXTURES";

/// Holds the outputs in `out` against the fixture `fixture`; panics listing every
/// difference (at most 40), or writes the fixture when [`WRITE`] is set.
pub fn check(fixture: &Path, out: &Path) {
    if std::env::var_os(WRITE).is_some() {
        write(fixture, out);
        return;
    }
    let diffs = differences(fixture, out);
    if !diffs.is_empty() {
        let mut msg = format!(
            "{} differs from the fixture {} in {} place(s) (set {WRITE}=1 to write it anew, and say why in the commit):\n",
            out.display(),
            fixture.display(),
            diffs.len()
        );
        for d in diffs.iter().take(40) {
            let _ = writeln!(msg, "  {d}");
        }
        panic!("{msg}");
    }
}

/// Every difference between the fixture and the outputs, one line each.
pub fn differences(fixture: &Path, out: &Path) -> Vec<String> {
    let mut diffs = Vec::new();
    for rel in fixture_files(fixture) {
        let want = std::fs::read_to_string(fixture.join(&rel)).expect("fixture file");
        let Ok(got) = std::fs::read_to_string(out.join(&rel)) else {
            diffs.push(format!("{rel}: missing"));
            continue;
        };
        if rel.ends_with(".csv") {
            csv(&rel, &want, &got, &mut diffs);
        } else if rel.ends_with(".json") {
            let (w, g): (Value, Value) =
                match (serde_json::from_str(&want), serde_json::from_str(&got)) {
                    (Ok(w), Ok(g)) => (w, g),
                    (_, Err(e)) => {
                        diffs.push(format!("{rel}: not JSON: {e}"));
                        continue;
                    }
                    (Err(e), _) => panic!("fixture {rel} is not JSON: {e}"),
                };
            json(&rel, &w, &g, &mut diffs);
        } else if want != got {
            diffs.push(format!("{rel}: text differs"));
        }
    }
    diffs
}

/// Whether a column, field or metric measures the host rather than the model.
fn timing(name: &str) -> bool {
    name.contains("cpu") || matches!(name, "machine" | "phalanx_version" | "scenario_file")
}

/// The fixture's files, relative, in a stable order.
fn fixture_files(fixture: &Path) -> Vec<String> {
    let mut files = Vec::new();
    let mut stack = vec![fixture.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("fixture folder {}: {e}", dir.display()));
        for e in entries {
            let path = e.expect("fixture entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path.strip_prefix(fixture).expect("below the fixture");
                files.push(rel.to_string_lossy().into_owned());
            }
        }
    }
    files.sort();
    files
}

/// Whether the output file `rel` belongs in a fixture.
fn kept(rel: &str) -> bool {
    let name = rel.rsplit('/').next().unwrap_or(rel);
    (name.ends_with(".csv") || name == "summary.json" || name.ends_with(".hgrm"))
        && !(name.ends_with(".hgrm") && timing(name))
}

fn write(fixture: &Path, out: &Path) {
    let _ = std::fs::remove_dir_all(fixture);
    let mut stack = vec![out.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).expect("output folder") {
            let path = e.expect("output entry").path();
            let rel = path.strip_prefix(out).expect("below the output");
            let rel_s = rel.to_string_lossy();
            if path.is_dir() {
                stack.push(path);
            } else if kept(&rel_s) {
                let to = fixture.join(rel);
                std::fs::create_dir_all(to.parent().expect("a parent")).expect("fixture folder");
                std::fs::copy(&path, &to).expect("fixture copy");
            }
        }
    }
}

/// Cells equal as numbers when both parse (so `0.5` and `0.500` agree), else as text.
fn same_cell(a: &str, b: &str) -> bool {
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) => x == y || (x.is_nan() && y.is_nan()),
        _ => a == b,
    }
}

fn csv(rel: &str, want: &str, got: &str, diffs: &mut Vec<String>) {
    let split = |t: &str| -> Vec<Vec<String>> {
        t.lines()
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect()
    };
    let (w, g) = (split(want), split(got));
    let (Some(wh), Some(gh)) = (w.first(), g.first()) else {
        if w.is_empty() != g.is_empty() {
            diffs.push(format!("{rel}: one side is empty"));
        }
        return;
    };
    // A metrics-style file names its measure in a `metric` column: rows of timing
    // metrics are left out on both sides.
    let metric_col = wh.iter().position(|c| c == "metric");
    let rows = |t: &[Vec<String>], col: Option<usize>| -> Vec<Vec<String>> {
        t[1..]
            .iter()
            .filter(|r| col.is_none_or(|c| !r.get(c).is_some_and(|m| timing(m))))
            .cloned()
            .collect()
    };
    let g_metric = gh.iter().position(|c| c == "metric");
    let (wr, gr) = (rows(&w, metric_col), rows(&g, g_metric));
    if !same_len(&format!("{rel}: rows"), wr.len(), gr.len(), diffs) {
        return;
    }
    for (wc, name) in wh.iter().enumerate() {
        if timing(name) {
            continue;
        }
        let Some(gc) = gh.iter().position(|c| c == name) else {
            diffs.push(format!("{rel}: column `{name}` missing"));
            continue;
        };
        let bad = wr.iter().zip(&gr).enumerate().find(|(_, (a, b))| {
            !same_cell(
                a.get(wc).map_or("", String::as_str),
                b.get(gc).map_or("", String::as_str),
            )
        });
        if let Some((i, (a, b))) = bad {
            diffs.push(format!(
                "{rel}: column `{name}` row {}: {:?}, the fixture has {:?}",
                i + 1,
                b.get(gc),
                a.get(wc)
            ));
        }
    }
}

/// Whether `want` and `got` counts of `what` agree; a difference when they do not.
fn same_len(what: &str, want: usize, got: usize, diffs: &mut Vec<String>) -> bool {
    if want != got {
        diffs.push(format!("{what}: {got}, the fixture has {want}"));
    }
    want == got
}

fn json(at: &str, want: &Value, got: &Value, diffs: &mut Vec<String>) {
    match (want, got) {
        (Value::Object(w), Value::Object(g)) => {
            for (k, wv) in w {
                if timing(k) {
                    continue;
                }
                match g.get(k) {
                    Some(gv) => json(&format!("{at}.{k}"), wv, gv, diffs),
                    None => diffs.push(format!("{at}.{k}: missing")),
                }
            }
        }
        (Value::Array(w), Value::Array(g)) if at.ends_with(".files") => {
            for x in w.iter().filter(|x| !g.contains(x)) {
                diffs.push(format!("{at}: {x} missing"));
            }
        }
        (Value::Array(w), Value::Array(g)) => {
            if !same_len(&format!("{at}: entries"), w.len(), g.len(), diffs) {
                return;
            }
            for (i, (wv, gv)) in w.iter().zip(g).enumerate() {
                json(&format!("{at}[{i}]"), wv, gv, diffs);
            }
        }
        (Value::Number(w), Value::Number(g)) => {
            if w.as_f64() != g.as_f64() {
                diffs.push(format!("{at}: {g}, the fixture has {w}"));
            }
        }
        _ => {
            if want != got {
                diffs.push(format!("{at}: {got}, the fixture has {want}"));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_value_a_missing_column_and_a_timing_column_are_told_apart() {
        let mut d = Vec::new();
        csv(
            "m.csv",
            "t,x,cpu_ns\n0,1,5\n",
            "t,x,cpu_ns,new\n0,1,9,3\n",
            &mut d,
        );
        assert!(d.is_empty(), "{d:?}");
        csv("m.csv", "t,x\n0,1\n", "t,x\n0,2\n", &mut d);
        assert_eq!(d.len(), 1, "{d:?}");
        assert!(d[0].contains("column `x` row 1"), "{d:?}");
        d.clear();
        csv("m.csv", "t,x\n0,1\n", "t\n0\n", &mut d);
        assert!(d[0].contains("`x` missing"), "{d:?}");
        d.clear();
        let w: Value = serde_json::json!({"a": 1.0, "cpu": {"x": 1}, "b": [1, 2]});
        let g: Value = serde_json::json!({"a": 1, "cpu": {"x": 2}, "b": [1, 3], "c": 0});
        json("s", &w, &g, &mut d);
        assert_eq!(d, vec!["s.b[1]: 3, the fixture has 2".to_string()]);
    }

    #[test]
    fn rows_of_timing_metrics_are_left_out() {
        let mut d = Vec::new();
        let w = "agent,metric,p50_us\n0,lateness,0\n0,cpu_law,1\n";
        let g = "agent,metric,p50_us\n0,lateness,0\n0,cpu_law,7\n0,cpu_model,2\n";
        csv("metrics.csv", w, g, &mut d);
        assert!(d.is_empty(), "{d:?}");
    }
}
