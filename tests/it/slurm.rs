//! A real one-node Slurm runs `docs/cluster/slurm.sh` as a job array and
//! `docs/cluster/slurm-merge.sh` after it, both through `sbatch`; the merged results.csv
//! must equal the unsharded sweep's in every column but the timing ones.
//!
//! The test starts its own `munged`, `slurmctld` and `slurmd` (Debian's `munge` and
//! `slurm-wlm`, 22.05) with a configuration written to its temporary directory, all inside
//! a network namespace of its own: Slurm's daemons listen on every address, so nothing
//! they open is reachable from outside it. The namespace has loopback and a veth pair whose
//! two ends stay inside it (Slurm resolves addresses with `AI_ADDRCONFIG`, which wants an
//! address beyond loopback). On drop it kills every process in the namespace, by pid, and
//! deletes it.
//!
//! It needs root and those packages; `.ci/run` installs them and sets CI=true. Without
//! them the test prints that it was skipped and why; with CI=true it fails instead.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;

/// What a one-node Slurm needs here, or why it cannot run.
fn prerequisites() -> Result<(), String> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        return Err("it is not running as root (slurmd and the namespace need it)".into());
    }
    for (tool, package) in [
        ("ip", "iproute2"),
        ("munged", "munge"),
        ("slurmctld", "slurm-wlm"),
        ("slurmd", "slurm-wlm"),
        ("sbatch", "slurm-wlm"),
    ] {
        if Command::new("sh").args(["-c", &format!("command -v {tool}")]).output().map_or(true, |o| !o.status.success())
        {
            return Err(format!("`{tool}` is missing (Debian package {package})"));
        }
    }
    Ok(())
}

