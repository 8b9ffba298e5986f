//! Files and reporting: atomic writes, multi-file checkpoints, metric CSV tables, numpy `.npy`/`.npz` arrays, animated GIFs.

mod atomic;
mod commit;
mod csv;
mod gif;
mod json;
mod npz;
mod plot;
mod report;

pub use atomic::{write_atomic, write_png, AtomicFile};
pub use commit::{recover, Commit};
pub use csv::{read_csv, write_csv};
pub use gif::write_gif;
pub use json::read_json;
pub use plot::{grid_plot, line_plot, Plot, Series};
pub use report::{progress_bar, Console, Report, Silent};
pub use npz::{read_npy_f64, write_npy_f64, Npz, NpzReader};
