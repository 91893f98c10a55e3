//! The command-line convention every example follows.
//!
//! Each example takes `--out DIR` (default `runs/<example>`) and `--seed N` (default 0), writes all of its
//! artifacts (PNG, JSON, CSV, checkpoints) into `DIR`, and ends with one summary line on stdout. Flatten
//! [`RunArgs`] into the example's own `clap` parser to get both flags.

use std::path::{Path, PathBuf};

/// The `--out` / `--seed` flags shared by every example.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Directory for the artifacts of this run (default: runs/EXAMPLE, the example name).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seed of every random stream in the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl RunArgs {
    /// The output directory, `runs/<example>` unless `--out` was given, created if missing.
    pub fn out_dir(&self, example: &str) -> anyhow::Result<PathBuf> {
        let dir = self
            .out
            .clone()
            .unwrap_or_else(|| Path::new("runs").join(example));
        std::fs::create_dir_all(&dir).map_err(|e| {
            anyhow::anyhow!("cannot create output directory {}: {e}", dir.display())
        })?;
        Ok(dir)
    }
}

/// `path` if it is a file, else an error naming it and the `command` that produces it.
pub fn require_file(path: &Path, command: &str) -> anyhow::Result<PathBuf> {
    anyhow::ensure!(
        path.is_file(),
        "{} not found: produce it with `{command}` (or pass another directory)",
        path.display()
    );
    Ok(path.to_path_buf())
}

/// Write `value` as pretty JSON to `path`, atomically (temp file, then rename).
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    write_atomic(path, text.as_bytes())
}

/// Write `bytes` to `path` through a temporary file in the same directory and a rename, so a crash never
/// leaves a half-written file behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        anyhow::anyhow!("cannot rename {} to {}: {e}", tmp.display(), path.display())
    })?;
    Ok(())
}

/// CPU seconds this process has used so far, all threads.
///
/// Sums the nanosecond run times of the live threads (`/proc/self/task/*/schedstat`); where that is
/// unavailable, falls back to user + system ticks from `/proc/self/stat` (10 ms resolution, exited
/// threads included), and 0 off Linux. Rates per CPU-second hold on a busy machine, where wall time
/// mostly measures waiting for a core.
pub fn process_cpu_seconds() -> f64 {
    let from_tasks = std::fs::read_dir("/proc/self/task").ok().map(|dir| {
        dir.filter_map(|e| e.ok())
            .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
            .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
            .sum::<u64>()
    });
    if let Some(ns) = from_tasks.filter(|&ns| ns > 0) {
        return ns as f64 * 1e-9;
    }
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    ticks / 100.0
}
