//! `decswarm sweep FILE… [--out DIR] [--jobs N]`: one scenario over a grid of settings, as
//! real `decswarm run` processes, with figures and a report.
//!
//! A sweep file names a base scenario, fixed overrides (`[set]`), the keys to vary with their
//! values (`[[vary]]`, a full grid), and how many seeds (graphs) per point. Every point and
//! seed is validated before anything runs. Runs go `--jobs` at a time, each under its own run
//! id; each finished run appends a row to `<out>/<name>/results.csv`, so an interrupted
//! sweep resumes where it stopped. Then `[[plot]]` and `[[table]]` entries become figures
//! (PNG and SVG, mean ± one standard deviation over seeds) and `report.md`, where each
//! figure stands next to the thesis's claim, decswarm's numbers and whether they agree.
//!
//! Beyond one machine (docs/cluster/): `--shard K/N` runs every N-th run of the grid from
//! the K-th and writes no report, `--merge DIR…` gathers shards' results into `--out` and
//! reports on them, and `--list` prints a self-contained `decswarm run` command per run not
//! yet done, for a queue that takes commands.
//!
//! Files: [`spec`] (the schema and its checks), [`grid`] (the runs and dotted-key editing),
//! [`runner`], [`results`] (results.csv), [`merge`], [`report`] (figures and report.md),
//! [`checks`].

pub(crate) mod checks;
pub mod grid;
mod merge;
mod report;
mod results;
mod runner;
mod spec;
pub(crate) mod stats;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::CmdError;
use spec::Sweep;

#[derive(clap::Args)]
pub struct Args {
    /// Sweep files, or directories of them (every *.toml inside, in name order).
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// Output directory: <out>/<sweep>/results.csv and runs/, <out>/figures/, <out>/report.md.
    #[arg(long, default_value = "results/sweeps")]
    out: PathBuf,
    /// Where the figures go (default <out>/figures).
    #[arg(long)]
    figures: Option<PathBuf>,
    /// Where the report goes (default <out>/report.md).
    #[arg(long)]
    report: Option<PathBuf>,
    /// Runs at a time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Run only shard K of N (1 ≤ K ≤ N): every N-th run of the grid, from the K-th. Writes
    /// the shard's results under --out and no report; --merge gathers the shards.
    #[arg(long, value_name = "K/N", value_parser = parse_shard, conflicts_with = "merge")]
    shard: Option<Shard>,
    /// Merge these directories' results (each a shard's --out) into --out, then draw the
    /// figures and write the report. Runs nothing.
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with = "list")]
    merge: Vec<PathBuf>,
    /// Print one self-contained `decswarm run` command per run not yet done (writing each
    /// run's scenario file) and run nothing; `decswarm sweep` afterwards takes their results in.
    #[arg(long)]
    list: bool,
}

/// Shard `k` (from 1) of `n`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    k: usize,
    n: usize,
}

impl Shard {
    /// Whether the grid's `i`-th run (from 0, over every sweep file in order) is this shard's.
    fn has(&self, i: usize) -> bool {
        i % self.n == self.k - 1
    }
}

fn parse_shard(s: &str) -> Result<Shard, String> {
    let bad = || format!("`{s}`: a shard is K/N with 1 ≤ K ≤ N, e.g. 2/8");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n): (usize, usize) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok(Shard { k, n })
}

fn input_err(file: &Path, msg: impl std::fmt::Display) -> CmdError {
    CmdError::input(format!("{}: {msg}", file.display()))
}

/// The sweep files named: files as they are, directories as their *.toml in name order.
fn sweep_files(args: &Args) -> Result<Vec<PathBuf>, CmdError> {
    let mut files = vec![];
    for f in &args.files {
        if f.is_dir() {
            let mut v: Vec<PathBuf> = std::fs::read_dir(f)
                .map_err(|e| CmdError::input(format!("{}: {e}", f.display())))?
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "toml"))
                .collect();
            v.sort();
            files.extend(v);
        } else {
            files.push(f.clone());
        }
    }
    if files.is_empty() {
        return Err(CmdError::input("no sweep files given"));
    }
    Ok(files)
}

pub fn run(args: Args) -> Result<(), CmdError> {
    let files = sweep_files(&args)?;
    // Everything is read and checked before the first run starts.
    let sweeps: Vec<Sweep> = files.iter().map(|f| spec::load(f, &args.out)).collect::<Result<_, _>>()?;
    let mut names = BTreeSet::new();
    for s in &sweeps {
        if !names.insert(s.spec.name.clone()) {
            return Err(CmdError::input(format!("{}: sweep name `{}` is used twice", s.file.display(), s.spec.name)));
        }
    }
    if !args.merge.is_empty() {
        merge::merge(&sweeps, &args.merge)?;
        return write_report(&sweeps, &args);
    }
    if args.list {
        one_line(&args.out)?;
    }
    let (todo, total) = pending(&sweeps, args.shard)?;
    if args.list {
        return list(&todo);
    }
    runner::catch_signals();
    let skipped = total - todo.len();
    if skipped > 0 {
        eprintln!("{skipped} of {total} runs are already done; running the other {}", todo.len());
    }
    let failed = runner::execute(&todo, args.jobs.max(1));
    if runner::interrupted() {
        return Err(CmdError {
            message: format!(
                "interrupted; finished runs are in results.csv under {}, rerun to resume",
                args.out.display()
            ),
            code: 1,
        });
    }
    if let Some(sh) = args.shard {
        println!("shard {}/{}: {} runs in {}", sh.k, sh.n, total, args.out.display());
    } else {
        write_report(&sweeps, &args)?;
    }
    if !failed.is_empty() {
        return Err(CmdError {
            message: format!("{} runs failed (rerun to retry them): {}", failed.len(), failed.join(", ")),
            code: 1,
        });
    }
    Ok(())
}

