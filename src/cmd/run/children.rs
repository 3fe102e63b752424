//! The orchestrator's children: spawned each in its own process group, signalled by
//! group, and stopped with the ladder (stop message, then SIGTERM, then SIGKILL), reaping
//! every one before the orchestrator exits.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use decswarm_core::ids::{AgentId, Role};

/// How a child is started: its name and the `decswarm` arguments of its role.
pub fn role_args(who: AgentId) -> Vec<String> {
    let id = who.index.to_string();
    match who.role {
        Role::World => vec!["world".into()],
        Role::Uav => vec!["agent".into(), "uav".into(), "--id".into(), id],
        Role::Sensor => vec!["agent".into(), "sensor".into(), "--id".into(), id],
        Role::Central => vec!["agent".into(), "central".into()],
    }
}

#[derive(Default)]
pub struct Children {
    procs: Vec<(AgentId, Child)>,
}

/// Where and how the children reach the run.
pub struct Spawn<'a> {
    pub run_id: &'a str,
    pub endpoint: &'a str,
    /// The run's own zenoh files, then (closed runs) the child's credentials from here.
    pub zenoh_config: &'a [std::path::PathBuf],
    pub access: Option<&'a Path>,
    pub logs: &'a Path,
}

impl Children {
    /// Starts one child, its stderr to `logs/<name>.log`.
    pub fn spawn(&mut self, who: AgentId, how: &Spawn) -> std::io::Result<()> {
        let exe = std::env::current_exe()?;
        let me = std::process::id().to_string();
        let log = File::create(how.logs.join(format!("{who}.log")))?;
        let mut cmd = std::process::Command::new(exe);
        cmd.args(role_args(who))
            .args(["--run", how.run_id, "--connect", how.endpoint, "--parent-pid", &me])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .process_group(0);
        for z in how.zenoh_config {
            cmd.arg("--zenoh-config").arg(z);
        }
        if let Some(dir) = how.access {
            cmd.arg("--zenoh-config").arg(dir.join(format!("{who}.json5")));
        }
        self.procs.push((who, cmd.spawn()?));
        Ok(())
    }

    pub fn pid_of(&self, who: AgentId) -> Option<i32> {
        self.procs.iter().find(|(n, _)| *n == who).map(|(_, c)| c.id() as i32)
    }

    pub fn exited(&mut self, who: AgentId) -> bool {
        self.procs.iter_mut().find(|(n, _)| *n == who).is_some_and(|(_, c)| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// The children that have exited.
    pub fn exited_all(&mut self) -> Vec<AgentId> {
        self.procs.iter_mut().filter_map(|(n, c)| matches!(c.try_wait(), Ok(Some(_))).then_some(*n)).collect()
    }

    fn all_exited(&mut self) -> bool {
        self.procs.iter_mut().all(|(_, c)| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// Sends `sig` to the process group of a child that has not been reaped.
    pub fn signal_one(&mut self, who: AgentId, sig: i32) -> Result<(), String> {
        let Some(pid) = self.pid_of(who) else {
            return Err(format!("{who} is not a process this orchestrator started (remote, or unknown)"));
        };
        if self.exited(who) {
            return Err(format!("{who} has already exited"));
        }
        // SAFETY: kill(2) on the process group of a child we spawned and have not reaped.
        unsafe { libc::kill(-pid, sig) };
        Ok(())
    }

    fn signal(&mut self, sig: i32) {
        for (_, c) in self.procs.iter_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                // SAFETY: kill(2) on the child's own process group (it is the group leader).
                unsafe { libc::kill(-(c.id() as i32), sig) };
            }
        }
    }

    async fn wait_exit(&mut self, d: Duration) -> bool {
        let until = Instant::now() + d;
        while Instant::now() < until {
            if self.all_exited() {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        self.all_exited()
    }

    /// The stop ladder's last two rungs, then reap everything.
    pub async fn shutdown(&mut self, grace: Duration) {
        if self.wait_exit(grace).await {
            return;
        }
        self.signal(libc::SIGTERM);
        if self.wait_exit(Duration::from_secs(1)).await {
            return;
        }
        self.signal(libc::SIGKILL);
        for (_, c) in self.procs.iter_mut() {
            let _ = c.wait();
        }
    }
}
