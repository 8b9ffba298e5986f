//! The subcommands' work, called by the CLI in `main.rs`. Each prints a
//! human summary, or one JSON object with `json = true`.

pub mod bench;
pub mod collect;
pub mod envs;
pub mod flow;
pub mod pipeline;
pub mod render;
pub mod rl;
pub mod tracker;
pub mod train;

use anyhow::Result;
use indicatif::ProgressBar;
use serde::Serialize;

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    crate::io::progress_bar(len, what)
}

/// How a command reports while it works: `Silent` when it prints JSON
/// (stdout holds one object), else bars and lines on stderr.
pub fn report_for(json: bool) -> &'static dyn crate::io::Report {
    if json {
        &crate::io::Silent
    } else {
        &crate::io::Console
    }
}

/// Prints `summary` as JSON, or the human text.
pub fn emit<T: Serialize>(summary: &T, json: bool, human: impl FnOnce(&T) -> String) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(summary)?);
    } else {
        println!("{}", human(summary));
    }
    Ok(())
}
