//! `--merge DIR…`: shards' results gathered into one sweep directory, as if one machine had
//! run them all.
//!
//! Each DIR is a shard's (or any sweep's) `--out`. For every run of the grid, the first
//! directory that has it gives its row: from its `<sweep>/results.csv`, or from a finished
//! run directory of its own (`<sweep>/runs/<id>/`, as `--list`'s commands leave them) whose
//! scenario file is the grid's. The merged `results.csv` holds every run in the grid's
//! order, and each run's directory is linked into `--out` (hard links, copies across
//! filesystems), so that the figures that read runs' files find them. A run in none of the
//! directories is an error that names it: a merged report never rests on part of a grid.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use decswarm_mission::scenario::Scenario;

use super::grid::Job;
use super::results::{self, Row};
use super::spec::Sweep;
use super::{input_err, runner};
use crate::cmd::CmdError;

/// One run's row and the directory it was found in.
struct Found {
    row: Row,
    dir: PathBuf,
}

/// Merges `dirs` (and `--out` itself, whose own rows count) into each sweep's directory.
///
/// Nothing is written until everything read is checked: each row names a run of the grid
/// (its own id, its seed, its varied values and its figures), each run directory holds only
/// regular files and directories (no symbolic link, FIFO, socket or device), and a run's
/// `scenario.toml` is its point's. Anything else is refused, naming the file.
pub fn merge(sweeps: &[Sweep], dirs: &[PathBuf]) -> Result<(), CmdError> {
    for d in dirs {
        if !d.is_dir() {
            return Err(CmdError::input(format!("--merge {}: no such directory", d.display())));
        }
    }
    let (mut missing, mut total) = (vec![], 0usize);
    let mut plans = vec![];
    for s in sweeps {
        let out = s.dir.parent().unwrap_or(Path::new(".")).to_path_buf();
        let sources: Vec<PathBuf> =
            std::iter::once(out).chain(dirs.iter().cloned()).map(|d| d.join(&s.spec.name)).collect();
        let grid: BTreeMap<(&str, u64), &Job> = s.jobs.iter().map(|j| (j.point.as_str(), j.rep)).zip(&s.jobs).collect();
        let varied: Vec<&str> = s.spec.vary.iter().map(|v| v.key.as_str()).collect();
        let mut rows: BTreeMap<(String, u64), Found> = BTreeMap::new();
        for sd in &sources {
            for p in [sd.clone(), sd.join("runs"), sd.join("results.csv")] {
                plain(&p)?;
            }
            let file = sd.join("results.csv");
            for (n, row) in results::read_at(s, &file)?.into_iter().enumerate() {
                let job =
                    checked_row(&grid, &varied, &row).map_err(|e| input_err(&file, format!("row {}: {e}", n + 1)))?;
                let dir = sd.join("runs").join(&job.run_id);
                rows.entry((job.point.clone(), job.rep)).or_insert(Found { row, dir });
            }
        }
        let mut plan = vec![];
        for job in &s.jobs {
            total += 1;
            if let Some(f) = rows.remove(&(job.point.clone(), job.rep)) {
                plan.push((job, f));
                continue;
            }
            let mut found = None;
            for dir in sources.iter().map(|sd| sd.join("runs").join(&job.run_id)) {
                for p in [dir.clone(), dir.with_extension("toml"), dir.join("summary.json")] {
                    plain(&p)?;
                }
                if let Some(sum) = runner::finished(job, &dir) {
                    found = Some(Found { row: results::row(s, job, &sum), dir });
                    break;
                }
            }
            match found {
                Some(f) => plan.push((job, f)),
                None => missing.push(job.run_id.clone()),
            }
        }
        for (job, f) in &plan {
            if f.dir.is_dir() && !same(&f.dir, &job.dir) {
                plain_tree(&f.dir)?;
                for ext in ["toml", "log"] {
                    plain(&f.dir.with_extension(ext))?;
                }
                same_scenario(job, &f.dir)?;
            }
        }
        plans.push((s, plan));
    }
    if !missing.is_empty() {
        let some: Vec<&str> = missing.iter().take(5).map(String::as_str).collect();
        return Err(CmdError::input(format!(
            "{} of the {total} runs are in none of the merged directories ({}{}); run them (--shard or --list) or \
             merge the directory that has them",
            missing.len(),
            some.join(", "),
            if missing.len() > some.len() { ", …" } else { "" }
        )));
    }
    for (s, plan) in plans {
        decswarm_plot::output::dir(&s.dir.join("runs"))?;
        for (job, f) in &plan {
            if !f.dir.is_dir() || same(&f.dir, &job.dir) {
                continue;
            }
            let _ = std::fs::remove_dir_all(&job.dir);
            link_tree(&f.dir, &job.dir)?;
            for ext in ["toml", "log"] {
                let (from, to) = (f.dir.with_extension(ext), job.dir.with_extension(ext));
                if from.is_file() {
                    decswarm_plot::output::fresh(&to)?;
                    link_file(&from, &to)?;
                }
            }
        }
        let rows: Vec<&Row> = plan.iter().map(|(_, f)| &f.row).collect();
        results::write_all(s, &rows)?;
        eprintln!("merged {} runs of {} into {}", rows.len(), s.spec.name, s.dir.display());
    }
    Ok(())
}

