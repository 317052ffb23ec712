//! One run's iceoryx2 domain: a run-unique prefix and root directory, so that parallel runs
//! and tests never see each other, and the clean-up of everything a run left behind.
//!
//! iceoryx2 puts shared memory in `/dev/shm/<prefix>*` (its location is fixed by
//! `shm_open`) and service, node and event-socket files under the root directory. A run
//! with id `r` uses prefix `phx_r_` and root `<runs root>/r/`, where the runs root is the
//! calling user's private `/tmp/phx-<euid>/` ([`runs_root`]); [`Domain::remove_all`]
//! deletes both once every process of the run has stopped.
//!
//! Files are readable by their owner only: iceoryx2 already creates its segments 0600
//! (we do not enable its `dev_permissions` feature), except a 16-byte node counter that it
//! makes world-writable; [`Domain::node`] narrows that one too. The runs root is created
//! 0700 and its owner and mode are checked every time it is used, and each run's root
//! directory is created 0700 before iceoryx2 fills it: another local user can neither
//! read a run's files nor swap its directory for their own.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::error::ChannelError;

/// Longest run id; keeps event-socket paths below the 108-byte Unix socket limit.
pub const RUN_ID_MAX_LEN: usize = 24;

/// The [`ChannelError::Io`] of `what` on `path`, for `map_err`.
fn io_error<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> ChannelError + 'a {
    move |source| ChannelError::Io {
        what,
        path: path.display().to_string(),
        source,
    }
}

/// Where user `uid`'s run root directories live, `/tmp/phx-<uid>/<run id>/` (the path
/// only; [`runs_root`] is the checked one of the calling user). One path per uid, not
/// `$XDG_RUNTIME_DIR`: every process of a user (agents, the bridge, a `phalanx clean` from
/// another session or through `sudo`) finds the same runs, whatever its environment.
pub fn runs_root_of(uid: u32) -> PathBuf {
    PathBuf::from(format!("/tmp/phx-{uid}"))
}

/// The calling user's runs root, `/tmp/phx-<euid>/`: created 0700 if missing, and refused
/// unless it is a directory (not a symbolic link) owned by the caller and closed to group
/// and others, in a parent that others cannot rename it out of. Checked on every call, so
/// a root that another user made or opened up is never written into.
pub fn runs_root() -> Result<PathBuf, ChannelError> {
    // SAFETY: geteuid has no preconditions and cannot fail.
    let euid = unsafe { libc::geteuid() };
    let root = runs_root_of(euid);
    private_dir(&root, euid)?;
    Ok(root)
}

/// Creates `dir` 0700 if it is missing, then checks that only `euid` can use it.
fn private_dir(dir: &Path, euid: u32) -> Result<(), ChannelError> {
    let unsafe_root = |why: String| ChannelError::UnsafeRunsRoot {
        path: dir.display().to_string(),
        why,
    };
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(source) => {
            return Err(io_error("cannot create the runs root", &dir)(source));
        }
    }
    // lstat: a symbolic link is judged itself, never the directory it points to.
    let meta =
        std::fs::symlink_metadata(dir).map_err(io_error("cannot inspect the runs root", &dir))?;
    let mode = meta.mode() & 0o7777;
    if meta.file_type().is_symlink() {
        return Err(unsafe_root("it is a symbolic link".into()));
    }
    if !meta.is_dir() {
        return Err(unsafe_root("it is not a directory".into()));
    }
    if meta.uid() != euid {
        return Err(unsafe_root(format!(
            "it belongs to uid {}, not to you (uid {euid})",
            meta.uid()
        )));
    }
    if mode & 0o077 != 0 {
        return Err(unsafe_root(format!(
            "its mode is {mode:04o}: group or others could change the runs in it"
        )));
    }
    let parent = dir.parent().unwrap_or(Path::new("/"));
    if let Ok(p) = std::fs::metadata(parent)
        && p.mode() & 0o002 != 0
        && p.mode() & 0o1000 == 0
    {
        return Err(unsafe_root(format!(
            "its parent {} is writable by everyone without the sticky bit, so anyone could rename it",
            parent.display()
        )));
    }
    Ok(())
}

