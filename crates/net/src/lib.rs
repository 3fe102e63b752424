//! Zenoh session setup shared by every role, the child-side orphan guard, and the
//! per-link receive filter.
//!
//! Multicast scouting is always off: every endpoint is explicit.

use std::path::PathBuf;

pub use zenoh;

pub mod access;
mod errors;
mod filter;
pub mod guard;
mod join;
mod liveness;
pub use decswarm_proto::tick_near;
pub use errors::Errors;
pub use filter::{Delayed, LinkFilter};
pub use join::{join, open_client, outlet, put, send, send_now, Outlet};
pub use liveness::{Liveness, TOKENS as LIVELINESS_TOKENS};

/// Connection flags flattened into every role (zenoh's own `CommonArgs` habit).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ConnectArgs {
    /// Endpoint to connect to, e.g. tcp/127.0.0.1:40123 (repeatable).
    #[arg(short = 'e', long = "connect")]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7450 (repeatable).
    #[arg(short = 'l', long = "listen")]
    pub listen: Vec<String>,
    /// A zenoh JSON5 configuration file (lease, TLS, credentials such as a run's
    /// `access/<agent>.json5`). Repeat it to layer files: a later file's values win, key by key.
    #[arg(long = "zenoh-config")]
    pub zenoh_config: Vec<PathBuf>,
}

/// The flags every spawned role shares: which run, how to reach it, and who its parent is.
#[derive(clap::Args, Clone, Debug)]
pub struct RoleArgs {
    /// The run id `decswarm run` printed.
    #[arg(long = "run")]
    pub run: String,
    #[command(flatten)]
    pub net: ConnectArgs,
    /// Exit when this process (the orchestrator) is gone.
    #[arg(long, hide = true)]
    pub parent_pid: Option<u32>,
    /// How long to keep trying to reach the run (its router and its config), in seconds.
    #[arg(long, default_value_t = 30.0)]
    pub join_timeout: f64,
}

impl RoleArgs {
    /// Installs the orphan guard, then joins the run.
    pub async fn join(&self) -> Result<(zenoh::Session, decswarm_proto::Keys, decswarm_proto::ConfigReply), NetError> {
        if let Some(p) = self.parent_pid {
            spawn_orphan_guard(p);
        }
        let timeout = seconds("--join-timeout", self.join_timeout)?;
        join(&self.net, &self.run, timeout).await
    }
}

#[derive(Debug, thiserror::Error)]
pub enum NetError {
    #[error("zenoh configuration: {0}")]
    Config(String),
    #[error("cannot open a zenoh session: {0}")]
    Open(String),
    /// The run answered, with a configuration that does not fit its own scenario.
    #[error("{0}")]
    Refused(String),
    /// A command-line value out of range.
    #[error("{0}")]
    Flag(String),
}

/// Builds a zenoh config: the files if given (routers, TLS, user/password), each layered
/// on the one before, then the role's mode, the endpoints of the flags, and multicast and
/// gossip scouting off whatever the files say. A client never listens: it reaches everyone
/// through its router.
pub fn config(args: &ConnectArgs, mode: &str) -> Result<zenoh::Config, NetError> {
    let mut c = zenoh::Config::default();
    for (n, p) in args.zenoh_config.iter().enumerate() {
        let bad = |e: String| NetError::Config(format!("{}: {}", p.display(), zenoh_says(&e)));
        if n == 0 {
            c = zenoh::Config::from_file(p).map_err(|e| bad(e.to_string()))?;
            continue;
        }
        let text = std::fs::read_to_string(p).map_err(|e| bad(format!("cannot read: {e}")))?;
        let v: serde_json::Value = json5::from_str(&text).map_err(|e| bad(e.to_string()))?;
        layer_fragment(&mut c, &v).map_err(bad)?;
    }
    let set = |c: &mut zenoh::Config, k: &str, v: String| {
        c.insert_json5(k, &v).map_err(|e| NetError::Config(format!("{k}: {e}")))
    };
    set(&mut c, "mode", format!("\"{mode}\""))?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    set(&mut c, "scouting/gossip/enabled", "false".into())?;
    // A router's open sleeps `scouting/delay` (500 ms by default) for scouted sessions
    // to come; with scouting off none can, and that sleep was 90 % of a run's start-up.
    set(&mut c, "scouting/delay", "0".into())?;
    if !args.connect.is_empty() {
        set(&mut c, "connect/endpoints", json_list(&args.connect))?;
    }
    if mode == "client" {
        set(&mut c, "listen/endpoints", "[]".into())?;
    } else if !args.listen.is_empty() {
        set(&mut c, "listen/endpoints", json_list(&args.listen))?;
    }
    Ok(c)
}

/// Sets every leaf of a JSON object (a zenoh configuration fragment) in `c`, by its path:
/// `{transport: {auth: {usrpwd: {user: "a"}}}}` sets `transport/auth/usrpwd/user`. Arrays
/// are leaves, so a later list replaces an earlier one whole.
pub fn layer(c: &mut zenoh::Config, v: &serde_json::Value) -> Result<(), NetError> {
    layer_fragment(c, v).map_err(NetError::Config)
}

/// [`layer`], its error the bare reason, for callers that name the file it came from.
pub(crate) fn layer_fragment(c: &mut zenoh::Config, v: &serde_json::Value) -> Result<(), String> {
    fn walk(c: &mut zenoh::Config, path: &str, v: &serde_json::Value) -> Result<(), String> {
        match v {
            serde_json::Value::Object(m) if !m.is_empty() => {
                for (k, v) in m {
                    let p = if path.is_empty() { k.clone() } else { format!("{path}/{k}") };
                    walk(c, &p, v)?;
                }
                Ok(())
            }
            _ if path.is_empty() => Err("expected an object".into()),
            _ => c.insert_json5(path, &v.to_string()).map_err(|e| format!("{path}: {e}")),
        }
    }
    walk(c, "", v)
}

