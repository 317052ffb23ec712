//! Standard output and error that never panic.
//!
//! `println!` panics when stdout is closed (`phalanx simulate | true`: Rust ignores
//! SIGPIPE, so the write fails with EPIPE) or full (`> /dev/full`), and `eprintln!` the
//! same on stderr (a closed terminal). Every message of the binary goes through [`outln!`]
//! and [`errln!`] instead. The first failure of stdout is remembered and later output to it
//! is dropped, so a command still finishes its work (a run still writes its files), and
//! [`exit_code`] turns the failure into the status shells expect: 141 (128 + SIGPIPE) for
//! a closed pipe, 1 for any other write error, each with one line on stderr. A failed
//! write to stderr is ignored: there is nowhere left to say it.

use std::fmt;
use std::io::{self, Write};
use std::sync::OnceLock;

/// Exit status of a process killed by SIGPIPE, which shells expect after a closed pipe.
pub const BROKEN_PIPE_EXIT: i32 = 128 + libc::SIGPIPE;

/// How stdout first failed, once it has.
static STDOUT_FAILED: OnceLock<(io::ErrorKind, String)> = OnceLock::new();

/// Writes to stdout, unless it already failed; remembers the first failure.
pub fn write_out(args: fmt::Arguments<'_>) {
    if STDOUT_FAILED.get().is_some() {
        return;
    }
    let mut out = io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|()| out.flush()) {
        remember(&e);
    }
}

/// Writes to stderr; a failure is dropped.
pub fn write_err(args: fmt::Arguments<'_>) {
    let _ = io::stderr().lock().write_fmt(args);
}

fn remember(e: &io::Error) {
    let _ = STDOUT_FAILED.set((e.kind(), e.to_string()));
}

/// The exit status after a command that ended with `code`: a failed stdout turns success
/// into 141 (closed pipe) or 1 (anything else, e.g. a full disk), and says so on stderr.
/// A command's own failure keeps its code, which says more.
pub fn exit_code(code: i32) -> i32 {
    if STDOUT_FAILED.get().is_none()
        && let Err(e) = io::stdout().lock().flush()
    {
        remember(&e);
    }
    let Some((kind, message)) = STDOUT_FAILED.get() else {
        return code;
    };
    if *kind == io::ErrorKind::BrokenPipe {
        write_err(format_args!(
            "phalanx: standard output was closed (broken pipe): nothing more was printed, but the command ran to its end\n"
        ));
    } else {
        write_err(format_args!(
            "error: cannot write to standard output: {message}\n"
        ));
    }
    match (code, kind) {
        (0, io::ErrorKind::BrokenPipe) => BROKEN_PIPE_EXIT,
        (0, _) => 1,
        _ => code,
    }
}

/// `println!` to stdout without the panic.
macro_rules! outln {
    () => {
        $crate::stdio::write_out(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdio::write_out(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` to stdout without the panic.
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::stdio::write_out(format_args!($($arg)*))
    };
}

/// `eprintln!` without the panic.
macro_rules! errln {
    () => {
        $crate::stdio::write_err(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::stdio::write_err(format_args!("{}\n", format_args!($($arg)*)))
    };
}