/// Where iceoryx2 puts shared memory on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The iceoryx2 prefix of run `run_id`.
pub fn prefix_for(run_id: &str) -> String {
    format!("phx_{run_id}_")
}

fn check_run_id(run_id: &str) -> Result<(), ChannelError> {
    let bad = |why| {
        Err(ChannelError::BadRunId {
            run_id: run_id.to_string(),
            why,
        })
    };
    if run_id.is_empty() {
        return bad("it is empty");
    }
    if run_id.len() > RUN_ID_MAX_LEN {
        return bad("it is too long");
    }
    if !run_id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_')
    {
        return bad("it has a character other than A-Z, a-z, 0-9 and _");
    }
    Ok(())
}

/// The iceoryx2 configuration and file locations of one run.
#[derive(Debug, Clone)]
pub struct Domain {
    run_id: String,
    prefix: String,
    root: PathBuf,
    config: Config,
}

impl Domain {
    /// The domain of run `run_id`, rooted at `<runs root>/<run_id>/` ([`runs_root`]).
    pub fn new(run_id: &str) -> Result<Domain, ChannelError> {
        check_run_id(run_id)?;
        Domain::with_root(run_id, runs_root()?.join(run_id))
    }

    /// The domain of run `run_id` with its iceoryx2 root directory at `root`.
    pub fn with_root(run_id: &str, root: impl Into<PathBuf>) -> Result<Domain, ChannelError> {
        check_run_id(run_id)?;
        let root: PathBuf = root.into();
        let prefix = prefix_for(run_id);
        let mut config = Config::default();
        config.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| ChannelError::iceoryx("use the prefix", &prefix, e))?;
        let mut root_text = root.to_string_lossy().into_owned();
        if !root_text.ends_with('/') {
            root_text.push('/');
        }
        let root_path = iceoryx2::prelude::Path::new(root_text.as_bytes())
            .map_err(|e| ChannelError::iceoryx("use the root directory", &root_text, e))?;
        config.global.set_root_path(&root_path);
        Ok(Domain {
            run_id: run_id.to_string(),
            prefix,
            root,
            config,
        })
    }

    /// A domain with a fresh run id `<tag><pid>_<counter>`, for tests and benchmarks.
    pub fn unique(tag: &str) -> Result<Domain, ChannelError> {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = crate::clock::monotonic_ns() as u64 % 1_000_000;
        Domain::new(&format!("{tag}{}_{n}_{nanos}", std::process::id()))
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The iceoryx2 `global.prefix` of every file of this run.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The iceoryx2 `global.root-path` of this run.
    pub fn root_dir(&self) -> &Path {
        &self.root
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Creates a node of this run. Creating a node also removes the resources of dead
    /// nodes of the run (iceoryx2's `cleanup-dead-nodes-on-creation`), which is what lets a
    /// restarted publisher take its old place. Signal handling stays with the caller.
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, ChannelError> {
        self.create_root_dir()?;
        let node_name =
            NodeName::new(name).map_err(|e| ChannelError::iceoryx("use the node name", name, e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| {
                let hint = match e {
                    // The id comes from the run's node counter in /dev/shm, which a process
                    // may be creating, or may have died creating; a signal ends the wait.
                    iceoryx2::node::NodeCreationFailure::UnableToGenerateUniqueNodeId => {
                        " (the run's node counter in /dev/shm could not be opened: a signal interrupted the wait for it, or the process creating it died)"
                    }
                    _ => " (is /dev/shm mounted and writable?)",
                };
                ChannelError::iceoryx("create the node", name, e).with_hint(hint)
            })?;
        self.restrict_permissions()?;
        Ok(node)
    }

    /// Creates this run's root directory 0700 if it is missing (its mode is set as it is
    /// made: a directory made first and narrowed later is open to others in between).
    pub fn create_root_dir(&self) -> Result<(), ChannelError> {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&self.root)
            .map_err(io_error(
                "cannot create the run's iceoryx2 root directory",
                &self.root,
            ))
    }

    /// Narrows every shared-memory file of this run that we own to owner-only access.
    fn restrict_permissions(&self) -> Result<(), ChannelError> {
        for path in self.shm_files() {
            let Ok(meta) = std::fs::metadata(&path) else {
                continue; // removed meanwhile
            };
            let mode = meta.permissions().mode();
            if mode & 0o077 != 0 {
                // Another process of the run may have narrowed or removed it meanwhile.
                let _ =
                    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & 0o700));
            }
        }
        Ok(())
    }

    /// Removes the resources of every dead node of this run (crashed agents); returns how
    /// many nodes were cleaned. Safe while other processes of the run are alive.
    pub fn cleanup_dead_nodes(&self) -> Result<usize, ChannelError> {
        if !self.root.exists() {
            return Ok(0);
        }
        let mut dead = Vec::new();
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                dead.push(view);
            }
            CallbackProgression::Continue
        })
        .map_err(|e| ChannelError::iceoryx("list the nodes of", &self.prefix, e))?;
        let mut cleaned = 0;
        for view in dead {
            let name = format!("{:?}", view.id());
            view.blocking_remove_stale_resources(Duration::from_secs(1))
                .map_err(|e| ChannelError::iceoryx("clean the dead node", name, e))?;
            cleaned += 1;
        }
        Ok(cleaned)
    }

    /// Nodes of this run whose process is still alive (0: the run may be removed).
    pub fn live_nodes(&self) -> Result<usize, ChannelError> {
        if !self.root.exists() {
            return Ok(0);
        }
        let mut alive = 0;
        Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(_) = state {
                alive += 1;
            }
            CallbackProgression::Continue
        })
        .map_err(|e| ChannelError::iceoryx("list the nodes of", &self.prefix, e))?;
        Ok(alive)
    }

    /// Shared-memory files of this run.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        shm_files_with_prefix(&self.prefix)
    }

    /// Everything this run left behind: its shared-memory files and its root directory.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut out = self.shm_files();
        if self.root.exists() {
            out.push(self.root.clone());
        }
        out
    }

    /// Removes every file of this run (shared memory and root directory). Call it only
    /// when no process of the run is alive: deleting part of a live service corrupts it.
    /// Returns how many shared-memory files were removed.
    pub fn remove_all(&self) -> Result<usize, ChannelError> {
        remove_run_files(&self.prefix, &self.root)
    }
}