/// The endpoint a process on the same host uses to reach a listener: a wildcard address
/// (`0.0.0.0`, `[::]`) becomes loopback.
pub fn local_endpoint(listen: &str) -> String {
    listen.replacen("/0.0.0.0:", "/127.0.0.1:", 1).replacen("/[::]:", "/[::1]:", 1)
}

fn json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("\"{}\"", s.replace('"', ""))).collect();
    format!("[{}]", items.join(","))
}

pub async fn open(config: zenoh::Config) -> Result<zenoh::Session, NetError> {
    zenoh::open(config).await.map_err(|e| NetError::Open(zenoh_says(&e.to_string())))
}

/// A zenoh error's text without the place in zenoh's source it was raised at (`… at
/// /root/.cargo/registry/…/orchestrator.rs:447.`), which tells a user nothing.
pub fn zenoh_says(e: &str) -> String {
    let mut out = e.to_string();
    while let Some(i) = out.find(" at /") {
        let tail = &out[i + 4..];
        let end = tail.find(char::is_whitespace).unwrap_or(tail.len());
        let place = tail[..end].trim_end_matches('.');
        let located = place.rsplit_once(':').is_some_and(|(f, line)| {
            f.ends_with(".rs") && !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
        });
        if !located {
            break;
        }
        out.replace_range(i..i + 4 + end, "");
    }
    out.trim_end().trim_end_matches('.').trim_end().to_string()
}

/// Locks state shared with zenoh's receive callbacks. A callback that panicked leaves the
/// lock poisoned; the state is plain data and stays usable, so the poison is ignored.
pub fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A command-line duration in seconds, checked: from 0 to a day. `Duration::from_secs_f64`
/// panics on a negative, infinite or NaN value, and a flag must get an error instead.
pub fn seconds(flag: &str, v: f64) -> Result<std::time::Duration, NetError> {
    if (0.0..=86_400.0).contains(&v) {
        Ok(std::time::Duration::from_secs_f64(v))
    } else {
        Err(NetError::Flag(format!("{flag} is {v}; expected seconds from 0 to 86400")))
    }
}

/// The calling thread's CPU time so far, µs (`CLOCK_THREAD_CPUTIME_ID`): the difference
/// over a solve is its T_c in CPU time, which other processes on the same cores do not
/// inflate as they do wall time.
pub fn thread_cpu_us() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec into the pointer it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 * 1e6 + ts.tv_nsec as f64 / 1e3
}

/// A free TCP port on 127.0.0.1, found by binding port 0. The port is released again,
/// so a caller retries on the rare race with another process.
pub fn free_loopback_port() -> std::io::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// The child-side orphan guard: a thread that exits the process when its parent is gone
/// (the parent pid changes when the orchestrator dies, even by SIGKILL).
/// `PR_SET_PDEATHSIG` alone would fire when the parent *thread* exits, so it is not used.
///
/// The thread sleeps in `poll` on a pidfd of the parent, which becomes readable when the
/// parent ends: no periodic wake. A swarm of 300 processes polling `getppid` every 100 ms
/// woke 3,000 threads a second on two cores. Where pidfds are missing (Linux before 5.3)
/// it falls back to that polling.
pub fn spawn_orphan_guard(parent: u32) {
    std::thread::spawn(move || {
        // SAFETY: getppid has no preconditions.
        let ppid = || unsafe { libc::getppid() } as u32;
        let gone = |now: u32| -> ! {
            tracing::warn!("parent {parent} is gone (ppid now {now}); exiting");
            std::process::exit(3);
        };
        // SAFETY: pidfd_open takes a pid and flags, no pointers.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, parent as libc::pid_t, 0u32) } as libc::c_int;
        // The fd is our parent's only if the parent is still ours once it is open (a pid
        // can be reused only after its process is gone, and we would have been reparented).
        if fd >= 0 && ppid() == parent {
            let mut p = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
            loop {
                // SAFETY: one valid pollfd, no timeout.
                let r = unsafe { libc::poll(&mut p, 1, -1) };
                if r > 0 || std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
                    break;
                }
            }
            // Readable: the parent has ended. An error other than EINTR (none is expected)
            // falls through to the polling below rather than exit on a guess.
            if p.revents != 0 {
                gone(ppid());
            }
        }
        loop {
            let now = ppid();
            if now != parent {
                gone(now);
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zenoh_error_is_shown_without_its_source_location() {
        let e = "Unable to connect to any of [Single(tcp/127.0.0.1:41069)]!  at \
            /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-1.10.2/src/net/runtime/orchestrator.rs:447.";
        assert_eq!(zenoh_says(e), "Unable to connect to any of [Single(tcp/127.0.0.1:41069)]!");
        let e = "No such file or directory (os error 2) at /x/zenoh-config-1.10.2/src/lib.rs:1507.";
        assert_eq!(zenoh_says(e), "No such file or directory (os error 2)");
        assert_eq!(zenoh_says("looked at /etc/x.json5 twice"), "looked at /etc/x.json5 twice");
    }

    #[test]
    fn flag_seconds_are_checked_not_panicked_on() {
        assert_eq!(seconds("--t", 1.5).unwrap(), std::time::Duration::from_millis(1500));
        for bad in [-1.0, f64::NAN, f64::INFINITY, 1e23] {
            assert!(seconds("--t", bad).unwrap_err().to_string().contains("--t"), "{bad}");
        }
    }
}
