//! Metric tables as CSV files: one row per serde struct, its field names
//! (in alphabetical order) as the header. Strings are written bare, `None`
//! as an empty cell; reading matches cells to fields by the header, so
//! files written with another column order read back too.

use anyhow::{Context, Result};
use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;

use super::write_atomic;

fn cell(v: &Value) -> String {
    match v {
        Value::Null => String::new(),
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// A cell back to a value. Numbers go through Rust's own parsers, which
/// round-trip every f64 exactly (serde_json's default one can miss the
/// last digit, and a resumed run would rewrite its earlier rows).
fn parse(text: &str) -> Value {
    match text {
        "" | "null" => Value::Null,
        "true" => Value::Bool(true),
        "false" => Value::Bool(false),
        _ if text.starts_with('"') => serde_json::from_str(text).unwrap_or_else(|_| Value::String(text.to_string())),
        _ => {
            if let Ok(u) = text.parse::<u64>() {
                Value::from(u)
            } else if let Ok(i) = text.parse::<i64>() {
                Value::from(i)
            } else if let Some(n) = text.parse::<f64>().ok().and_then(serde_json::Number::from_f64) {
                Value::Number(n)
            } else {
                Value::String(text.to_string())
            }
        }
    }
}

/// Writes `rows` to `path` atomically.
pub fn write_csv<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut text = String::new();
    for (i, r) in rows.iter().enumerate() {
        let v = serde_json::to_value(r)?;
        let obj = v.as_object().context("a CSV row is a struct")?;
        if i == 0 {
            text.push_str(&obj.keys().cloned().collect::<Vec<_>>().join(","));
            text.push('\n');
        }
        text.push_str(&obj.values().map(cell).collect::<Vec<_>>().join(","));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// The rows of `path` that parse as `T` (none when the file is missing).
pub fn read_csv<T: DeserializeOwned>(path: &Path) -> Vec<T> {
    let Ok(text) = std::fs::read_to_string(path) else { return vec![] };
    let mut lines = text.lines();
    let Some(header) = lines.next() else { return vec![] };
    let keys: Vec<&str> = header.split(',').collect();
    lines
        .filter_map(|l| {
            let obj: serde_json::Map<String, Value> = keys.iter().zip(l.split(',')).map(|(k, v)| (k.to_string(), parse(v))).collect();
            serde_json::from_value(Value::Object(obj)).ok()
        })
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
        assert_eq!(text.lines().next().unwrap(), "done,loss,stage,step,val");
        assert_eq!(text.lines().nth(1).unwrap(), "false,0.125,vae,2,");
        assert_eq!(read_csv::<Row>(&path), rows);
        // Reading and writing again changes no digit.
        let awkward = vec![Row { stage: "decoder".into(), step: 4, loss: 0.47980114817619324, val: Some(1.0007036924362183), done: false }];
        write_csv(&path, &awkward).unwrap();
        let first = std::fs::read_to_string(&path).unwrap();
        write_csv(&path, &read_csv::<Row>(&path)).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), first);
        // A file written in the declared order, as older genflow versions did.
        std::fs::write(&path, "stage,step,loss,val,done\nvae,2,0.125,,false\n").unwrap();
        assert_eq!(read_csv::<Row>(&path), rows[..1]);
        assert!(read_csv::<Row>(&dir.join("missing.csv")).is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }
}
