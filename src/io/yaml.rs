//! YAML files (configs, initial conditions) into serde structs.

use anyhow::{anyhow, Result};
use serde::de::DeserializeOwned;

/// Parses YAML into `T`; errors carry the file name and the key path.
pub fn parse_yaml<T: DeserializeOwned>(text: &str, file: &str) -> Result<T> {
    serde_saphyr::from_str::<T>(text).map_err(|e| anyhow!("{file}: {}", e.to_string().trim_start_matches("error: ")))
}
