//! `phalanx replay`: a finished run re-executed in virtual time on its recorded
//! schedule ([`agents::replay`]), checked bit for bit against the run's records, and
//! written as a normal run directory by the one writer of a run's files
//! ([`crate::run_files::stream_files`]), so that `report` and `compare` read it.
//!
//! With another controller configuration (`--scenario`, `--mode`, `--horizon`) it is a
//! "what if": the same releases and the same packet pattern (which sender sample each
//! slot held at each sample) drive the other controller, and nothing is checked.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use agents::agent::{Model, Value};
use agents::replay::{Divergence, Incarnation, Replayed};
use agents::run_records::{AgeRecord, PacketRecord};
use agents::runner::{Logged, RunnerConfig, Sink};
use anyhow::Context;

use crate::agent_file::log_paths;
use crate::agent_log::{LogReader, RecordLog, Ring};
use crate::exit::BadInput;
use crate::launcher::FaultEvent;
use crate::process::schedule_log;
use crate::registry::{Executable, ProcessScenario};
use crate::request::{OverrideArgs, RunRequest};
use crate::run_logs::RunLogs;
use crate::scenario_file::ScenarioText;

/// What to replay and where to write it (the command line's `phalanx replay`).
#[derive(Clone, Debug, Default)]
pub struct ReplayRequest {
    /// The run's directory.
    pub dir: PathBuf,
    /// Where the replay's run directory goes (None: `out/<name>-replay`).
    pub out: Option<PathBuf>,
    pub overwrite: bool,
    /// Check and write only this agent's records.
    pub agent: Option<usize>,
    /// Check and write only the samples planned in `[from_ns, to_ns]`.
    pub from_ns: Option<i64>,
    pub to_ns: Option<i64>,
    /// A "what if": this scenario file instead of the run's.
    pub scenario: Option<PathBuf>,
    /// A "what if": these overrides over the run's (`--mode`, `--horizon`).
    pub overrides: OverrideArgs,
}

impl ReplayRequest {
    /// Another controller configuration than the run's: nothing is checked.
    pub fn what_if(&self) -> bool {
        self.scenario.is_some() || self.overrides.mode.is_some() || self.overrides.horizon.is_some()
    }

    /// Whether the sample of `agent` planned at `t_ns` is checked and written.
    fn keeps(&self, agent: usize, t_ns: i64) -> bool {
        self.agent.is_none_or(|a| a == agent)
            && self.from_ns.is_none_or(|f| t_ns >= f)
            && self.to_ns.is_none_or(|t| t_ns <= t)
    }
}

/// What a replay found.
#[derive(Debug)]
pub struct ReplayOutcome {
    /// The replay's run directory.
    pub out: PathBuf,
    /// Samples compared (or, for a "what if", written).
    pub samples: u64,
    /// The first divergence (None: identical, or a "what if").
    pub divergence: Option<Divergence>,
}

fn bad(text: String) -> anyhow::Error {
    anyhow::Error::new(BadInput(text))
}

