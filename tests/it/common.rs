//! Helpers for the integration tests: they start the real `decswarm` binary, which hosts a
//! real Zenoh router on a free loopback port and spawns real child processes.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub use decswarm_mission::Summary;

pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_decswarm")
}

/// A test's own directory under the system's temp dir, removed when it goes out of scope.
/// A failing test keeps it, and says where, so that its run can be read.
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for the failing test", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

pub fn tmpdir(tag: &str) -> TempDir {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos();
    let d = std::env::temp_dir().join(format!("decswarm-test-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// A CSV file read whole: its header and its rows, every cell a string.
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn read(path: &Path) -> Csv {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        Csv::parse(&text)
    }

    pub fn parse(text: &str) -> Csv {
        let mut lines = text.lines();
        let split = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
        let header = lines.next().map(split).unwrap_or_default();
        Csv { header, rows: lines.map(split).collect() }
    }

    /// The index of a column, which must exist.
    pub fn col(&self, name: &str) -> usize {
        self.header.iter().position(|h| h == name).unwrap_or_else(|| panic!("no column {name} in {:?}", self.header))
    }

    /// A column's cells parsed as numbers (an empty cell is NaN).
    pub fn numbers(&self, name: &str) -> Vec<f64> {
        let c = self.col(name);
        self.rows.iter().map(|r| r[c].parse().unwrap_or(f64::NAN)).collect()
    }
}

pub fn launch(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("launch").join(name)
}

/// A scenario file derived from a launch file with some `key = value` lines replaced
/// or added (in the table they belong to).
pub fn variant(base: &str, dir: &Path, edits: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(launch(base)).unwrap();
    for (k, v) in edits {
        // "table.key" inserts under [table] when the key is not there yet.
        let (table, key) = k.rsplit_once('.').map(|(t, k)| (Some(t), k)).unwrap_or((None, k));
        let re_line = text.lines().find(|l| l.trim_start().starts_with(&format!("{key} ="))).map(str::to_string);
        match (re_line, table) {
            (Some(l), _) => text = text.replace(&l, &format!("{key} = {v}")),
            (None, Some(t)) => text = text.replace(&format!("[{t}]\n"), &format!("[{t}]\n{key} = {v}\n")),
            (None, None) => text = format!("{key} = {v}\n{text}"),
        }
    }
    let p = dir.join(format!("{}-{}.toml", base.trim_end_matches(".toml"), edits.len()));
    std::fs::write(&p, text).unwrap();
    p
}

pub struct Finished {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
    pub out: PathBuf,
}

impl Finished {
    /// Asserts the run exited with `code`, showing its stderr if not.
    #[track_caller]
    pub fn assert_code(&self, code: i32) -> &Self {
        assert_eq!(self.code, code, "exit status {}, expected {code}: {}", self.code, self.stderr);
        self
    }

    /// Asserts the run exited 0.
    #[track_caller]
    pub fn assert_ok(&self) -> &Self {
        self.assert_code(0)
    }

    pub fn summary(&self) -> Summary {
        let s = std::fs::read_to_string(self.out.join("summary.json"))
            .unwrap_or_else(|e| panic!("no summary ({e}): {}", self.stderr));
        serde_json::from_str(&s).unwrap_or_else(|e| panic!("summary.json does not parse ({e}): {s}"))
    }
}

/// Runs `decswarm run` to completion with a timeout; kills it (and its group) on timeout.
pub fn run(scenario: &Path, out: &Path, timeout: Duration) -> Finished {
    wait(start(scenario, out), out, timeout)
}

/// Starts `decswarm run SCENARIO --out OUT` with piped stdout and stderr.
pub fn start(scenario: &Path, out: &Path) -> Child {
    start_with(scenario, out, &[])
}

/// `start` with extra flags for `decswarm run`.
pub fn start_with(scenario: &Path, out: &Path, flags: &[&str]) -> Child {
    Command::new(bin())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(flags)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

pub fn wait(mut child: Child, out: &Path, timeout: Duration) -> Finished {
    let start = Instant::now();
    loop {
        if let Some(_st) = child.try_wait().unwrap() {
            break;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let o = child.wait_with_output().unwrap();
            panic!("decswarm run timed out after {timeout:?}: {}", String::from_utf8_lossy(&o.stderr));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    Finished {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into(),
        stderr: String::from_utf8_lossy(&o.stderr).into(),
        out: out.to_path_buf(),
    }
}

/// Pids of live (non-zombie) processes whose command line contains `needle`.
pub fn processes_with(needle: &str) -> Vec<u32> {
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if !cmd.contains(needle) {
            continue;
        }
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat.rsplit(')').next().and_then(|s| s.split_whitespace().next()).unwrap_or("");
        if state != "Z" && state != "X" {
            out.push(pid);
        }
    }
    out
}

/// Reads the first stdout line (`run <id> at <endpoint>`) of a running `decswarm run`.
pub fn first_line(child: &mut Child) -> String {
    let stdout = child.stdout.take().unwrap();
    let mut reader = BufReader::new(stdout);
    let mut line = String::new();
    reader.read_line(&mut line).unwrap();
    // Keep draining, so that the run never writes into a closed pipe.
    std::thread::spawn(move || std::io::copy(&mut reader, &mut std::io::sink()));
    line
}

/// A variant of a launch file with `[[faults]]` tables appended.
pub fn with_faults(base: &str, dir: &std::path::Path, extra: &[(&str, &str)], faults: &str) -> std::path::PathBuf {
    let p = variant(base, dir, extra);
    let text = std::fs::read_to_string(&p).unwrap() + faults;
    std::fs::write(&p, text).unwrap();
    p
}

/// The `run <id> at <endpoint>` line's two fields.
pub fn run_id_and_endpoint(line: &str) -> (String, String) {
    let w: Vec<&str> = line.split_whitespace().collect();
    assert!(w.len() == 4 && w[0] == "run" && w[2] == "at", "unexpected first line: {line}");
    (w[1].to_string(), w[3].to_string())
}

/// Waits until a run's ticks.csv has at least `rows` data rows.
pub fn wait_rows(out: &Path, rows: usize, timeout: Duration) {
    let start = Instant::now();
    while std::fs::read_to_string(out.join("ticks.csv")).map(|s| s.lines().count()).unwrap_or(0) < rows + 1 {
        assert!(start.elapsed() < timeout, "the run never reached {rows} rows");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `decswarm <args>`, to completion: (exit code, stdout, stderr).
pub fn decswarm(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(bin()).args(args).stdin(Stdio::null()).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

/// A closed run's credentials for one user (`uav-3`, `inject`): `OUT/access/<who>.json5`,
/// the path as a string for a command line.
pub fn creds(out: &Path, who: &str) -> String {
    out.join("access").join(format!("{who}.json5")).display().to_string()
}

/// Runs a command (a tool and its arguments) to completion: an error names it and quotes
/// its stderr.
pub fn sh(args: &[&str]) -> Result<(), String> {
    let o = Command::new(args[0]).args(&args[1..]).output().map_err(|e| format!("{}: {e}", args[0]))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!("`{}` failed: {}", args.join(" "), String::from_utf8_lossy(&o.stderr).trim()))
    }
}
