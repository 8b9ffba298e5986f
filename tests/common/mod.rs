//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The tensors of a SafeTensors file by name, as raw bytes (the header's
/// metadata left out).
#[allow(dead_code)]
pub fn tensors(path: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    header
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.as_str() != "__metadata__")
        .map(|(k, v)| {
            let o = v["data_offsets"].as_array().unwrap();
            let (a, b) = (o[0].as_u64().unwrap() as usize, o[1].as_u64().unwrap() as usize);
            (k.clone(), data[a..b].to_vec())
        })
        .collect()
}

/// The lines of a CSV file with the named column left out (a throughput
/// column, the one thing a resumed run may not repeat).
#[allow(dead_code)]
pub fn csv_without(path: &Path, column: &str) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let header: Vec<&str> = text.lines().next().unwrap_or_default().split(',').collect();
    let skip = header.iter().position(|&h| h == column);
    text.lines().map(|l| l.split(',').enumerate().filter(|(i, _)| Some(*i) != skip).map(|(_, v)| v).collect::<Vec<_>>().join(",")).collect()
}

/// Asserts that file `name` has the same bytes in folders `a` and `b`.
#[allow(dead_code)]
pub fn same_file(a: &Path, b: &Path, name: &str) {
    let read = |d: &Path| std::fs::read(d.join(name)).unwrap_or_else(|e| panic!("{}: {e}", d.join(name).display()));
    assert!(read(a) == read(b), "{name} differs between {} and {}", a.display(), b.display());
}

/// Runs the genflow binary with `args`.
#[allow(dead_code)]
pub fn genflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_genflow")).args(args).output().expect("genflow runs")
}

/// Runs genflow, asserts success and returns its stdout.
#[allow(dead_code)]
pub fn ok(args: &[&str]) -> String {
    let out = genflow(args);
    assert!(out.status.success(), "genflow {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs genflow, asserts failure and returns its stderr.
#[allow(dead_code)]
pub fn fails(args: &[&str]) -> String {
    let out = genflow(args);
    assert!(!out.status.success(), "genflow {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

/// A new, empty folder of its own under the system's temporary folder,
/// named after the test (`tempfile` picks a unique name); the test removes
/// it when it is done, so a failing test leaves its files to look at.
#[allow(dead_code)]
pub fn scratch(name: &str) -> PathBuf {
    tempfile::Builder::new().prefix(&format!("genflow-{name}-")).tempdir().expect("a temporary folder").keep()
}