/// The run of model `M` in `req.dir` (its scenario `st`) replayed: everything the run left
/// is read and checked first (bad input writes nothing), then the replay's directory is
/// claimed, the replay written into its `agents/`, and its files streamed from there.
pub fn replay_model<M: Executable>(
    st: &ScenarioText,
    req: &ReplayRequest,
) -> anyhow::Result<ReplayOutcome> {
    let dir = &req.dir;
    let work = dir.join("agents");
    let launch = crate::rebuild::read_launch_args(&work).map_err(|e| {
        bad(format!(
            "{} is not the directory of a finished `phalanx run`: {e:#}",
            dir.display()
        ))
    })?;
    let run = M::process(st, &launch.overrides.overrides())?;
    let (st2, overrides) = configuration::<M>(st, &launch.overrides, req)?;
    let sc = M::process(&st2, &overrides.overrides())?;
    refuse_other_formation(&run.model, &sc.model, req)?;
    let n = sc.model.agents();
    let logs = crate::rebuild::run_logs(&work, n)?
        .ok_or_else(|| crate::rebuild::nothing_to_report(dir))?;
    let schedules = read_schedules(&run.model, &logs)?;
    let sends = send_instants::<M>(&logs, &schedules, run.model.period_ns())?;
    let events = run_events(dir)?;
    let plant_clock: agents::runner::PlantClock = launch.plant_clock.into();
    let replayed: Vec<Replayed<'_>> = (schedules.iter().enumerate())
        .map(|(i, incs)| Replayed {
            cfg: RunnerConfig {
                id: i,
                offset_ns: incs.first().map_or(0, |inc| inc.header.offset_ns),
                deadline_ns: sc.deadline_ns,
                overrun: sc.overrun,
                plant_clock,
                bound_ns: sc.bound_ns,
            },
            incarnations: incs,
        })
        .collect();
    let req_run = RunRequest {
        scenario: Some(
            req.scenario
                .clone()
                .unwrap_or_else(|| dir.join("scenario.toml")),
        ),
        overrides: overrides.clone(),
        ..RunRequest::default()
    };
    let settings = M::run_settings(&st2, &req_run)?;
    let out = req
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(format!("{}-replay", settings.name)));
    refuse_the_run_itself(dir, &out)?;
    let claim = crate::out_dir::claim(
        &out,
        crate::out_dir::Owner::Run("replay"),
        crate::out_dir::Replace::from_overwrite(req.overwrite),
    )?;
    let out_work = out.join("agents");
    std::fs::create_dir_all(&out_work)
        .with_context(|| format!("creating {}", out_work.display()))?;
    let mut sink = ReplaySink::<M>::new(req, &logs, &schedules, &out_work)?;
    // A check writes the run's own CPU columns (the host's, not the model's: nothing to
    // recompute); a "what if" runs another controller, whose own phases are measured here,
    // on this thread, as a simulation measures them.
    let inputs = (&sends, !req.what_if());
    let replayed = if req.what_if() {
        let cpu = agents::instrument::ThreadCpuClock;
        agents::replay::replay(&sc.model, &replayed, inputs, &cpu, &mut sink)
    } else {
        let cpu = agents::instrument::NoClock;
        agents::replay::replay(&sc.model, &replayed, inputs, &cpu, &mut sink)
    };
    let (samples, records) = sink.finish()?;
    let bodies = match replayed {
        Ok(found) => {
            if found.send_estimated > 0 {
                errln!(
                    "warning: {} packets the run's agents read are not in its packet records (records lost): the replay stamped them with their senders' publish instants",
                    found.send_estimated
                );
            }
            found.first_body
        }
        Err(d) => Some(d),
    };
    let divergence = earliest([bodies, records]);
    write_run_files::<M>(
        (&out, &st2, &req_run, &events),
        (&settings, &sc, plant_clock),
    )?;
    drop(claim);
    Ok(ReplayOutcome {
        out,
        samples,
        divergence,
    })
}

/// The earliest of some divergences, by planned instant.
fn earliest(found: [Option<Divergence>; 2]) -> Option<Divergence> {
    found
        .into_iter()
        .flatten()
        .min_by_key(|d| (d.t_ns, d.agent))
}

/// The scenario and overrides the replay runs: the run's, or a "what if"'s (the other
/// scenario file, and `--mode`, `--horizon` over the run's overrides).
fn configuration<M: Executable>(
    st: &ScenarioText,
    launched: &OverrideArgs,
    req: &ReplayRequest,
) -> anyhow::Result<(ScenarioText, OverrideArgs)> {
    let st2 = match &req.scenario {
        None => st.clone(),
        Some(path) => {
            let other = crate::scenario_file::read(Some(path))?;
            let model = crate::cmd::models::for_scenario(&other)?.name();
            if model != M::NAME {
                return Err(bad(format!(
                    "{}: model \"{model}\", but the run is of model \"{}\": a \"what if\" runs another configuration of the run's model",
                    path.display(),
                    M::NAME
                )));
            }
            other
        }
    };
    let mut overrides = launched.clone();
    overrides.mode = req.overrides.mode.or(launched.mode);
    overrides.horizon = req.overrides.horizon.or(launched.horizon);
    Ok((st2, overrides))
}

