//! `decswarm plot RUN_DIR`: one run's trajectories, pairwise distances and errors, drawn
//! from its output files into RUN_DIR/figures/ (PNG and SVG).

use std::path::PathBuf;

use super::CmdError;

#[derive(clap::Args)]
pub struct Args {
    /// A directory `decswarm run` wrote.
    run_dir: PathBuf,
}

pub fn run(args: Args) -> Result<(), CmdError> {
    if !args.run_dir.join("scenario.toml").is_file() {
        return Err(CmdError::input(format!("{}: not a run directory (no scenario.toml)", args.run_dir.display())));
    }
    let files = super::figures::plot_run(&args.run_dir).map_err(|e| CmdError { message: format!("{e:#}"), code: 1 })?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
