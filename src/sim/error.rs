use std::path::PathBuf;

/// Errors of the simulation core; each names what it was about.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("cannot load MJCF {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error("MJCF file {0} does not exist")]
    MissingFile(PathBuf),
    #[error("the model has no {kind} named '{name}'")]
    UnknownName { kind: &'static str, name: String },
    #[error("offscreen rendering is not available: {0} (is Mesa EGL installed? run scripts/setup.sh)")]
    Gl(String),
    #[error("render size {width}x{height} exceeds the model's offscreen buffer {max_w}x{max_h} (raise <visual><global offwidth/offheight>)")]
    TooLarge { width: usize, height: usize, max_w: usize, max_h: usize },
    #[error("MuJoCo rejected the state: {0}")]
    BadState(String),
    #[error("state has {got} numbers, the model needs {expected}")]
    StateSize { got: usize, expected: usize },
    #[error("action has {got} numbers, the robot expects {expected}")]
    BadAction { expected: usize, got: usize },
    #[error("the simulation became unstable (NaN or huge values) at t={time:.3}s")]
    Unstable { time: f64 },
}
