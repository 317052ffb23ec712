//! Another local user next to a run (issue 22, D4-D6, D14): the runs root is private and
//! checked, `clean --kill` signals only the caller's own recorded processes and says why
//! it left the others alone. The parts that need a second uid act as a throwaway uid
//! through `setpriv` when the suite runs as root, and are skipped, saying so, otherwise.

mod common;

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{locked_dir, runs_root, tmp_dir, wait_for_agent};

const PHALANX: &str = env!("CARGO_BIN_EXE_phalanx");

/// A 1 s run into `out/` of the working directory, SCHED_OTHER (a second user has no
/// real-time priority).
const SHORT_RUN: [&str; 8] = [
    "run",
    "--quiet",
    "--duration",
    "1",
    "--priority",
    "0",
    "--out",
    "out",
];

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn euid() -> u32 {
    // SAFETY: no preconditions.
    unsafe { libc::geteuid() }
}

/// A uid no account, process or runs root uses, held for one test (root only).
struct OtherUser {
    uid: u32,
    /// Keeps a second test from picking the same uid.
    claim: PathBuf,
}

impl OtherUser {
    /// A throwaway uid, or None after saying why `test` (or the part of it so named) is
    /// skipped.
    fn new(test: &str) -> Option<OtherUser> {
        if euid() != 0 {
            eprintln!(
                "{test} skipped: acting as a second local user needs root (run the suite as root; it then uses a throwaway uid)"
            );
            return None;
        }
        let first = 60_000 + std::process::id() % 5_000;
        (first..first + 1_000).find_map(|uid| {
            // SAFETY: getpwuid returns a pointer into static storage or null; only
            // compared with null.
            let has_account = !unsafe { libc::getpwuid(uid) }.is_null();
            let root = channels::domain::runs_root_of(uid);
            if has_account || std::fs::symlink_metadata(&root).is_ok() {
                return None;
            }
            let claim = PathBuf::from(format!("/tmp/phalanx-test-uid-{uid}.claim"));
            std::fs::File::create_new(&claim).ok()?;
            Some(OtherUser { uid, claim })
        })
    }

    /// `phalanx ARGS` as this uid, run to its end in `cwd`.
    fn run(&self, args: &[&str], cwd: &Path) -> Output {
        as_uid(self.uid, PHALANX)
            .args(args)
            .current_dir(cwd)
            .stdin(Stdio::null())
            .output()
            .expect("setpriv runs")
    }

    /// A fresh directory this uid owns.
    fn dir(&self, name: &str) -> PathBuf {
        let d = tmp_dir(name);
        std::os::unix::fs::chown(&d, Some(self.uid), Some(self.uid)).unwrap();
        d
    }

    fn root(&self) -> PathBuf {
        channels::domain::runs_root_of(self.uid)
    }
}

