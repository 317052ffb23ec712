//! System calls per sample of each agent's sample-loop thread, counted with strace: `bench
//! loop` runs its star once more under `strace -ff` (a short run of the executor alone) and
//! reads one file per thread. The loop thread is the one that sleeps on absolute time;
//! only the calls between its first and its last such sleep count, so set-up and exit
//! are left out. Under strace the loop runs late and skips releases: these are counts,
//! not times.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

/// The absolute-time sleep of the sample loop, as strace prints it.
const LOOP_SLEEP: &str = "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ";

/// The calls of one loop thread.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ThreadCalls {
    /// Its id, from strace's file name.
    pub tid: u32,
    /// Absolute-time sleeps: samples taken, plus one.
    pub sleeps: u64,
    /// Calls per sample by name, the sleep included (1.0).
    pub per_sample: BTreeMap<String, f64>,
    /// Calls per sample besides the one sleep.
    pub others_per_sample: f64,
}

/// Calls per sample other than the loop's one sleep.
fn others(per_sample: &BTreeMap<String, f64>) -> f64 {
    let sleep = "clock_nanosleep";
    (per_sample.iter())
        .filter(|(name, _)| name.as_str() != sleep)
        .map(|(_, n)| n)
        .sum::<f64>()
        + (per_sample.get(sleep).copied().unwrap_or(0.0) - 1.0).max(0.0)
}

/// The loop threads' calls from one strace file per thread, `DIR/tr.<tid>`: the threads
/// with more than 10 absolute-time sleeps, in tid order.
pub fn count(dir: &Path) -> std::io::Result<Vec<ThreadCalls>> {
    let mut threads = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        let Some(tid) = (path.file_name().and_then(|n| n.to_str()))
            .and_then(|n| n.strip_prefix("tr."))
            .and_then(|t| t.parse().ok())
        else {
            continue;
        };
        if let Some(calls) = loop_calls(tid, &std::fs::read_to_string(&path)?) {
            threads.push(calls);
        }
    }
    threads.sort_by_key(|t| t.tid);
    Ok(threads)
}

/// The calls between the first and the last absolute-time sleep of one thread's trace;
/// None when it is no sample loop.
fn loop_calls(tid: u32, trace: &str) -> Option<ThreadCalls> {
    let mut total: BTreeMap<String, u64> = BTreeMap::new();
    let mut pending: BTreeMap<String, u64> = BTreeMap::new();
    let mut sleeps = 0u64;
    for line in trace.lines() {
        let is_sleep = line.starts_with(LOOP_SLEEP) && line.contains("NULL)");
        if is_sleep {
            if sleeps > 0 {
                for (name, n) in std::mem::take(&mut pending) {
                    *total.entry(name).or_default() += n;
                }
            }
            sleeps += 1;
        }
        if sleeps > 0 {
            // A call's line starts with its name; strace's own notes start otherwise.
            let name = line.split('(').next().unwrap_or("");
            if !name.is_empty() && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_') {
                *pending.entry(name.to_string()).or_default() += 1;
            }
        }
    }
    if sleeps <= 10 {
        return None;
    }
    let samples = (sleeps - 1) as f64;
    let per_sample = (total.into_iter())
        .map(|(name, n)| (name, n as f64 / samples))
        .collect();
    Some(ThreadCalls {
        tid,
        sleeps,
        others_per_sample: others(&per_sample),
        per_sample,
    })
}

/// Runs `phalanx bench loop` for the executor's star alone (`--trace-child`) under
/// `strace -ff -o DIR/tr`, then counts. Err says why nothing was counted (strace missing,
/// or the traced run failing).
pub fn traced_star(
    (rate, agents): (f64, usize),
    (priority, warm_us): (u32, u32),
    dir: &Path,
) -> Result<Vec<ThreadCalls>, String> {
    let strace = which("strace").ok_or("strace is not installed (apt-get install strace)")?;
    let exe = std::env::current_exe().map_err(|e| format!("finding this program: {e}"))?;
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).map_err(|e| format!("creating {}: {e}", dir.display()))?;
    let out = Command::new(strace)
        .arg("-ff")
        .arg("-o")
        .arg(dir.join("tr"))
        .arg(exe)
        .args([
            "bench",
            "loop",
            "--syscalls-child",
            "--duration",
            "2",
            "--json",
        ])
        .args(["--rate", &rate.to_string(), "--agents", &agents.to_string()])
        .args(["--priority", &priority.to_string()])
        .args(["--warm-us", &warm_us.to_string()])
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .map_err(|e| format!("starting strace: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "the traced run failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    count(dir).map_err(|e| format!("reading the traces in {}: {e}", dir.display()))
}

fn which(program: &str) -> Option<std::path::PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(program))
        .find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_calls_between_the_first_and_last_loop_sleep_count() {
        let sleep =
            "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, {tv_sec=1, tv_nsec=0}, NULL) = 0";
        let mut trace = String::from("openat(AT_FDCWD, \"x\", O_RDONLY) = 3\n");
        for k in 0..21 {
            trace.push_str(sleep);
            trace.push('\n');
            if k % 4 == 0 {
                trace.push_str(
                    "clock_gettime(CLOCK_THREAD_CPUTIME_ID, {tv_sec=0, tv_nsec=5}) = 0\n",
                );
            }
        }
        trace.push_str("--- SIGUSR1 {si_signo=SIGUSR1} ---\nexit_group(0) = ?\n");
        let t = loop_calls(7, &trace).unwrap();
        assert_eq!(t.sleeps, 21);
        // 20 samples; reads after sleeps 0, 4, ..., 16 count (5), the one after the last does not.
        assert_eq!(t.per_sample["clock_gettime"], 5.0 / 20.0);
        assert_eq!(t.per_sample["clock_nanosleep"], 1.0);
        assert!(!t.per_sample.contains_key("openat") && !t.per_sample.contains_key("exit_group"));
        assert_eq!(t.others_per_sample, 0.25);
        // A thread that sleeps 10 times or fewer is no sample loop.
        assert!(loop_calls(8, &sleep.repeat(3)).is_none());
    }
}
