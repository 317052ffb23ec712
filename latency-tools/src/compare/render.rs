//! What a [`Report`] looks like: a terminal table (as criterion's and benchstat's, colour
//! only when asked) and `compare.html` with the percentile distributions of the sides
//! overlaid.

use std::fmt::Write as _;

use html_escape::encode_text;

use super::{Comparison, Report, Row, Verdict};
use crate::ReportError;
use crate::plot::{Series, Style, percentile_chart};

fn value(unit: &str, v: f64) -> String {
    if unit == "us" {
        format!("{v:.3} us")
    } else {
        format!("{:.3} %", v * 100.0)
    }
}

fn ratio(r: &Row) -> String {
    r.estimate
        .ratio
        .map_or_else(|| "new".into(), |x| format!("{x:.3}"))
}

fn ci(r: &Row) -> String {
    r.estimate
        .ci
        .map_or_else(|| "-".into(), |[lo, hi]| format!("[{lo:.3}, {hi:.3}]"))
}

/// The terminal table of every comparison; ANSI colours for the verdicts when `colour`.
pub fn table(report: &Report, colour: bool) -> String {
    let mut out = String::new();
    let level = (1.0 - report.settings.alpha) * 100.0;
    for c in &report.comparisons {
        header(&mut out, c);
        let _ = writeln!(
            out,
            "{:<22} {:<5} {:<6} {:>16} {:>16} {:>8} {:>18} {:>7}  verdict",
            "metric",
            "scope",
            "stat",
            "A",
            "B",
            "B/A",
            format!("{level:.0} % CI"),
            "q"
        );
        for r in &c.rows {
            let verdict = r.verdict.text();
            let verdict = match (colour, r.verdict) {
                (true, Verdict::Regressed) => format!("\x1b[1;31m{verdict}\x1b[0m"),
                (true, Verdict::Improved) => format!("\x1b[1;32m{verdict}\x1b[0m"),
                _ => verdict.to_string(),
            };
            let _ = writeln!(
                out,
                "{:<22} {:<5} {:<6} {:>16} {:>16} {:>8} {:>18} {:>7.4}  {verdict}",
                r.metric,
                r.scope,
                r.stat,
                value(r.unit, r.a),
                value(r.unit, r.b),
                ratio(r),
                ci(r),
                r.q,
            );
        }
        let _ = writeln!(
            out,
            "{} regressed, {} improved, {} within noise ({}, {} statistics tested)",
            c.regressed,
            c.improved,
            c.tested - c.regressed - c.improved,
            c.method,
            c.tested
        );
        for m in &c.missing {
            let _ = writeln!(out, "missing: {m}");
        }
        for n in &c.notes {
            let _ = writeln!(out, "note: {n}");
        }
        out.push('\n');
    }
    out
}

fn header(out: &mut String, c: &Comparison) {
    let runs = |n: usize| {
        if n == 1 {
            "1 run".to_string()
        } else {
            format!("{n} runs")
        }
    };
    let _ = writeln!(
        out,
        "B = {} ({})  against  A = {} ({})",
        c.b,
        runs(c.b_runs.len()),
        c.a,
        runs(c.a_runs.len())
    );
    if c.differences.is_empty() && c.forced.is_empty() {
        let _ = writeln!(out, "what differs: nothing the summaries record");
    } else {
        let _ = writeln!(out, "what differs:");
        for (d, forced) in c
            .forced
            .iter()
            .map(|d| (d, " (not like for like: --force)"))
            .chain(c.differences.iter().map(|d| (d, "")))
        {
            let _ = writeln!(out, "  {:<36} A {:<24} B {}{forced}", d.what, d.a, d.b);
        }
    }
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;max-width:1100px}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}\
td:first-child,th:first-child{text-align:left}.regressed{color:#b00;font-weight:bold}\
.improved{color:#070;font-weight:bold}.note{color:#444}";

/// `compare.html`: per comparison what differs, the notes and the table of every metric,
/// overall and per agent; then one percentile plot per overall metric with every side.
pub fn html(report: &Report) -> Result<String, ReportError> {
    let mut page = String::new();
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>phalanx compare</title><style>{STYLE}</style></head><body>\n<h1>phalanx compare</h1>\n"
    );
    let s = &report.settings;
    let _ = writeln!(
        page,
        "<p>Level {} ({}), noise threshold {} %, {} bootstrap resamples, seed {}.</p>",
        s.alpha,
        encode_text(report.correction),
        s.threshold * 100.0,
        s.resamples,
        s.seed
    );
    for c in &report.comparisons {
        comparison_html(&mut page, c);
    }
    page.push_str("<h2>Percentile distributions</h2>\n");
    for (metric, sides) in &report.curves {
        let series = sides
            .iter()
            .enumerate()
            .map(|(i, (label, points))| Series {
                name: label.clone(),
                style: Style::Line,
                colour: i,
                points: points.clone(),
            })
            .collect();
        let svg = percentile_chart(&format!("{metric}, every agent"), "us", series)?;
        let _ = writeln!(page, "<figure class=\"percentiles\">{svg}</figure>");
    }
    page.push_str("</body></html>\n");
    Ok(page)
}

fn comparison_html(page: &mut String, c: &Comparison) {
    let _ = writeln!(
        page,
        "<h2>B = {} against A = {}</h2>\n<p>{}: {} regressed, {} improved, {} within noise of {} statistics tested.</p>",
        encode_text(&c.b),
        encode_text(&c.a),
        encode_text(&c.method),
        c.regressed,
        c.improved,
        c.tested - c.regressed - c.improved,
        c.tested
    );
    page.push_str("<table class=\"differs\"><tr><th>what differs</th><th>A</th><th>B</th></tr>\n");
    for d in c.forced.iter().chain(&c.differences) {
        let _ = writeln!(
            page,
            "<tr><td>{}</td><td>{}</td><td>{}</td></tr>",
            encode_text(&d.what),
            encode_text(&d.a),
            encode_text(&d.b)
        );
    }
    page.push_str("</table>\n");
    for n in c.notes.iter().chain(&c.missing) {
        let _ = writeln!(page, "<p class=\"note\">{}</p>", encode_text(n));
    }
    page.push_str("<table class=\"rows\"><tr><th>metric</th><th>scope</th><th>stat</th><th>A</th><th>B</th><th>B/A</th><th>CI</th><th>p</th><th>q</th><th>verdict</th></tr>\n");
    for r in &c.rows {
        let class = match r.verdict {
            Verdict::Regressed => "regressed",
            Verdict::Improved => "improved",
            Verdict::WithinNoise => "noise",
        };
        let _ = writeln!(
            page,
            "<tr class=\"{class}\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{}</td></tr>",
            encode_text(&r.metric),
            encode_text(&r.scope),
            encode_text(&r.stat),
            value(r.unit, r.a),
            value(r.unit, r.b),
            ratio(r),
            ci(r),
            r.estimate.p,
            r.q,
            r.verdict.text()
        );
    }
    page.push_str("</table>\n");
}
