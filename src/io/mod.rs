//! Files and reporting: run folders, atomic writes, multi-file checkpoints, metric CSV tables, numpy `.npy`/`.npz` arrays, animated GIFs.

mod atomic;
mod commit;
mod csv;
mod gif;
mod json;
mod npz;
mod plot;
mod report;
mod run_dir;
mod yaml;

pub use atomic::{write_atomic, write_png, AtomicFile};
pub use commit::{recover, Commit};
pub use csv::{read_csv, write_csv};
pub use gif::write_gif;
pub use json::read_json;
pub use plot::{grid_plot, line_plot, Plot, Series};
pub use report::{progress_bar, Console, Report, Silent};
pub use run_dir::{read_run_config, read_run_state, write_state, RunDir, SavedRun, CONFIG_FILE, STATE_FILE};
pub use npz::{read_npy_f64, write_npy_f64, Npz, NpzReader};
pub use yaml::parse_yaml;