/// Refuses (exit 2) a configuration that cannot run on the run's schedule: another
/// number of agents, topology or period; and a narrowing to an agent that does not exist.
fn refuse_other_formation<M: Model>(run: &M, other: &M, req: &ReplayRequest) -> anyhow::Result<()> {
    let what = req
        .scenario
        .as_ref()
        .map_or("the overrides".to_string(), |p| p.display().to_string());
    if other.agents() != run.agents() {
        return Err(bad(format!(
            "{what}: {} agents, but the run has {}: a replay keeps the run's agents",
            other.agents(),
            run.agents()
        )));
    }
    if other.period_ns() != run.period_ns() {
        return Err(bad(format!(
            "{what}: period {} ns, but the run's is {} ns: a replay keeps the run's releases",
            other.period_ns(),
            run.period_ns()
        )));
    }
    if let Some(i) = (0..run.agents()).find(|&i| other.neighbours(i) != run.neighbours(i)) {
        return Err(bad(format!(
            "{what}: agent {i} reads agents {:?}, but in the run it read {:?}: a replay keeps the run's topology (the packets each agent held)",
            other.neighbours(i),
            run.neighbours(i)
        )));
    }
    if let Some(a) = req.agent.filter(|&a| a >= run.agents()) {
        return Err(bad(format!(
            "--agent {a}: the run has agents 0..{}",
            run.agents() - 1
        )));
    }
    Ok(())
}

