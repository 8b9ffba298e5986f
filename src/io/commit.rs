//! A checkpoint of several files that a kill leaves wholly old or wholly
//! new. Each file is atomic on its own, but a trainer's checkpoint is
//! weights, optimiser state, replay, tables and the state that says which
//! step they belong to: a kill between two of them would pair new weights
//! with an old step. So the files are written into a staging folder, a
//! list of them is written atomically (the commit point), and only then
//! are they moved into place. [`recover`], run before a resume reads
//! anything, finishes the moves of a committed checkpoint and drops an
//! uncommitted one.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

const STAGING: &str = ".checkpoint.next";
const LIST: &str = ".checkpoint.commit.json";

/// A checkpoint being written into `dir`.
pub struct Commit {
    dir: PathBuf,
    staging: PathBuf,
}

impl Commit {
    /// Starts a checkpoint of `dir` (after finishing or dropping an earlier one).
    pub fn begin(dir: &Path) -> Result<Self> {
        recover(dir)?;
        let staging = dir.join(STAGING);
        std::fs::create_dir_all(&staging).with_context(|| format!("cannot create {}", staging.display()))?;
        Ok(Self { dir: dir.to_path_buf(), staging })
    }

    /// The folder to write the checkpoint's files into, under the names
    /// (and subfolders) they are to have in `dir`.
    pub fn staging(&self) -> &Path {
        &self.staging
    }

    /// Commits the staged files and moves them into `dir`.
    pub fn finish(self) -> Result<()> {
        let mut names = Vec::new();
        list(&self.staging, Path::new(""), &mut names)?;
        names.sort();
        let text = serde_json::to_string_pretty(&names)?;
        super::write_atomic(self.dir.join(LIST), text.as_bytes())?;
        move_into_place(&self.dir, &names)
    }
}

/// Finishes a checkpoint of `dir` that was committed but not wholly moved
/// into place, and removes the staging of one that was not committed.
pub fn recover(dir: &Path) -> Result<()> {
    let list_path = dir.join(LIST);
    if list_path.exists() {
        let text = std::fs::read_to_string(&list_path).with_context(|| format!("cannot read {}", list_path.display()))?;
        let names: Vec<String> = serde_json::from_str(&text).with_context(|| format!("{}: not a checkpoint list", list_path.display()))?;
        return move_into_place(dir, &names);
    }
    let staging = dir.join(STAGING);
    if staging.exists() {
        std::fs::remove_dir_all(&staging).with_context(|| format!("cannot remove the unfinished checkpoint {}", staging.display()))?;
    }
    Ok(())
}

fn move_into_place(dir: &Path, names: &[String]) -> Result<()> {
    let staging = dir.join(STAGING);
    for name in names {
        let (from, to) = (staging.join(name), dir.join(name));
        // Moved already by an earlier, interrupted pass.
        if !from.exists() {
            continue;
        }
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
        }
        std::fs::rename(&from, &to).with_context(|| format!("cannot move {} to {}", from.display(), to.display()))?;
    }
    // A kill between removing the staging folder and the list leaves the list alone.
    if staging.exists() {
        std::fs::remove_dir_all(&staging).with_context(|| format!("cannot remove {}", staging.display()))?;
    }
    std::fs::remove_file(dir.join(LIST)).with_context(|| format!("cannot remove {}", dir.join(LIST).display()))
}

fn list(root: &Path, rel: &Path, out: &mut Vec<String>) -> Result<()> {
    let here = root.join(rel);
    for entry in std::fs::read_dir(&here).with_context(|| format!("cannot list {}", here.display()))? {
        let entry = entry?;
        let name = rel.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            list(root, &name, out)?;
        } else {
            out.push(name.to_string_lossy().into_owned());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("genflow-commit-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_committed_checkpoint_lands_whole_and_an_uncommitted_one_not_at_all() {
        let dir = temp("whole");
        std::fs::write(dir.join("a"), "old a").unwrap();
        std::fs::write(dir.join("state"), "old").unwrap();
        let c = Commit::begin(&dir).unwrap();
        std::fs::write(c.staging().join("a"), "new a").unwrap();
        std::fs::create_dir_all(c.staging().join("best")).unwrap();
        std::fs::write(c.staging().join("best/b"), "new b").unwrap();
        std::fs::write(c.staging().join("state"), "new").unwrap();
        c.finish().unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("a")).unwrap(), "new a");
        assert_eq!(std::fs::read_to_string(dir.join("best/b")).unwrap(), "new b");
        assert_eq!(std::fs::read_to_string(dir.join("state")).unwrap(), "new");
        assert!(!dir.join(STAGING).exists() && !dir.join(LIST).exists());

        // Killed before the commit: the old files stay, the staging goes.
        let c = Commit::begin(&dir).unwrap();
        std::fs::write(c.staging().join("a"), "newer a").unwrap();
        drop(c);
        recover(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("a")).unwrap(), "new a");
        assert!(!dir.join(STAGING).exists());

        // Killed after the commit, one file moved: recovery moves the rest.
        let c = Commit::begin(&dir).unwrap();
        std::fs::write(c.staging().join("a"), "third a").unwrap();
        std::fs::write(c.staging().join("state"), "third").unwrap();
        std::fs::write(dir.join(LIST), r#"["a", "state"]"#).unwrap();
        std::fs::rename(c.staging().join("a"), dir.join("a")).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("state")).unwrap(), "new");
        recover(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("a")).unwrap(), "third a");
        assert_eq!(std::fs::read_to_string(dir.join("state")).unwrap(), "third");
        assert!(!dir.join(STAGING).exists() && !dir.join(LIST).exists());

        // Killed after every file moved and the staging removed, the list
        // still there: recovery only removes the list.
        std::fs::write(dir.join(LIST), r#"["a", "state"]"#).unwrap();
        recover(&dir).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("state")).unwrap(), "third");
        assert!(!dir.join(STAGING).exists() && !dir.join(LIST).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