/// Runs to do, each with its sweep.
type Todo<'a> = Vec<(&'a Sweep, grid::Job)>;

/// The runs still to do (of the shard, if one is given), and how many runs the shard has
/// in all. A run is done when results.csv has its row, or when its directory holds a
/// finished run of its scenario (left by a `--list` command): that one's row is written now.
fn pending(sweeps: &[Sweep], shard: Option<Shard>) -> Result<(Todo<'_>, usize), CmdError> {
    let (mut todo, mut total, mut i) = (vec![], 0, 0);
    for s in sweeps {
        std::fs::create_dir_all(&s.dir)?;
        let done = results::done(s)?;
        for j in &s.jobs {
            i += 1;
            if shard.is_some_and(|sh| !sh.has(i - 1)) {
                continue;
            }
            total += 1;
            if done.contains(&(j.point.clone(), j.rep)) {
                continue;
            }
            match runner::finished(j, &j.dir) {
                Some(sum) => results::append(s, j, &sum).map_err(|e| CmdError { message: e.to_string(), code: 1 })?,
                None => todo.push((s, j.clone())),
            }
        }
    }
    Ok((todo, total))
}

/// `--list` prints one command a line: the paths in them may hold no control character (a
/// newline would start a second command for whoever reads the lines).
fn one_line(out: &Path) -> Result<(), CmdError> {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("decswarm"));
    for p in [exe, std::path::absolute(out)?] {
        let text = p.to_string_lossy();
        if text.chars().any(char::is_control) {
            return Err(CmdError::input(format!(
                "--list: the path {text:?} holds a control character, and --list prints one command a line; \
                 choose another --out"
            )));
        }
    }
    Ok(())
}

/// `--list`: each run's scenario file written, and its command printed.
fn list(todo: &Todo<'_>) -> Result<(), CmdError> {
    let exe = std::env::current_exe().unwrap_or_else(|_| PathBuf::from("decswarm"));
    let mut out = std::io::stdout().lock();
    for (_, j) in todo {
        let dir = std::path::absolute(&j.dir)?;
        let sc = dir.with_extension("toml");
        if let Some(p) = sc.parent() {
            std::fs::create_dir_all(p)?;
        }
        std::fs::write(&sc, &j.scenario)?;
        use std::io::Write;
        let line = format!(
            "{} run {} --out {} --run-id {}",
            shell_word(&exe.to_string_lossy()),
            shell_word(&sc.to_string_lossy()),
            shell_word(&dir.to_string_lossy()),
            shell_word(&j.run_id)
        );
        if writeln!(out, "{line}").is_err() {
            break; // a closed pipe (`| head`): nothing more to say
        }
    }
    Ok(())
}

/// A word as a POSIX shell reads it back: bare when it holds nothing the shell treats
/// specially, else single-quoted.
fn shell_word(w: &str) -> String {
    let plain = !w.is_empty() && w.chars().all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c));
    if plain {
        w.to_string()
    } else {
        format!("'{}'", w.replace('\'', "'\\''"))
    }
}

/// The figures and the report, from every sweep's results.csv.
fn write_report(sweeps: &[Sweep], args: &Args) -> Result<(), CmdError> {
    let fig_dir = args.figures.clone().unwrap_or_else(|| args.out.join("figures"));
    let report_path = args.report.clone().unwrap_or_else(|| args.out.join("report.md"));
    let mut sections = String::new();
    let mut claims = vec![];
    for s in sweeps {
        let (section, c) = report::section(s, &fig_dir, &report_path)
            .map_err(|e| CmdError { message: format!("{}: {e:#}", s.file.display()), code: 1 })?;
        sections.push_str(&section);
        claims.extend(c);
    }
    let mut report = String::from("# decswarm against the thesis\n\nGenerated by `decswarm sweep`; every number is measured from the runs in `results.csv`.\n");
    report.push_str(&report::verdicts(&claims));
    report.push_str(&sections);
    if let Some(d) = report_path.parent() {
        std::fs::create_dir_all(d)?;
    }
    decswarm_plot::output::write(&report_path, report)?;
    println!("report {}", report_path.display());
    println!("figures {}", fig_dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every sweep of the reproduction loads: its spec, and every point and seed of its grid
    /// as a valid scenario (what `decswarm sweep` checks before the first run).
    #[test]
    fn every_thesis_sweep_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("launch/sweeps");
        let args = Args {
            files: vec![dir],
            out: std::env::temp_dir().join("decswarm-sweep-load"),
            figures: None,
            report: None,
            jobs: 1,
            shard: None,
            merge: vec![],
            list: false,
        };
        let files = sweep_files(&args).unwrap();
        assert!(files.len() >= 19, "{files:?}");
        for f in &files {
            let s = spec::load(f, &args.out).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            assert!(!s.jobs.is_empty(), "{}", f.display());
        }
    }

    /// Shards cover the grid once, whatever N.
    #[test]
    fn shards_partition_the_grid() {
        for n in 1..7 {
            let shards: Vec<Shard> = (1..=n).map(|k| parse_shard(&format!("{k}/{n}")).unwrap()).collect();
            for i in 0..50 {
                assert_eq!(shards.iter().filter(|s| s.has(i)).count(), 1, "run {i} of {n} shards");
            }
        }
        for bad in ["0/2", "3/2", "2", "a/b", "1/0", ""] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn shell_words_read_back() {
        assert_eq!(shell_word("/a/b-c_1.toml"), "/a/b-c_1.toml");
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), "'it'\\''s'");
        assert_eq!(shell_word(""), "''");
    }
}