/// Refuses (exit 2) an output directory that is the run's own: its files would be
/// replaced by the replay's.
fn refuse_the_run_itself(dir: &Path, out: &Path) -> anyhow::Result<()> {
    let same = match (dir.canonicalize(), out.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same {
        return Err(bad(format!(
            "--out {} is the run's own directory: give another --out",
            out.display()
        )));
    }
    Ok(())
}

/// Every incarnation's schedule, per agent, checked against the run's model.
fn read_schedules<M: Model>(model: &M, logs: &RunLogs) -> anyhow::Result<Vec<Vec<Incarnation>>> {
    let mut all = Vec::with_capacity(logs.agents.len());
    for (i, a) in logs.agents.iter().enumerate() {
        if a.stems.is_empty() {
            return Err(bad(format!(
                "agent {i} left no records in this run's agents/ (a run on several hosts keeps each host's agents on that host): a replay needs every agent's schedule"
            )));
        }
        let mut incs = Vec::with_capacity(a.stems.len());
        for stem in &a.stems {
            let inc = schedule_log::read(stem)?;
            let file = schedule_log::path(stem);
            let h = &inc.header;
            let wrong = |what: String| bad(format!("{}: {what}", file.display()));
            if h.model != M::NAME {
                return Err(wrong(format!(
                    "written by a run of model \"{}\", but the run's scenario is of model \"{}\"",
                    h.model,
                    M::NAME
                )));
            }
            if h.agent as usize != i || h.neighbours as usize != model.neighbours(i).len() {
                return Err(wrong(format!(
                    "agent {} with {} neighbours, but the file is agent {i}'s, which reads {}",
                    h.agent,
                    h.neighbours,
                    model.neighbours(i).len()
                )));
            }
            if h.period_ns != model.period_ns() {
                return Err(wrong(format!(
                    "period {} ns, but the run's scenario says {} ns",
                    h.period_ns,
                    model.period_ns()
                )));
            }
            incs.push(inc);
        }
        all.push(incs);
    }
    Ok(all)
}

/// The send instant every delivered packet carried, from the receivers' packet records
/// (a packet's sample index from its stamp: `sample_ns = k T + eps_j`), and that of each
/// body a restarted agent resumed from, from the file the launcher saved it to
/// (`<stem>.resume`).
fn send_instants<M: Executable>(
    logs: &RunLogs,
    schedules: &[Vec<Incarnation>],
    period_ns: i64,
) -> anyhow::Result<agents::replay::SendInstants> {
    let offsets: Vec<i64> = (schedules.iter())
        .map(|incs| incs.first().map_or(0, |inc| inc.header.offset_ns))
        .collect();
    let mut sends = agents::replay::SendInstants::new();
    for (i, (a, incs)) in logs.agents.iter().zip(schedules).enumerate() {
        for (stem, inc) in a.stems.iter().zip(incs) {
            let Some(from) = inc.header.resumed_from else {
                continue;
            };
            let mut path = stem.as_os_str().to_owned();
            path.push(".resume");
            let saved = crate::process::resume::read::<M::Body>(Path::new(&path))
                .map_err(|e| bad(format!("{e:#}")))?;
            if saved.sample_index != from {
                return Err(bad(format!(
                    "{}: the body of sample {}, but the schedule says agent {i} resumed from sample {from}",
                    Path::new(&path).display(),
                    saved.sample_index
                )));
            }
            sends.insert((i, from), saved.send_ns);
        }
    }
    for stem in logs.agents.iter().flat_map(|a| &a.stems) {
        for p in LogReader::<PacketRecord>::open(&log_paths(stem)[1])? {
            let p = p?;
            let Some(&eps) = offsets.get(p.from as usize) else {
                continue;
            };
            let since = p.sample_ns - eps;
            if p.fate == agents::run_records::PacketFate::Delivered && since >= 0 {
                sends.insert((p.from as usize, (since / period_ns) as u64), p.send_ns);
            }
        }
    }
    Ok(sends)
}

/// The run's fault events (its `faults.json`), for the replay's: what the launcher did
/// happened in the run, not in the replay, which re-does its restarts from the schedule.
fn run_events(dir: &Path) -> anyhow::Result<Vec<FaultEvent>> {
    #[derive(serde::Deserialize)]
    struct Faults {
        events: Vec<Event>,
    }
    #[derive(serde::Deserialize)]
    struct Event {
        t_s: f64,
        agent: usize,
        kind: String,
        detail: String,
    }
    let path = dir.join("faults.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        bad(format!(
            "{}: {e}: a finished run writes it; rebuild a dead run's files with `phalanx report {}` first",
            path.display(),
            dir.display()
        ))
    })?;
    let faults: Faults = serde_json::from_str(&text)
        .map_err(|e| bad(format!("{}: not a run's faults file: {e}", path.display())))?;
    (faults.events.into_iter())
        .map(|e| {
            let kind = (FaultEvent::KINDS.iter())
                .find(|k| **k == e.kind)
                .ok_or_else(|| {
                    bad(format!(
                        "{}: event kind \"{}\" is none of {:?}: a file of another Phalanx version",
                        path.display(),
                        e.kind,
                        FaultEvent::KINDS
                    ))
                })?;
            Ok(FaultEvent {
                t_s: e.t_s,
                agent: e.agent,
                kind,
                detail: e.detail,
            })
        })
        .collect()
}

/// A record log the replay writes, flushed whenever its ring is full.
struct Written<T: Copy> {
    log: RecordLog<T>,
    ring: Arc<Ring>,
}

impl<T: Copy> Written<T> {
    fn create(path: &Path) -> anyhow::Result<Self> {
        let log = RecordLog::create(path, 4096)?;
        let ring = log.ring();
        Ok(Written { log, ring })
    }

    fn push(&mut self, record: T) -> anyhow::Result<()> {
        if !self.log.push(record) {
            self.ring.flush()?;
            anyhow::ensure!(self.log.push(record), "a flushed ring takes a record");
        }
        Ok(())
    }
}

/// One incarnation's output logs, and the run's samples it is checked against.
struct Output<M: Model> {
    /// The planned instant of the incarnation's first sample, ns since t0.
    start_ns: i64,
    samples: Written<Logged<M::Record>>,
    ages: Written<AgeRecord>,
    run: LogReader<Logged<M::Record>>,
}

