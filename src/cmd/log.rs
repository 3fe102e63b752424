//! Where log lines go. decswarm's own warnings and errors reach the terminal as always;
//! zenoh's own lines (its transports closing, queries for keys nobody serves, closes that
//! time out), and those of the bridge's DDS, go to the run's logs, and reach the terminal
//! only when asked for: `-v` (info, with zenoh's and DDS's warnings), `-vv` (debug), or a
//! filter in `RUST_LOG` or `DECSWARM_LOG` (tracing's EnvFilter syntax), which then sets
//! both.
//!
//! The run's logs are `RUN_DIR/logs/`: `decswarm run` writes its own lines there as
//! `orchestrator.log` (from the moment its output directory exists), and each child's
//! stderr is its `logs/<agent>.log`, so a child keeps zenoh's errors on its stderr.

use std::io::Write;
use std::sync::{Mutex, OnceLock};

use tracing_subscriber::fmt::MakeWriter;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

/// Set by `decswarm run` in its children's environment: their stderr is a log file.
pub const STDERR_IS_LOG: &str = "DECSWARM_STDERR_IS_LOG";

/// What a log file holds: decswarm's warnings, and the errors of zenoh and of the bridge's
/// DDS (RustDDS, ros2-client).
const FILE: &str = "warn,zenoh=error,rustdds=error,ros2_client=error";
/// What a terminal shows by default: decswarm's warnings, and nothing of zenoh's or DDS's.
const TERMINAL: &str = "warn,zenoh=off,rustdds=off,ros2_client=off";

/// The process's log file, once it has one.
static FILE_LOG: OnceLock<Mutex<std::fs::File>> = OnceLock::new();

/// Sends the file layer's lines to `path` (created, or appended to) from now on. The first
/// call wins.
pub fn to_file(path: &std::path::Path) -> std::io::Result<()> {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    let _ = FILE_LOG.set(Mutex::new(f));
    Ok(())
}

/// The file layer's writer: the log file once set, nowhere before.
struct FileLog;

impl Write for FileLog {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match FILE_LOG.get() {
            Some(f) => f.lock().unwrap_or_else(|e| e.into_inner()).write(buf),
            None => Ok(buf.len()),
        }
    }
    fn flush(&mut self) -> std::io::Result<()> {
        match FILE_LOG.get() {
            Some(f) => f.lock().unwrap_or_else(|e| e.into_inner()).flush(),
            None => Ok(()),
        }
    }
}

impl<'a> MakeWriter<'a> for FileLog {
    type Writer = FileLog;
    fn make_writer(&'a self) -> FileLog {
        FileLog
    }
}

/// The filters of the terminal (stderr) and of the log file, for `-v` counted `verbose`,
/// a user's filter `user`, and whether stderr is itself a log file.
fn filters(verbose: u8, user: Option<&str>, stderr_is_log: bool) -> (String, String) {
    if let Some(u) = user {
        return (u.to_string(), u.to_string());
    }
    let terminal = match verbose {
        0 if stderr_is_log => FILE,
        0 => TERMINAL,
        1 => "info,zenoh=warn,rustdds=warn,ros2_client=warn",
        _ => "debug",
    };
    (terminal.to_string(), FILE.to_string())
}

/// Installs the two layers. Call once, first thing.
pub fn init(verbose: u8) {
    let user = std::env::var("RUST_LOG").ok().or_else(|| std::env::var("DECSWARM_LOG").ok());
    let (terminal, file) = filters(verbose, user.as_deref(), std::env::var_os(STDERR_IS_LOG).is_some());
    let parse = |f: &str| EnvFilter::try_new(f).unwrap_or_else(|_| EnvFilter::new(TERMINAL));
    tracing_subscriber::registry()
        .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_filter(parse(&terminal)))
        .with(tracing_subscriber::fmt::layer().with_ansi(false).with_writer(FileLog).with_filter(parse(&file)))
        .init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_reaches_the_terminal_only_when_asked() {
        assert_eq!(filters(0, None, false), (TERMINAL.into(), FILE.into()));
        assert_eq!(filters(0, None, true).0, FILE, "a child's stderr is its log");
        assert_eq!(filters(1, None, false).0, "info,zenoh=warn,rustdds=warn,ros2_client=warn");
        assert_eq!(filters(2, None, false).0, "debug");
        assert_eq!(filters(0, Some("zenoh=trace"), false), ("zenoh=trace".into(), "zenoh=trace".into()));
        // `zenoh=off` covers every zenoh crate: a directive's target is a prefix.
        let f = EnvFilter::new(TERMINAL);
        assert!(f.to_string().contains("zenoh=off"));
    }
}
