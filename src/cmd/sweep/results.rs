//! `results.csv`: one row per finished run, appended as runs finish (so an interrupted
//! sweep resumes), read back for the figures and the report. Written and read with the
//! `csv` crate, so a cell with a comma, a quote or a newline survives.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Mutex;

use decswarm_mission::Summary;

use super::grid::Job;
use super::input_err;
use super::spec::Sweep;
use crate::cmd::CmdError;

/// Summary keys copied into results.csv: these, with every mission's figures after
/// `mean_pairwise_distance_m`.
const FIRST: [&str; 10] = [
    "ticks",
    "end_reason",
    "t_c_ms",
    "t_c_p99_ms",
    "t_c_cpu_ms",
    "t_f_s",
    "t_f_lower_bound_s",
    "min_pairwise_distance_m",
    "min_pairwise_distance_sampled_m",
    "mean_pairwise_distance_m",
];
const LAST: [&str; 6] =
    ["nbo_capped_fraction", "deaths", "deadline_misses", "safety_interventions", "decode_errors", "wall_s"];

/// Every summary key results.csv holds, in its order: with the obstacle clearance after
/// the separation's when a run has obstacles.
pub fn figures(obstacles: bool) -> Vec<&'static str> {
    let mut v = FIRST.to_vec();
    if obstacles {
        v.push("min_obstacle_clearance_m");
    }
    v.extend(decswarm_mission::summary_keys());
    v.extend(LAST);
    v
}

/// One finished run's row: a null is empty, a list is its length (`deaths`), a number is
/// written as summary.json writes it.
pub type Row = BTreeMap<String, String>;

pub fn header(s: &Sweep) -> Vec<String> {
    let mut h = vec!["point".to_string(), "rep".into(), "run_id".into(), "seed".into()];
    h.extend(s.spec.vary.iter().map(|v| v.key.clone()));
    h.extend(figures(s.obstacles).iter().map(|f| f.to_string()));
    h
}

/// A finished run's row, by column.
pub fn row(s: &Sweep, job: &Job, sum: &Summary) -> Row {
    header(s).into_iter().zip(cells(s, job, sum)).collect()
}

fn cells(s: &Sweep, job: &Job, sum: &Summary) -> Vec<String> {
    let v = serde_json::to_value(sum).unwrap_or_default();
    let mut row = vec![job.point.clone(), job.rep.to_string(), job.run_id.clone(), job.seed.to_string()];
    row.extend(job.values.iter().cloned());
    for f in figures(s.obstacles) {
        row.push(match &v[f] {
            serde_json::Value::Null => String::new(),
            serde_json::Value::String(x) => x.clone(),
            serde_json::Value::Array(a) => a.len().to_string(),
            x => x.to_string(),
        });
    }
    row
}

static RESULTS_LOCK: Mutex<()> = Mutex::new(());

/// Appends a finished run's row (with the header when the file is new).
pub fn append(s: &Sweep, job: &Job, sum: &Summary) -> Result<(), csv::Error> {
    let _g = RESULTS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let path = s.dir.join("results.csv");
    let fresh = !path.exists();
    let f = std::fs::OpenOptions::new().create(true).append(true).open(&path)?;
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(f);
    if fresh {
        w.write_record(header(s))?;
    }
    w.write_record(cells(s, job, sum))?;
    w.flush()?;
    Ok(())
}

/// The rows of results.csv; none when it does not exist yet. A file with other columns
/// was written by another version of the sweep file, and is an error.
pub fn read(s: &Sweep) -> Result<Vec<Row>, CmdError> {
    read_at(s, &s.dir.join("results.csv"))
}

/// The rows of the sweep's results.csv at `path` (a shard's), as [`read`].
pub fn read_at(s: &Sweep, path: &Path) -> Result<Vec<Row>, CmdError> {
    if !path.exists() {
        return Ok(vec![]);
    }
    read_file(path, &header(s), &s.file)
}

/// Writes results.csv whole from `rows` (each of the sweep's columns), replacing the file
/// at once (a temporary file renamed into place).
pub fn write_all(s: &Sweep, rows: &[&Row]) -> Result<(), CmdError> {
    let _g = RESULTS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let path = s.dir.join("results.csv");
    let tmp = path.with_extension("csv.tmp");
    let head = header(s);
    let fail = |e: csv::Error| CmdError { message: format!("{}: {e}", tmp.display()), code: 1 };
    let mut w = csv::Writer::from_path(&tmp).map_err(fail)?;
    w.write_record(&head).map_err(fail)?;
    for r in rows {
        w.write_record(head.iter().map(|h| r.get(h).map_or("", String::as_str))).map_err(fail)?;
    }
    w.flush()?;
    drop(w);
    std::fs::rename(&tmp, &path)?;
    Ok(())
}

fn read_file(path: &Path, want: &[String], sweep_file: &Path) -> Result<Vec<Row>, CmdError> {
    let mut r = csv::ReaderBuilder::new().flexible(true).from_path(path).map_err(|e| input_err(path, e))?;
    let head: Vec<String> = r.headers().map_err(|e| input_err(path, e))?.iter().map(str::to_string).collect();
    if head.is_empty() || head == [""] {
        return Ok(vec![]);
    }
    if head != want {
        return Err(input_err(
            path,
            format!(
                "was written by a different version of {} (its columns differ); move it away or use another --out",
                sweep_file.display()
            ),
        ));
    }
    let mut rows = vec![];
    for rec in r.records() {
        let rec = rec.map_err(|e| input_err(path, e))?;
        rows.push(head.iter().cloned().zip(rec.iter().map(str::to_string)).collect());
    }
    Ok(rows)
}

/// The (point, rep) pairs already in results.csv.
pub fn done(s: &Sweep) -> Result<BTreeSet<(String, u64)>, CmdError> {
    Ok(read(s)?.into_iter().filter_map(|r| Some((r.get("point")?.clone(), r.get("rep")?.parse().ok()?))).collect())
}

/// A finite number in a row.
pub fn num(r: &Row, k: &str) -> Option<f64> {
    r.get(k).and_then(|v| v.parse::<f64>().ok()).filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quoted_newline_and_comma_survive_the_round_trip() {
        let dir = std::env::temp_dir().join(format!("decswarm-results-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("results.csv");
        let head = vec!["point".to_string(), "note".into()];
        let mut w = csv::Writer::from_path(&path).unwrap();
        w.write_record(&head).unwrap();
        w.write_record(["a=1", "two\nlines, \"quoted\""]).unwrap();
        w.flush().unwrap();
        let rows = read_file(&path, &head, Path::new("x.toml")).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0]["note"], "two\nlines, \"quoted\"");
        let other = vec!["point".to_string()];
        assert!(read_file(&path, &other, Path::new("x.toml")).is_err(), "other columns");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
