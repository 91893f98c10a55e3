//! The training stages of the paper (Fig. 7), as library functions the examples call.

pub mod finetune;
pub mod student;
pub mod teacher;

use std::path::Path;

/// Read a TOML config file into `T` (unknown fields are errors); the error names the file.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))
}