/// A free TCP port on the host's loopback: the namespace is fresh, so it is free there too.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// One node's Slurm, its configuration under `dir`, its daemons in namespace `ns`.
struct Cluster {
    ns: String,
    dir: PathBuf,
    daemons: std::cell::RefCell<Vec<std::process::Child>>,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let id = std::process::id() % 100_000;
        let c = Cluster { ns: format!("dsslurm{id}"), dir: dir.to_path_buf(), daemons: Default::default() };
        let veth = (format!("dss{id}a"), format!("dss{id}b"));
        for step in [
            vec!["ip", "netns", "add", &c.ns],
            vec!["ip", "-n", &c.ns, "link", "set", "lo", "up"],
            vec!["ip", "-n", &c.ns, "link", "add", &veth.0, "type", "veth", "peer", "name", &veth.1],
            vec!["ip", "-n", &c.ns, "addr", "add", "10.78.0.1/24", "dev", &veth.0],
            vec!["ip", "-n", &c.ns, "link", "set", &veth.0, "up"],
            vec!["ip", "-n", &c.ns, "link", "set", &veth.1, "up"],
        ] {
            sh(&step).unwrap_or_else(|e| panic!("cannot build the test's network namespace: {e}"));
        }
        c.write_config();
        let d = |p: &str| c.dir.join(p).display().to_string();
        c.daemon(
            "munged",
            &[
                "-F",
                "-f",
                &format!("--socket={}", d("munge/socket")),
                &format!("--key-file={}", d("munge-key/munge.key")),
                &format!("--log-file={}", d("log/munged.log")),
                &format!("--pid-file={}", d("munge/munged.pid")),
                &format!("--seed-file={}", d("munge/munged.seed")),
            ],
        );
        c.wait_for("munged's socket", || c.dir.join("munge/socket").exists());
        let conf = d("slurm.conf");
        c.daemon("slurmctld", &["-D", "-i", "-f", &conf]);
        c.daemon("slurmd", &["-D", "-N", "localhost", "-f", &conf]);
        c.wait_for("the node to be idle", || {
            let o = c.client("sinfo", &["-h", "-o", "%t"]);
            String::from_utf8_lossy(&o.stdout).trim() == "idle"
        });
        c
    }

    fn write_config(&self) {
        for sub in ["munge", "munge-key", "state", "spool/localhost", "log", "jobs"] {
            std::fs::create_dir_all(self.dir.join(sub)).unwrap();
        }
        use std::os::unix::fs::PermissionsExt;
        let key: Vec<u8> = (0..1024).map(|_| rand_byte()).collect();
        let key_file = self.dir.join("munge-key/munge.key");
        std::fs::write(&key_file, key).unwrap();
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o400)).unwrap();
        std::fs::set_permissions(self.dir.join("munge-key"), std::fs::Permissions::from_mode(0o700)).unwrap();
        // munged's socket directory must let every user through.
        std::fs::set_permissions(self.dir.join("munge"), std::fs::Permissions::from_mode(0o755)).unwrap();
        let d = self.dir.display();
        let conf = format!(
            "ClusterName=decswarm
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctld}
SlurmdPort={slurmd}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={d}/munge/socket
CredType=cred/munge
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool/%n
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/log/slurmctld.log
SlurmdLogFile={d}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
MinJobAge=3600
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
",
            ctld = free_port(),
            slurmd = free_port(),
        );
        std::fs::write(self.dir.join("slurm.conf"), conf).unwrap();
        // cgroup v1 is what this machine mounts; nothing is constrained.
        std::fs::write(
            self.dir.join("cgroup.conf"),
            "CgroupPlugin=cgroup/v1\nCgroupMountpoint=/sys/fs/cgroup\nConstrainCores=no\nConstrainRAMSpace=no\n",
        )
        .unwrap();
    }

    /// A command inside the namespace, with this cluster's configuration.
    fn cmd(&self, tool: &str, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns, tool]).args(args);
        c.env("SLURM_CONF", self.dir.join("slurm.conf")).stdin(Stdio::null());
        c
    }

    fn daemon(&self, tool: &str, args: &[&str]) {
        let log = std::fs::File::create(self.dir.join(format!("log/{tool}.out"))).unwrap();
        let child = self
            .cmd(tool, args)
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("{tool}: {e}"));
        self.daemons.borrow_mut().push(child);
    }

    fn client(&self, tool: &str, args: &[&str]) -> Output {
        self.cmd(tool, args).output().unwrap()
    }

    fn wait_for(&self, what: &str, ready: impl Fn() -> bool) {
        let start = Instant::now();
        while !ready() {
            assert!(start.elapsed() < Duration::from_secs(60), "no {what} within a minute; {}", self.logs());
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["munged.out", "slurmctld.out", "slurmd.out", "slurmctld.log", "slurmd.log"] {
            let text = std::fs::read_to_string(self.dir.join("log").join(f)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(15).collect();
            s += &format!("\n--- {f} (last lines)\n");
            for l in tail.into_iter().rev() {
                s += l;
                s += "\n";
            }
        }
        s
    }

    /// `sbatch --parsable`: the job's id.
    fn sbatch(&self, args: &[&str], env: &[(&str, &str)]) -> String {
        let o = self
            .cmd("sbatch", &[&["--parsable", "--chdir", self.dir.join("jobs").to_str().unwrap()], args].concat())
            .envs(env.iter().copied())
            .output()
            .unwrap();
        assert!(o.status.success(), "sbatch {args:?}: {}{}", String::from_utf8_lossy(&o.stderr), self.logs());
        String::from_utf8_lossy(&o.stdout).trim().split(';').next().unwrap().to_string()
    }

    /// Waits until `squeue` lists none of these jobs.
    fn wait_done(&self, jobs: &[&str], timeout: Duration) {
        let start = Instant::now();
        let list = jobs.join(",");
        loop {
            let o = self.client("squeue", &["-h", "-j", &list, "-o", "%i %t"]);
            let left = String::from_utf8_lossy(&o.stdout).trim().to_string();
            if o.status.success() && left.is_empty() {
                return;
            }
            assert!(start.elapsed() < timeout, "jobs still queued after {timeout:?}: {left}{}", self.logs());
            std::thread::sleep(Duration::from_millis(500));
        }
    }

    /// `scontrol show job`'s state and exit code of each of a job's records (an array's
    /// tasks, or the one job).
    fn states(&self, job: &str) -> Vec<(String, String)> {
        let o = self.client("scontrol", &["-o", "show", "job", job]);
        assert!(o.status.success(), "scontrol show job {job}: {}", String::from_utf8_lossy(&o.stderr));
        let field = |line: &str, k: &str| {
            line.split_whitespace().find_map(|w| w.strip_prefix(k)).unwrap_or_default().to_string()
        };
        String::from_utf8_lossy(&o.stdout).lines().map(|l| (field(l, "JobState="), field(l, "ExitCode="))).collect()
    }

    fn pids(&self) -> Vec<i32> {
        let o = Command::new("ip").args(["netns", "pids", &self.ns]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).split_whitespace().filter_map(|p| p.parse().ok()).collect()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Only processes inside this test's own namespace, by pid: the daemons, and any
        // job step left.
        for _ in 0..50 {
            let pids = self.pids();
            if pids.is_empty() {
                break;
            }
            for p in pids {
                // SAFETY: kill(2) on a process in a namespace this test made.
                unsafe { libc::kill(p, libc::SIGKILL) };
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        for mut d in self.daemons.take() {
            let _ = d.kill();
            let _ = d.wait();
        }
        let _ = sh(&["ip", "netns", "del", &self.ns]);
    }
}

fn rand_byte() -> u8 {
    use std::io::Read;
    let mut b = [0u8; 1];
    std::fs::File::open("/dev/urandom").unwrap().read_exact(&mut b).unwrap();
    b[0]
}

/// The cluster templates under a real Slurm: `sbatch --array=1-2 docs/cluster/slurm.sh`,
/// then `sbatch --dependency=afterok:<array> docs/cluster/slurm-merge.sh`; every task and
/// the merge complete with exit 0, each shard holds its half, and the merge equals the
/// unsharded sweep in every non-timing column.
#[test]
fn a_real_slurm_runs_the_job_array_and_its_merge() {
    if let Err(why) = prerequisites() {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!(
                "the Slurm test cannot run: {why}; with CI=true it is required (.ci/run installs slurm-wlm and munge)"
            );
        }
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "\n=== SKIPPED the Slurm test: {why}. Run it as root with slurm-wlm and munge installed, or set CI=true to make it required. ===\n");
        return;
    }
    let dir = tmpdir("slurm");
    let file = crate::sweep::grid(&dir);
    let f = file.to_str().unwrap();
    let one = dir.join("one");
    let (code, _, stderr) = decswarm(&["sweep", f, "--out", one.to_str().unwrap(), "--jobs", "1"]);
    assert_eq!(code, 0, "{stderr}");
    let want = crate::sweep::untimed(&one.join("grid/results.csv"));

    let cluster = Cluster::start(&dir.join("slurm"));
    let out = dir.join("cluster");
    let templates = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/cluster");
    let env = [("DECSWARM", bin()), ("SWEEPS", f), ("OUT", out.to_str().unwrap())];
    let array = cluster.sbatch(&["--array=1-2", templates.join("slurm.sh").to_str().unwrap()], &env);
    let merge = cluster
        .sbatch(&[&format!("--dependency=afterok:{array}"), templates.join("slurm-merge.sh").to_str().unwrap()], &env);
    cluster.wait_done(&[&array, &merge], Duration::from_secs(600));
    let tasks = cluster.states(&array);
    assert_eq!(tasks.len(), 2, "two array tasks: {tasks:?}");
    for (what, states) in [("array", tasks), ("merge", cluster.states(&merge))] {
        for (state, exit) in states {
            assert_eq!((state.as_str(), exit.as_str()), ("COMPLETED", "0:0"), "{what}{}", cluster.logs());
        }
    }
    for k in 1..=2 {
        let rows = Csv::read(&out.join(format!("shard-{k}/grid/results.csv"))).rows.len();
        assert_eq!(rows, 2, "shard {k} of 2 ran its half");
        let log = cluster.dir.join(format!("jobs/slurm-{array}_{k}.out"));
        assert!(log.exists(), "the task's output file, from slurm.sh's #SBATCH --output: {}", log.display());
    }
    assert_eq!(crate::sweep::untimed(&out.join("merged/grid/results.csv")), want, "merged against unsharded");
    assert!(std::fs::read_to_string(out.join("merged/report.md")).unwrap().contains("figures/grid-radius.png"));
}