/// Where the replay's records go: each agent's incarnation logs in the replay's
/// `agents/` (those `req` keeps), each sample compared with the run's as it comes.
struct ReplaySink<'r, M: Model> {
    req: &'r ReplayRequest,
    /// Per agent, its incarnations, and the one its records go to now.
    agents: Vec<(Vec<Output<M>>, usize)>,
    checked: u64,
    first: Option<Divergence>,
    failed: Option<anyhow::Error>,
}

impl<'r, M: Executable> ReplaySink<'r, M> {
    /// The replay's logs in `out_work`, one set per incarnation of the run's `logs`; the
    /// run's packet records (the network the run met) are copied there as they are kept.
    fn new(
        req: &'r ReplayRequest,
        logs: &RunLogs,
        schedules: &[Vec<Incarnation>],
        out_work: &Path,
    ) -> anyhow::Result<Self> {
        let mut agents = Vec::new();
        for (i, (a, incs)) in logs.agents.iter().zip(schedules).enumerate() {
            let mut outs = Vec::new();
            for (stem, inc) in a.stems.iter().zip(incs) {
                let name = stem.file_name().context("an agent's log stem has a name")?;
                let to = out_work.join(name);
                let [samples, packets, ages, info] = log_paths(&to);
                let [run_samples, run_packets, _, run_info] = log_paths(stem);
                copy_packets(req, i, &run_packets, &packets)?;
                if run_info.exists() {
                    std::fs::copy(&run_info, &info)
                        .with_context(|| format!("copying {}", run_info.display()))?;
                }
                let h = &inc.header;
                outs.push(Output {
                    start_ns: h.start_k as i64 * h.period_ns + h.offset_ns,
                    samples: Written::create(&samples)?,
                    ages: Written::create(&ages)?,
                    run: LogReader::open(&run_samples)?,
                });
            }
            agents.push((outs, 0));
        }
        Ok(ReplaySink {
            req,
            agents,
            checked: 0,
            first: None,
            failed: None,
        })
    }

    /// Flushes every log; the samples checked and the first divergence in the records.
    fn finish(self) -> anyhow::Result<(u64, Option<Divergence>)> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        for (outs, _) in &self.agents {
            for o in outs {
                o.samples.ring.flush()?;
                o.ages.ring.flush()?;
            }
        }
        Ok((self.checked, self.first))
    }

    /// The output of agent `agent`'s sample planned at `t_ns`: its incarnation's.
    fn output(&mut self, agent: usize, t_ns: i64) -> &mut Output<M> {
        let (outs, at) = &mut self.agents[agent];
        while *at + 1 < outs.len() && t_ns >= outs[*at + 1].start_ns {
            *at += 1;
        }
        &mut outs[*at]
    }

    fn sample_or_fail(&mut self, r: &Logged<M::Record>) -> anyhow::Result<()> {
        let keep = self.req.keeps(r.agent as usize, r.t_ns);
        let check = !self.req.what_if();
        self.checked += u64::from(keep);
        let o = self.output(r.agent as usize, r.t_ns);
        let run = o.run.next().transpose()?;
        if !keep {
            return Ok(());
        }
        if !check {
            return o.samples.push(*r);
        }
        let diverged = compare(r, run.as_ref());
        let written = match (&diverged, run) {
            // Identical but for the CPU columns: the run's record is the replay's.
            (None, Some(run)) => run,
            // The run's timing beside the replay's values, for the report to show.
            (Some(_), Some(run)) if run.k == r.k => Logged {
                timing: run.timing,
                ..*r
            },
            _ => *r,
        };
        o.samples.push(written)?;
        if self.first.is_none() {
            self.first = diverged;
        }
        Ok(())
    }
}

