//! What a bench that prints its figures (`bench ipc`, `bench wakeup`) keeps with `--out
//! DIR`, so that `phalanx compare`, `--save-baseline` and `--baseline` work on it as on a
//! run: `DIR/summary.json` (the printed report under `bench`, with the bench's name as
//! its model and the machine's facts) and `DIR/histograms.hlog` (one histogram per
//! metric and round or block of samples, tagged `a0.<metric>`).

use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use hdrhistogram::Histogram;
use latency_tools::hlog::{Interval, write_interval_log};
use serde_json::json;

/// The measured histograms of one bench run: per metric, its intervals in order.
pub struct Measured<'h> {
    /// `bench ipc`, `bench wakeup`: what `compare` holds equal as the model.
    pub bench: &'static str,
    /// The sample period the bench measured at, s (0 when it has none).
    pub period_s: f64,
    /// What one interval of the log is (a round, a block of samples).
    pub interval: &'static str,
    pub metrics: Vec<(&'static str, Vec<&'h Histogram<u64>>)>,
}

/// Writes `report` (what the bench printed) and `measured` into `out` (created if
/// missing); replaces what an earlier bench left there.
pub fn keep(out: &Path, report: &serde_json::Value, measured: &Measured<'_>) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let tags: Vec<String> = (measured.metrics.iter())
        .map(|(metric, _)| format!("a0.{metric}"))
        .collect();
    let second = Duration::from_secs(1);
    let intervals: Vec<Interval<'_>> = (measured.metrics.iter().zip(&tags))
        .flat_map(|((_, rounds), tag)| {
            rounds.iter().enumerate().map(move |(n, h)| Interval {
                tag,
                start: second * n as u32,
                length: second,
                histogram: h,
            })
        })
        .collect();
    let comment = format!(
        "phalanx {}: tags a0.<metric>, values in ns; each interval is one {}, numbered in seconds",
        measured.bench, measured.interval
    );
    write_interval_log(&out.join(latency_tools::files::HLOG), &comment, &intervals)?;
    let summary = json!({
        "model": measured.bench,
        "scenario": measured.bench,
        "T_s": measured.period_s,
        "agents": [{ "id": 0 }],
        "machine": latency_tools::meta::Machine::detect(Vec::new(), None),
        "phalanx_version": env!("CARGO_PKG_VERSION"),
        "bench": report,
        "files": [latency_tools::files::SUMMARY_JSON, latency_tools::files::HLOG],
    });
    latency_tools::files::write_atomic(
        &out.join(latency_tools::files::SUMMARY_JSON),
        &serde_json::to_vec_pretty(&summary)?,
    )?;
    Ok(())
}

/// Blocks of consecutive messages a path's latencies are kept in.
pub const BLOCKS: u64 = 10;

/// One-way latencies, 1 ns to 60 s, of up to `measured` messages, in [`BLOCKS`] blocks
/// of consecutive messages: `--out` keeps them as the intervals `phalanx compare`
/// resamples.
pub struct Latencies {
    pub blocks: Vec<Histogram<u64>>,
    per_block: u64,
    recorded: u64,
}

impl Latencies {
    pub fn new(measured: u64) -> anyhow::Result<Latencies> {
        Ok(Latencies {
            blocks: vec![Histogram::new_with_bounds(1, 60_000_000_000, 3)?],
            per_block: measured.div_ceil(BLOCKS).max(1),
            recorded: 0,
        })
    }

    pub fn record(&mut self, latency_ns: u64) {
        let block = (self.recorded / self.per_block) as usize;
        if block == self.blocks.len() {
            self.blocks.push(Histogram::new_from(&self.blocks[0]));
        }
        self.blocks[block].saturating_record(latency_ns);
        self.recorded += 1;
    }

    pub fn recorded(&self) -> u64 {
        self.recorded
    }

    /// Every block together.
    pub fn whole(&self) -> Histogram<u64> {
        let mut all = Histogram::new_from(&self.blocks[0]);
        for b in &self.blocks {
            all.add(b).expect("the blocks share their bounds");
        }
        all
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_kept_bench_reads_as_a_run_with_one_interval_per_round() {
        let dir = std::env::temp_dir().join(format!("phalanx-kept-{}", std::process::id()));
        let mut rounds = vec![latency_tools::recorder::new_histogram(); 3];
        for (n, h) in rounds.iter_mut().enumerate() {
            for v in 0..100u64 {
                h.record(1_000 * (n as u64 + 1) + v).unwrap();
            }
        }
        let measured = Measured {
            bench: "bench test",
            period_s: 0.001,
            interval: "round",
            metrics: vec![("lateness", rounds.iter().collect())],
        };
        keep(&dir, &json!({ "figure": 1 }), &measured).unwrap();
        let run = latency_tools::compare::input::read(&dir).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(run.summary["model"], "bench test");
        assert_eq!(run.summary["bench"]["figure"], 1);
        let lateness = &run.intervals["a0.lateness"];
        assert_eq!(lateness.len(), 3);
        assert_eq!(lateness[2].0, 2.0);
    }
}
