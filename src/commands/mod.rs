//! The subcommands' work, called by the CLI in `main.rs`. Each prints a
//! human summary, or one JSON object with `json = true`.

pub mod bench;
pub mod envs;
pub mod flow;
pub mod pipeline;
pub mod render;
pub mod rl;
pub mod tracker;
pub mod train;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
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