impl<M: Executable> Sink<M::Record> for ReplaySink<'_, M> {
    fn sample(&mut self, r: &Logged<M::Record>) {
        if self.failed.is_none()
            && let Err(e) = self.sample_or_fail(r)
        {
            self.failed = Some(e);
        }
    }

    /// The replay's transport delivers nothing itself: the run's packet records are
    /// copied ([`copy_packets`]).
    fn packet(&mut self, _: &PacketRecord) {}

    fn age(&mut self, r: &AgeRecord) {
        if self.failed.is_some() || !self.req.keeps(r.to as usize, r.t_ns) {
            return;
        }
        if let Err(e) = self.output(r.to as usize, r.t_ns).ages.push(*r) {
            self.failed = Some(e);
        }
    }
}

/// Copies agent `agent`'s packet records from `from` to `to`, those `req` keeps.
fn copy_packets(req: &ReplayRequest, agent: usize, from: &Path, to: &Path) -> anyhow::Result<()> {
    let mut out = Written::<PacketRecord>::create(to)?;
    for p in LogReader::<PacketRecord>::open(from)? {
        let p = p?;
        if req.keeps(agent, p.recv_ns) {
            out.push(p)?;
        }
    }
    out.ring.flush()
}

/// The first column in which the replayed sample `got` differs from the run's `want`,
/// bit for bit; timing columns (the CPU a sample cost) are not compared.
fn compare<R: agents::agent::Record>(
    got: &Logged<R>,
    want: Option<&Logged<R>>,
) -> Option<Divergence> {
    let at = |field: &str, detail: String| Divergence {
        agent: got.agent as usize,
        k: got.k,
        t_ns: got.t_ns,
        field: field.into(),
        detail,
    };
    let Some(want) = want else {
        return Some(at("k", "the run recorded no such sample".into()));
    };
    if want.k != got.k {
        return Some(at("k", format!("the run's next sample is {}", want.k)));
    }
    let (mut g, mut w) = (Vec::new(), Vec::new());
    got.values(&mut |v| g.push(v));
    want.values(&mut |v| w.push(v));
    let columns = Logged::<R>::columns();
    for ((name, g), w) in columns.zip(g).zip(w) {
        if timing_column(name) || same_bits(g, w) {
            continue;
        }
        return Some(at(name, format!("replay {g}, run {w}")));
    }
    None
}

/// A column that measures the host's CPU rather than the model (not recorded in the
/// schedule, so not replayed).
fn timing_column(name: &str) -> bool {
    name.contains("cpu")
}

fn same_bits(a: Value, b: Value) -> bool {
    match (a, b) {
        (Value::Float(a), Value::Float(b)) => a.to_bits() == b.to_bits(),
        (a, b) => a == b,
    }
}

/// The replay's run directory from the logs it wrote, by the one writer of a run's files:
/// the scenario, how it was run, every file and the summary (its restarts).
fn write_run_files<M: Executable>(
    (out, st, req, events): (&Path, &ScenarioText, &RunRequest, &[FaultEvent]),
    (settings, sc, plant_clock): (
        &crate::registry::RunSettings,
        &ProcessScenario<M>,
        agents::runner::PlantClock,
    ),
) -> anyhow::Result<()> {
    let work = out.join("agents");
    std::fs::write(out.join("scenario.toml"), &st.text)
        .with_context(|| format!("writing {}", out.join("scenario.toml").display()))?;
    crate::rebuild::write_launch_args(&work, &req.overrides, plant_clock)?;
    let n = sc.model.agents();
    let logs = crate::rebuild::run_logs(&work, n)?
        .ok_or_else(|| crate::rebuild::nothing_to_report(out))?;
    let infos = crate::rebuild::logged_infos(&logs, &settings.offsets_ns);
    let written = crate::run_files::stream_files::<M>(
        (out, st, req),
        (&settings.name, sc, plant_clock.as_str()),
        &logs,
        &infos,
    )?;
    for f in &written.failures {
        errln!("warning: {f}");
    }
    let mut summary = written.summary;
    let tally = &written.gathered.tally;
    crate::annotate::faults((out, &mut summary), tally, events, &logs.restarts())?;
    crate::annotate::processes(&mut summary, tally, &logs.files());
    summary.completion = Some(crate::annotate::Completion::collected(tally, None, &[]));
    summary.write(out)
}
