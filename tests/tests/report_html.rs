//! `report.html` opens in headless Chromium without console errors and shows every plot,
//! the schedule diagram with one window per agent among them.
//!
//! Needs Debian's `chromium` package (`.ci/run` installs it); without it the test fails
//! and says so, rather than passing unseen.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use latency_tools::report::PLOTS;
use latency_tools::synthetic::synthetic_run;

const CHROMIUM_TIMEOUT: Duration = Duration::from_secs(90);

fn fresh_dir(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("phalanx-report-html-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn chromium() -> PathBuf {
    let candidates = [
        PathBuf::from("/usr/bin/chromium"),
        PathBuf::from("/usr/bin/chromium-browser"),
    ];
    let in_path = std::env::var_os("PATH")
        .map(|p| {
            std::env::split_paths(&p)
                .map(|d| d.join("chromium"))
                .collect::<Vec<_>>()
        })
        .unwrap_or_default();
    candidates
        .into_iter()
        .chain(in_path)
        .find(|p| p.is_file())
        .unwrap_or_else(|| {
            panic!(
                "chromium is not installed (looked for /usr/bin/chromium and chromium in PATH): \
             install Debian's `chromium` package (apt-get install chromium), as .ci/run does"
            )
        })
}

/// Loads `page` in headless Chromium; returns the DOM after its scripts ran, and the
/// browser's log (console messages appear there as `...:CONSOLE...` lines).
fn load_in_chromium(page: &Path) -> (String, String) {
    let profile = fresh_dir("profile");
    let mut child = Command::new(chromium())
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("file://{}", page.display()))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("chromium starts");
    // Read both pipes in threads so neither can fill and stall the browser.
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let out_t = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let err_t = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > CHROMIUM_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium did not finish within {CHROMIUM_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (dom, log) = (out_t.join().unwrap(), err_t.join().unwrap());
    let _ = std::fs::remove_dir_all(&profile);
    assert!(status.success(), "chromium failed ({status}):\n{log}");
    (dom, log)
}

/// Loads `page` as [`load_in_chromium`] does, fails on any console message, and returns
/// the DOM. With `outside`, first checks that the page is self-contained: no scripts,
/// styles, images or fonts from anywhere else.
fn load_quietly(page: &Path, outside: bool) -> String {
    let name = page.file_name().unwrap().to_string_lossy();
    let html = std::fs::read_to_string(page).unwrap();
    let needles = [
        "src=\"http",
        "href=\"http",
        "src='http",
        "@import",
        "url(http",
        "<link",
    ];
    for needle in needles.iter().filter(|_| outside) {
        assert!(
            !html.contains(needle),
            "{name} references an outside resource: {needle}"
        );
    }
    let (dom, log) = load_in_chromium(page);
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(
        console.is_empty(),
        "console messages while loading {name}:\n{}",
        console.join("\n")
    );
    dom
}

#[test]
fn report_html_loads_in_chromium_without_console_errors_and_shows_every_plot() {
    let dir = fresh_dir("run");
    let (meta, records) = synthetic_run(8.0);
    latency_tools::write_run(&dir, &meta, &records).expect("write_run");
    let page = dir.join("report.html");
    let dom = load_quietly(&page, true);
    assert!(
        dom.contains("data-plots-ready=\"yes\""),
        "the page did not find all its plots: {}",
        marker(&dom)
    );
    assert!(
        dom.contains("data-errors=\"0\""),
        "the page counted script errors: {}",
        marker(&dom)
    );
    for (id, _) in PLOTS {
        let figure = figure(&dom, id);
        assert!(figure.contains("<svg"), "plot {id} has no <svg>");
        assert!(
            figure.matches("<polyline").count()
                + figure.matches("<circle").count()
                + figure.matches("<rect").count()
                > 3,
            "plot {id} is empty"
        );
    }
    // The schedule diagram draws one window per agent, and the leader's packets.
    let schedule = figure(&dom, "schedule");
    assert_eq!(
        schedule.matches("class=\"window\"").count(),
        records.agents.len(),
        "one window per agent in the schedule diagram"
    );
    for agent in 0..records.agents.len() {
        assert!(schedule.contains(&format!("data-agent=\"{agent}\"")));
    }
    assert_eq!(
        schedule.matches("class=\"packet\"").count(),
        2,
        "0 -> 1, 0 -> 2"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The `<figure>` of plot `id` in the DOM.
fn figure<'a>(dom: &'a str, id: &str) -> &'a str {
    let at = dom
        .find(&format!("id=\"plot-{id}\""))
        .unwrap_or_else(|| panic!("plot {id} missing from the DOM"));
    &dom[at..dom[at..].find("</figure>").map_or(dom.len(), |e| at + e)]
}

fn marker(dom: &str) -> &str {
    let at = dom.find("<body").unwrap_or(0);
    &dom[at..dom.len().min(at + 120)]
}

#[test]
fn report_html_is_written_and_references_every_plot_after_a_rebuild() {
    let dir = fresh_dir("rebuild");
    let (meta, records) = synthetic_run(3.0);
    latency_tools::write_run(&dir, &meta, &records).expect("write_run");
    std::fs::remove_file(dir.join("report.html")).unwrap();
    let path = latency_tools::redraw_report(&dir).expect("redraw_report");
    let html = std::fs::read_to_string(path).unwrap();
    for (id, _) in PLOTS {
        assert!(
            html.contains(&format!("id=\"plot-{id}\"")),
            "plot {id} missing"
        );
    }
    assert_eq!(html.matches("<svg").count(), PLOTS.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A sampled seed-000 run (ring of 3, position consensus, the leader's observer) through
/// the one loop, its files written as `phalanx simulate` writes them.
fn seed_000_run(dir: &Path) {
    use agents::laplacian::sampled::{DoubleIntegrator, DoubleIntegratorConfig};
    use agents::laplacian::sampled_run::TrajectorySink;
    use agents::laplacian::scenario::Scenario;
    use agents::laplacian::summary::ConsensusSummary;

    let text = include_str!("../../scenarios/ring3-position-observer.toml");
    let scenario = Scenario::from_toml("ring3-position-observer.toml", text).unwrap();
    let model = DoubleIntegrator::new(DoubleIntegratorConfig::from_scenario(&scenario).unwrap());
    let mut sink = TrajectorySink::new(&scenario, 1);
    let setup = model.sim_setup(&scenario);
    agents::sim::run(&model, &setup, &agents::instrument::NoClock, &mut sink);
    let (run, _) = sink.finish();
    let summary = ConsensusSummary::new(&scenario, &run);
    latency_tools::consensus::write_outputs(dir, &summary, &scenario.description, &run)
        .expect("write_outputs");
}

#[test]
fn seed_000_report_loads_in_chromium_without_console_errors_and_shows_its_plots() {
    let dir = fresh_dir("seed000");
    seed_000_run(&dir);
    let dom = load_quietly(&dir.join("report.html"), false);
    for id in ["tracking", "spread", "centre-error", "observer-error"] {
        let figure = figure(&dom, id);
        assert!(figure.contains("<svg"), "plot {id} has no <svg>");
        assert!(
            figure.matches("<polyline").count() + figure.matches("<path").count() > 1,
            "plot {id} is empty"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn compare_html_loads_in_chromium_without_console_errors_and_shows_a_plot_per_metric() {
    use latency_tools::compare::{Settings, Side, compare, input, render};
    let side = |name: &str, seconds: f64| -> Side {
        let dir = fresh_dir(name);
        let (meta, records) = synthetic_run(seconds);
        latency_tools::write_run(&dir, &meta, &records).expect("write_run");
        Side {
            label: name.into(),
            runs: input::side(&dir).expect("a run directory"),
        }
    };
    let report = compare(
        &[side("cmp-a", 8.0), side("cmp-b", 6.0)],
        &Settings::default(),
    )
    .expect("like for like");
    let page = fresh_dir("compare").join("compare.html");
    std::fs::write(&page, render::html(&report).unwrap()).unwrap();
    let dom = load_quietly(&page, true);
    assert!(!report.curves.is_empty());
    assert_eq!(
        dom.matches("<svg").count(),
        report.curves.len(),
        "one plot per metric"
    );
    assert!(
        dom.contains("99.99 %"),
        "the percentile axis reaches 99.99 %"
    );
    let rows = report.comparisons[0].rows.len();
    assert_eq!(
        dom.matches("<tr class=").count(),
        rows,
        "every row of the table"
    );
}