/// The grid's run a results.csv row is: its point and rep name one, and its run id, seed,
/// varied values and figures are that run's.
fn checked_row<'a>(grid: &BTreeMap<(&str, u64), &'a Job>, varied: &[&str], row: &Row) -> Result<&'a Job, String> {
    let cell = |k: &str| row.get(k).map_or("", String::as_str);
    let (point, rep) = (cell("point"), cell("rep"));
    let job = rep
        .parse::<u64>()
        .ok()
        .and_then(|r| grid.get(&(point, r)))
        .ok_or_else(|| format!("point `{point}` rep `{rep}` is not a run of the sweep's grid"))?;
    if cell("run_id") != job.run_id {
        return Err(format!("run_id `{}` is not the id of its point's run (`{}`)", cell("run_id"), job.run_id));
    }
    if cell("seed") != job.seed.to_string() {
        return Err(format!("seed `{}` is not its run's ({})", cell("seed"), job.seed));
    }
    for (k, v) in varied.iter().zip(&job.values) {
        if cell(k) != v {
            return Err(format!("`{k}` is `{}`, not its point's `{v}`", cell(k)));
        }
    }
    for k in ["ticks", "deaths", "deadline_misses", "decode_errors"] {
        if cell(k).parse::<u64>().is_err() {
            return Err(format!("`{k}` is `{}`, not a count: the row lacks its figures", cell(k)));
        }
    }
    if cell("end_reason").is_empty() || results::num(row, "wall_s").is_none() {
        return Err("no `end_reason` or `wall_s`: the row lacks its figures".into());
    }
    Ok(job)
}

/// Refuses a path that is there and is neither a regular file nor a directory (a symbolic
/// link, a FIFO, a socket, a device). A path that is absent passes.
fn plain(p: &Path) -> Result<(), CmdError> {
    let Ok(m) = std::fs::symlink_metadata(p) else { return Ok(()) };
    let t = m.file_type();
    let what = if t.is_symlink() {
        "a symbolic link"
    } else if t.is_file() || t.is_dir() {
        return Ok(());
    } else {
        "not a regular file (a FIFO, socket or device)"
    };
    Err(CmdError::input(format!("{}: {what}; a merge takes only regular files and directories", p.display())))
}

/// [`plain`] for every entry under `dir`.
fn plain_tree(dir: &Path) -> Result<(), CmdError> {
    plain(dir)?;
    for e in std::fs::read_dir(dir)? {
        let p = e?.path();
        plain(&p)?;
        if std::fs::symlink_metadata(&p)?.is_dir() {
            plain_tree(&p)?;
        }
    }
    Ok(())
}

/// A run directory's `scenario.toml`, when it has one, is its point's scenario.
fn same_scenario(job: &Job, dir: &Path) -> Result<(), CmdError> {
    let file = dir.join("scenario.toml");
    let Ok(text) = std::fs::read_to_string(&file) else { return Ok(()) };
    let theirs = Scenario::from_toml_str(&text).map_err(|e| input_err(&file, e))?;
    let ours = Scenario::from_toml_str(&job.scenario).map_err(|e| input_err(&file, e))?;
    if theirs != ours {
        return Err(input_err(&file, format!("is not the scenario of {} rep {}", job.at(), job.rep)));
    }
    Ok(())
}

/// Whether two paths are the same directory.
fn same(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// A hard link, or a copy where one cannot be made (another filesystem).
fn link_file(from: &Path, to: &Path) -> std::io::Result<()> {
    if std::fs::hard_link(from, to).is_err() {
        std::fs::copy(from, to)?;
    }
    Ok(())
}

/// `to` as a tree of links to `from`'s regular files (the tree was checked to hold
/// nothing else; anything that appeared since is left out).
fn link_tree(from: &Path, to: &Path) -> std::io::Result<()> {
    decswarm_plot::output::dir(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let (src, dst) = (e.path(), to.join(e.file_name()));
        let t = e.file_type()?;
        if t.is_dir() {
            link_tree(&src, &dst)?;
        } else if t.is_file() {
            link_file(&src, &dst)?;
        }
    }
    Ok(())
}
