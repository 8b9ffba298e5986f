//! Metric tables as CSV files (the `csv` crate): one row per serde struct,
//! its field names in declaration order as the header, `None` as an empty
//! cell. Reading matches cells to fields by the header, so files written
//! with another column order (older genflow wrote them alphabetically)
//! read back too. f64 cells are written in their shortest round-trip form,
//! so a resumed run rewrites its earlier rows digit for digit.

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::Path;

use super::write_atomic;

/// Writes `rows` to `path` atomically.
pub fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).with_context(|| format!("cannot write a row of {}", path.display()))?;
    }
    let bytes = w.into_inner().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    write_atomic(path, &bytes)
}

/// The rows of `path` (none when the file is missing); a row that does not
/// read as `T` is an error naming the file and the line, never skipped.
pub fn read_csv<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    if !path.exists() {
        return Ok(vec![]);
    }
    let mut r = csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    r.deserialize()
        .enumerate()
        .map(|(i, row)| row.with_context(|| format!("{}: line {} is not a row of this table", path.display(), i + 2)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Row {
        stage: String,
        step: usize,
        loss: f64,
        val: Option<f64>,
        done: bool,
    }

    #[test]
    fn rows_round_trip_and_old_column_orders_read_back() {
        let dir = std::env::temp_dir().join(format!("genflow-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.csv");
        let rows = vec![
            Row { stage: "vae".into(), step: 2, loss: 0.125, val: None, done: false },
            Row { stage: "joint".into(), step: 4, loss: 1.5e-3, val: Some(0.25), done: true },
        ];
        write_csv(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next().unwrap(), "stage,step,loss,val,done");
        assert_eq!(text.lines().nth(1).unwrap(), "vae,2,0.125,,false");
        assert_eq!(read_csv::<Row>(&path).unwrap(), rows);
        // Reading and writing again changes no digit.
        let awkward = vec![Row { stage: "decoder".into(), step: 4, loss: 0.47980114817619324, val: Some(1.0007036924362183), done: false }];
        write_csv(&path, &awkward).unwrap();
        let first = std::fs::read_to_string(&path).unwrap();
        write_csv(&path, &read_csv::<Row>(&path).unwrap()).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), first);
        // A file in alphabetical column order, as older genflow versions wrote.
        std::fs::write(&path, "done,loss,stage,step,val\nfalse,0.125,vae,2,\n").unwrap();
        assert_eq!(read_csv::<Row>(&path).unwrap(), rows[..1]);
        assert!(read_csv::<Row>(&dir.join("missing.csv")).unwrap().is_empty());
        // A damaged row is an error that names the file and the line.
        std::fs::write(&path, "stage,step,loss,val,done\nvae,2,0.125,,false\nvae,x,0.1,,true\n").unwrap();
        let err = format!("{:#}", read_csv::<Row>(&path).unwrap_err());
        assert!(err.contains("m.csv") && err.contains("line 3"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