impl Drop for OtherUser {
    /// Removes whatever the uid made: its runs root and its shared memory.
    fn drop(&mut self) {
        let root = self.root();
        let _ = std::fs::remove_dir_all(&root).or_else(|_| std::fs::remove_file(&root));
        if let Ok(d) = std::fs::read_dir(channels::domain::SHM_DIR) {
            for e in d.flatten() {
                if e.metadata().is_ok_and(|m| m.uid() == self.uid) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let _ = std::fs::remove_file(&self.claim);
    }
}

/// `program` as `uid` and its gid, with no supplementary groups.
fn as_uid(uid: u32, program: &str) -> Command {
    let id = uid.to_string();
    let mut cmd = Command::new("setpriv");
    cmd.args([
        "--reuid",
        &id,
        "--regid",
        &id,
        "--clear-groups",
        "--",
        program,
    ]);
    cmd
}

/// `sleep 600` as `uid` (None: as this process).
fn sleeper(uid: Option<u32>) -> Child {
    let mut cmd = match uid {
        Some(u) => as_uid(u, "sleep"),
        None => Command::new("sleep"),
    };
    let child = cmd.arg("600").spawn().expect("sleep starts");
    // setpriv execs sleep in the same process: wait until it has.
    let started = Instant::now();
    while !std::fs::read_link(format!("/proc/{}/exe", child.id()))
        .is_ok_and(|exe| exe.ends_with("sleep"))
    {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "sleep never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

/// Start time (field 22 of /proc/<pid>/stat) of `pid`: what a forger copies.
fn start_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let rest = &stat[stat.rfind(')').unwrap() + 1..];
    rest.split_whitespace()
        .nth(22 - 3)
        .unwrap()
        .parse()
        .unwrap()
}

/// `dev:ino` of the file at `path`.
fn dev_ino(path: &str) -> String {
    let m = std::fs::metadata(path).unwrap();
    format!("{}:{}", m.dev(), m.ino())
}

fn still_runs(child: &mut Child) -> bool {
    child.try_wait().unwrap().is_none()
}

#[test]
fn a_forged_process_list_gets_no_process_killed() {
    let other = OtherUser::new(
        "a_forged_process_list_gets_no_process_killed, its case of another user's process,",
    );
    let mut mine = sleeper(None);
    let mut theirs = other.as_ref().map(|u| sleeper(Some(u.uid)));
    let me = euid();
    let (pid, ticks) = (mine.id(), start_ticks(mine.id()));
    // Every line copies a live pid and its start time, as D5's forged file did.
    let mut lines = vec![
        // An older phalanx's line: nothing says whose it is.
        format!("launcher {pid} {ticks}\n"),
        // The caller's uid, but not the executable it runs.
        format!("agent-0.0 {pid} {ticks} {me} {}\n", dev_ino(PHALANX)),
    ];
    if let Some(t) = &theirs {
        let (pid, ticks) = (t.id(), start_ticks(t.id()));
        let exe = dev_ino(&format!("/proc/{pid}/exe"));
        let uid = other.as_ref().unwrap().uid;
        // Another user's process, said to be the caller's; and said to be theirs.
        lines.push(format!("agent-1.0 {pid} {ticks} {me} {exe}\n"));
        lines.push(format!("agent-2.0 {pid} {ticks} {uid} {exe}\n"));
    }
    let run_id = format!("f{}_forged", std::process::id());
    let run_dir = runs_root().join(&run_id);
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(&run_dir)
        .unwrap();
    std::fs::write(run_dir.join("processes"), lines.concat()).unwrap();

    let out = Command::new(PHALANX)
        .args(["clean", "--kill", &run_id])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let said = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{said}{}", text(&out.stderr));
    assert!(
        said.contains(&format!("launcher (pid {pid}) not signalled"))
            && said.contains("older phalanx"),
        "{said}"
    );
    assert!(
        said.contains("agent-0.0") && said.contains("executable"),
        "{said}"
    );
    assert!(
        !said.contains("SIGTERM to") && !said.contains("SIGKILL to"),
        "{said}"
    );
    assert!(
        text(&out.stderr).contains("not stopped"),
        "{}",
        text(&out.stderr)
    );
    assert!(
        still_runs(&mut mine),
        "clean --kill killed a process it did not start"
    );
    if let (Some(t), Some(u)) = (&mut theirs, &other) {
        assert!(
            said.contains(&format!("runs as uid {}", u.uid)),
            "a forged uid was not caught: {said}"
        );
        assert!(
            said.contains("EPERM") && said.contains(&format!("uid {}'s", u.uid)),
            "{said}"
        );
        assert!(still_runs(t), "clean --kill killed another user's process");
    }

    for c in std::iter::once(&mut mine).chain(theirs.as_mut()) {
        c.kill().unwrap();
        c.wait().unwrap();
    }
    std::fs::remove_dir_all(&run_dir).unwrap();
}

#[test]
fn a_runs_root_another_user_made_or_opened_is_refused_and_nothing_is_written_into_it() {
    let Some(user) = OtherUser::new(
        "a_runs_root_another_user_made_or_opened_is_refused_and_nothing_is_written_into_it",
    ) else {
        return;
    };
    let work = user.dir("unsafe-root");
    let root = user.root();
    let elsewhere = user.dir("unsafe-root-target");
    // What another user could have left in /tmp before this user's first run.
    let made_by_root = |mode| {
        std::fs::create_dir(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(mode)).unwrap();
    };
    let made_by_them_open = || {
        made_by_root(0o777);
        std::os::unix::fs::chown(&root, Some(user.uid), Some(user.uid)).unwrap();
    };
    let a_link = || std::os::unix::fs::symlink(&elsewhere, &root).unwrap();
    let cases: [(&str, &dyn Fn()); 4] = [
        ("belongs to uid 0", &|| made_by_root(0o777)),
        ("belongs to uid 0", &|| made_by_root(0o700)),
        ("its mode is 0777", &made_by_them_open),
        ("symbolic link", &a_link),
    ];
    for (why, make) in cases {
        make();
        let out_dir = work.join("out");
        for args in [&SHORT_RUN[..], &["clean"][..]] {
            let out = user.run(args, &work);
            let err = text(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{args:?} ({why}): {err}");
            assert!(
                err.contains(&root.display().to_string()) && err.contains(why),
                "{args:?}: {err}"
            );
            assert!(err.contains("rm -rf"), "the message gives no fix: {err}");
        }
        let inside = std::fs::read_dir(&root).unwrap().count();
        assert_eq!(
            inside,
            0,
            "{why}: something was written into {}",
            root.display()
        );
        assert!(!out_dir.exists(), "{why}: the refused run wrote its output");
        let _ = std::fs::remove_dir(&root).or_else(|_| std::fs::remove_file(&root));
    }
    assert_eq!(std::fs::read_dir(&elsewhere).unwrap().count(), 0);
    std::fs::remove_dir_all(&work).unwrap();
    std::fs::remove_dir_all(&elsewhere).unwrap();
}

#[test]
fn another_user_cannot_stop_a_run_and_can_still_use_phalanx() {
    let Some(user) = OtherUser::new("another_user_cannot_stop_a_run_and_can_still_use_phalanx")
    else {
        return;
    };
    let dir = locked_dir("root-run");
    let mut run = Command::new(PHALANX)
        .args(["run", "--quiet", "--duration", "60", "--out"])
        .arg(&*dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_agent(&dir, 1, 20);
    let prefix = format!("r{}_", run.id());
    let run_id = std::fs::read_dir(runs_root())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .find(|r| r.starts_with(&prefix))
        .expect("the run's directory in the runs root");
    let work = user.dir("second-user");

    // Naming the run: refused, EPERM, and the run goes on.
    let out = user.run(&["clean", "--kill", &run_id], &work);
    let said = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{said}{}", text(&out.stderr));
    assert!(
        said.contains("EPERM") && said.contains("uid 0's run"),
        "{said}"
    );
    // Without a run: only their own runs, of which there are none.
    let out = user.run(&["clean", "--kill"], &work);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains(&user.root().display().to_string()),
        "{}",
        text(&out.stdout)
    );
    assert!(still_runs(&mut run), "another user's clean stopped the run");

    // And a run of theirs works next to it (root has used Phalanx: D6).
    let out = user.run(&SHORT_RUN, &work);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(common::summary(&work.join("out"))["complete"], true);

    let out = Command::new(PHALANX)
        .args(["clean", "--kill", &run_id])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stdout));
    assert_eq!(run.wait().unwrap().code(), Some(130));
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&work).unwrap();
}
