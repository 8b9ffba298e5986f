//! One layout for every command that writes a run it can resume
//! (`collect`, `train-flow`, `train-tracker`, `train-rl`): the config the
//! run was started with in `config.json`, its progress in `state.json`,
//! checkpoints committed whole ([`super::Commit`]).
//!
//! A folder that holds `config.json` is a run: started again with the
//! same config it resumes, with another it is refused before anything is
//! written. A folder that holds other files is never written into, so a
//! typo in `--out` cannot mix a run into unrelated files.

use anyhow::{bail, Context, Result};
use serde::{de::DeserializeOwned, Serialize};
use std::path::{Path, PathBuf};

pub const CONFIG_FILE: &str = "config.json";
pub const STATE_FILE: &str = "state.json";
/// Where runs made before the one layout kept their config; read, never written.
const LEGACY_CONFIG_FILES: [&str; 3] = ["flow_config.json", "tracker_config.json", "collect.json"];

/// A run folder opened for writing.
pub struct RunDir {
    path: PathBuf,
    command: &'static str,
    resumed: bool,
}

impl RunDir {
    /// Opens `path` for a run of `command` with `config`. A checkpoint a
    /// kill interrupted is finished (or dropped) first. Where the folder
    /// holds a run, its saved config must be `same` as `config`. Nothing is
    /// created: [`RunDir::create`] does that once the inputs are checked.
    pub fn open<C: DeserializeOwned>(path: &Path, command: &'static str, config: &C, same: impl Fn(&C, &C) -> bool) -> Result<Self> {
        super::recover(path)?;
        let resumed = match config_path(path) {
            Some(saved) => {
                let old: C = super::read_json(&saved, &format!("{command} config"))?;
                if !same(&old, config) {
                    bail!("{} holds a {command} run with another config; use a new --out folder (or delete it)", path.display());
                }
                true
            }
            None => {
                let other = std::fs::read_dir(path).ok().and_then(|mut d| d.next()).and_then(|e| e.ok());
                if let Some(e) = other {
                    bail!("--out {} already holds {} and is not a {command} run (no {CONFIG_FILE}); use a new or empty folder", path.display(), e.file_name().to_string_lossy());
                }
                false
            }
        };
        Ok(Self { path: path.to_path_buf(), command, resumed })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the folder held this run already.
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// The saved progress, when a checkpoint has been written.
    pub fn state<S: DeserializeOwned>(&self) -> Result<Option<S>> {
        let path = self.path.join(STATE_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        super::read_json(&path, &format!("{} state", self.command)).map(Some)
    }

    /// Creates the folder with its config (a resumed run keeps the one it has).
    pub fn create<C: Serialize>(&self, config: &C) -> Result<()> {
        if self.resumed {
            return Ok(());
        }
        std::fs::create_dir_all(&self.path).with_context(|| format!("cannot create {}", self.path.display()))?;
        super::write_atomic(self.path.join(CONFIG_FILE), serde_json::to_string_pretty(config)?.as_bytes())
    }

    /// Starts a checkpoint: its files go into the commit's staging folder.
    pub fn checkpoint(&self) -> Result<super::Commit> {
        super::Commit::begin(&self.path)
    }

    /// The error that stops a run where `what` happened (a loss or a weight
    /// became non-finite), naming the step and the last good checkpoint.
    pub fn non_finite(&self, what: &str, at: &str) -> anyhow::Error {
        anyhow::anyhow!("{}: {what} at {at}; stopped. The last good checkpoint is in {}", self.command, self.path.display())
    }
}

/// Writes `state` as `state.json` into `dir` (a run folder or a checkpoint's staging folder).
pub fn write_state<S: Serialize>(dir: &Path, state: &S) -> Result<()> {
    super::write_atomic(dir.join(STATE_FILE), serde_json::to_string_pretty(state)?.as_bytes())
}

/// The config of the `command` run in `dir`, for the commands that read a run.
pub fn read_run_config<C: DeserializeOwned>(dir: &Path, command: &str) -> Result<C> {
    let Some(path) = config_path(dir) else { bail!("{} is not a {command} run (no {CONFIG_FILE})", dir.display()) };
    super::read_json(&path, &format!("{command} config"))
}

/// The progress of the `command` run in `dir`, for the commands that read a run.
pub fn read_run_state<S: DeserializeOwned>(dir: &Path, command: &str) -> Result<S> {
    let path = dir.join(STATE_FILE);
    if !path.is_file() {
        bail!("{} is not a {command} run, or has no checkpoint yet (no {STATE_FILE})", dir.display());
    }
    super::read_json(&path, &format!("{command} state"))
}

/// A run read back from its folder (to evaluate, sample or resume from): the
/// folder, the config it was started with and its last saved progress.
pub struct SavedRun<C, S> {
    pub dir: PathBuf,
    pub config: C,
    pub state: S,
}

impl<C: DeserializeOwned, S: DeserializeOwned> SavedRun<C, S> {
    pub fn read(dir: &Path, command: &str) -> Result<Self> {
        let state = read_run_state(dir, command)?;
        Ok(Self { dir: dir.to_path_buf(), config: read_run_config(dir, command)?, state })
    }
}

fn config_path(dir: &Path) -> Option<PathBuf> {
    std::iter::once(CONFIG_FILE).chain(LEGACY_CONFIG_FILES).map(|f| dir.join(f)).find(|p| p.is_file())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_resumes_with_its_config_and_refuses_another_or_a_foreign_folder() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        let eq = |a: &u32, b: &u32| a == b;
        let run = RunDir::open(&dir, "train-x", &7u32, eq).unwrap();
        assert!(!run.resumed() && !dir.exists(), "opening creates nothing");
        run.create(&7u32).unwrap();
        assert_eq!(run.state::<u32>().unwrap(), None);
        write_state(&dir, &3u32).unwrap();
        let again = RunDir::open(&dir, "train-x", &7u32, eq).unwrap();
        assert!(again.resumed());
        assert_eq!(again.state::<u32>().unwrap(), Some(3));
        let err = RunDir::open(&dir, "train-x", &8u32, eq).err().unwrap().to_string();
        assert!(err.contains("another config") && err.contains("train-x"), "{err}");
        let foreign = tmp.path().join("notes");
        std::fs::create_dir_all(&foreign).unwrap();
        std::fs::write(foreign.join("notes.txt"), "x").unwrap();
        let err = RunDir::open(&foreign, "train-x", &7u32, eq).err().unwrap().to_string();
        assert!(err.contains("notes.txt") && err.contains("not a train-x run"), "{err}");
        assert_eq!(read_run_config::<u32>(&dir, "train-x").unwrap(), 7);
        assert_eq!(read_run_state::<u32>(&dir, "train-x").unwrap(), 3);
    }

    #[test]
    fn a_run_saved_under_a_legacy_config_name_still_reads_and_resumes() {
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("flow_config.json"), "5").unwrap();
        assert_eq!(read_run_config::<u32>(tmp.path(), "train-flow").unwrap(), 5);
        let run = RunDir::open(tmp.path(), "train-flow", &5u32, |a, b| a == b).unwrap();
        assert!(run.resumed());
        run.create(&5u32).unwrap();
        assert!(!tmp.path().join(CONFIG_FILE).exists(), "a resumed run keeps the config file it has");
    }
}
