//! How long jobs tell a person how they are doing: progress bars and news
//! lines on stderr, or nothing (when the command prints JSON, or in tests).
//! Library code takes a `&dyn Report` and never decides this itself.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

pub trait Report: Sync {
    /// A progress bar of `len` steps labelled `what`.
    fn bar(&self, len: u64, what: &str) -> ProgressBar;
    /// A line of news (an evaluation, a validation row), printed above `bar`.
    fn line(&self, bar: &ProgressBar, text: &str);
}

/// Bars and lines on stderr (bars hidden when stderr is not a terminal).
pub struct Console;

/// Neither bars nor lines.
pub struct Silent;

impl Report for Console {
    fn bar(&self, len: u64, what: &str) -> ProgressBar {
        progress_bar(len, what)
    }

    fn line(&self, bar: &ProgressBar, text: &str) {
        if bar.is_hidden() {
            eprintln!("{text}");
        } else {
            bar.println(text);
        }
    }
}

impl Report for Silent {
    fn bar(&self, len: u64, what: &str) -> ProgressBar {
        let bar = progress_bar(len, what);
        bar.set_draw_target(ProgressDrawTarget::hidden());
        bar
    }

    fn line(&self, _bar: &ProgressBar, _text: &str) {}
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(ProgressStyle::with_template("{msg:>12} [{bar:30}] {pos}/{len} {per_sec} eta {eta}").expect("valid template").progress_chars("=> "));
    bar.set_message(what.to_string());
    bar
}