/// Run ids that have a root directory in the caller's [`runs_root`] (for `phalanx clean`:
/// remove those whose [`Domain::live_nodes`] is 0).
pub fn run_ids() -> Result<Vec<String>, ChannelError> {
    let root = runs_root()?;
    let dir = std::fs::read_dir(&root).map_err(io_error("cannot list the runs in", &root))?;
    let mut ids: Vec<String> = dir
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|id| check_run_id(id).is_ok())
        .collect();
    ids.sort();
    Ok(ids)
}

/// Files in `/dev/shm` whose name starts with `prefix`.
pub fn shm_files_with_prefix(prefix: &str) -> Vec<PathBuf> {
    let Ok(dir) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    dir.filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Removes `/dev/shm/<prefix>*` and the directory `root` (for `phalanx clean` and test
/// teardown, once the run's processes have stopped). Returns the number of shared-memory
/// files removed. A prefix must be non-empty, so this never sweeps all of `/dev/shm`.
pub fn remove_run_files(prefix: &str, root: &Path) -> Result<usize, ChannelError> {
    if prefix.is_empty() {
        return Err(ChannelError::BadRunId {
            run_id: String::new(),
            why: "an empty prefix would match every file in /dev/shm",
        });
    }
    let mut removed = 0;
    for path in shm_files_with_prefix(prefix) {
        match std::fs::remove_file(&path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(io_error("cannot remove shared memory", &path)(source));
            }
        }
    }
    match std::fs::remove_dir_all(root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => {
            return Err(io_error(
                "cannot remove the run's iceoryx2 root directory",
                &root,
            )(source));
        }
    }
    Ok(removed)
}

/// Guard for tests and benchmarks: removes the domain's files when dropped.
#[derive(Debug)]
pub struct DomainGuard(pub Domain);

impl std::ops::Deref for DomainGuard {
    type Target = Domain;
    fn deref(&self) -> &Domain {
        &self.0
    }
}

impl Drop for DomainGuard {
    fn drop(&mut self) {
        let _ = self.0.remove_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_checked_and_name_the_allowed_characters() {
        let e = Domain::new("a/b").unwrap_err().to_string();
        assert!(e.contains("\"a/b\"") && e.contains("A-Z"), "{e}");
        assert!(Domain::new("").is_err());
        assert!(Domain::new(&"x".repeat(RUN_ID_MAX_LEN + 1)).is_err());
        let d = Domain::new("run_7").unwrap();
        assert_eq!(d.prefix(), "phx_run_7_");
        assert_eq!(d.root_dir(), runs_root().unwrap().join("run_7"));
    }

    /// A fresh path for one test (removed first).
    fn scratch(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("phx-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        let _ = std::fs::remove_file(&p);
        p
    }

    fn euid() -> u32 {
        // SAFETY: no preconditions.
        unsafe { libc::geteuid() }
    }

    #[test]
    fn the_runs_root_is_private_and_checked_every_time() {
        let root = runs_root().unwrap();
        assert_eq!(root, runs_root_of(euid()));
        let meta = std::fs::symlink_metadata(&root).unwrap();
        assert_eq!((meta.uid(), meta.mode() & 0o777), (euid(), 0o700));

        // Made 0700 whatever the umask lets through (umask only takes bits away).
        let fresh = scratch("fresh");
        private_dir(&fresh, euid()).unwrap();
        assert_eq!(std::fs::metadata(&fresh).unwrap().mode() & 0o777, 0o700);

        // Opened up after it was made: refused, naming the path, the mode and the fix.
        std::fs::set_permissions(&fresh, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = private_dir(&fresh, euid()).unwrap_err().to_string();
        assert!(
            e.contains(&fresh.display().to_string()) && e.contains("0777"),
            "{e}"
        );
        assert!(e.contains("remove it"), "{e}");
        // Nobody's but ours: a root owned by another uid is refused.
        std::fs::set_permissions(&fresh, std::fs::Permissions::from_mode(0o700)).unwrap();
        let e = private_dir(&fresh, euid() + 1).unwrap_err().to_string();
        assert!(e.contains(&format!("belongs to uid {}", euid())), "{e}");
        std::fs::remove_dir(&fresh).unwrap();

        // A symbolic link to a private directory of ours is refused too.
        let link = scratch("link");
        let target = scratch("target");
        private_dir(&target, euid()).unwrap();
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let e = private_dir(&link, euid()).unwrap_err().to_string();
        assert!(e.contains("symbolic link"), "{e}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir(&target).unwrap();
    }

    #[test]
    fn a_run_root_is_made_0700() {
        let d = Domain::unique("m").unwrap();
        d.create_root_dir().unwrap();
        let mode = std::fs::metadata(d.root_dir()).unwrap().mode() & 0o777;
        assert_eq!(mode, 0o700);
        d.remove_all().unwrap();
    }

    #[test]
    fn removing_refuses_an_empty_prefix() {
        assert!(remove_run_files("", Path::new("/nonexistent/phx")).is_err());
    }
}
