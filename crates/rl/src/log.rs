//! Run-directory logging: the config dump, a CSV of scalars, TensorBoard event files, and (with the
//! `progress` feature) an indicatif progress bar.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::io;
use crate::tensorboard::EventWriter;
use crate::{Error, Result};

macro_rules! iteration_log {
    ($($(#[$doc:meta])* $field:ident => $tb:literal,)*) => {
        /// The scalars of one iteration (all f64 so that a CSV row reads back exactly).
        #[derive(Clone, Debug, Default, PartialEq)]
        pub struct IterationLog {
            $($(#[$doc])* pub $field: f64,)*
        }

        impl IterationLog {
            /// Column names, in CSV order.
            pub const COLUMNS: &'static [&'static str] = &[$(stringify!($field)),*];
            /// TensorBoard tags, in CSV order (rsl_rl's names where it has one).
            pub const TAGS: &'static [&'static str] = &[$($tb),*];

            /// The values, in CSV order.
            pub fn values(&self) -> Vec<f64> {
                vec![$(self.$field),*]
            }

            /// Rebuild from [`IterationLog::values`].
            pub fn from_values(v: &[f64]) -> Option<Self> {
                let mut it = v.iter().copied();
                let s = Self { $($field: it.next()?,)* };
                it.next().is_none().then_some(s)
            }
        }
    };
}

iteration_log! {
    /// Iterations completed.
    iteration => "Train/iteration",
    /// Env steps taken (all envs).
    global_step => "Train/global_step",
    /// Mean return of the last `episode_window` completed episodes (NaN before the first).
    mean_return => "Train/mean_reward",
    /// Mean length of those episodes.
    mean_episode_length => "Train/mean_episode_length",
    /// Episodes completed.
    episodes => "Train/episodes",
    /// Of the episodes that ended in this rollout, the share that ended in a termination (a fall)
    /// rather than a time-out (NaN if none ended).
    termination_share => "Train/termination_share",
    /// Mean reward per step of this rollout.
    mean_step_reward => "Train/mean_step_reward",
    /// Mean value loss.
    value_loss => "Loss/value_function",
    /// Mean surrogate loss.
    surrogate_loss => "Loss/surrogate",
    /// Mean entropy.
    entropy => "Loss/entropy",
    /// Mean KL.
    kl => "Loss/kl",
    /// KL of the first minibatch before any step (≈ 0 unless collection and update disagree).
    kl_first => "Loss/kl_first_minibatch",
    /// Learning rate after the update.
    learning_rate => "Loss/learning_rate",
    /// Mean gradient norm before clipping.
    grad_norm => "Loss/grad_norm",
    /// Mean policy standard deviation in the rollout.
    action_std => "Policy/mean_noise_std",
    /// Minibatch updates skipped (non-finite loss or gradient).
    skipped_updates => "Guards/skipped_updates",
    /// Envs quarantined for non-finite observations or rewards.
    nonfinite_envs => "Guards/nonfinite_envs",
    /// Seconds spent collecting (env steps, policy inference and bookkeeping).
    collect_s => "Perf/collection_time",
    /// Of `collect_s`, seconds inside [`crate::env::VecEnv::step`].
    env_s => "Perf/env_time",
    /// Of `collect_s`, seconds of policy inference (normalisation, forward pass, sampling).
    inference_s => "Perf/inference_time",
    /// Seconds spent updating.
    update_s => "Perf/learning_time",
    /// Env steps per second over collection and update.
    steps_per_s => "Perf/total_fps",
}

impl IterationLog {
    /// Whether two logs agree on every metric except the wall-clock ones (`collect_s`, `env_s`,
    /// `inference_s`, `update_s`, `steps_per_s`), bit-for-bit (NaN equals NaN).
    pub fn same_metrics(&self, other: &Self) -> bool {
        let (a, b) = (self.values(), other.values());
        let n = a.len() - 5;
        a[..n]
            .iter()
            .zip(&b[..n])
            .all(|(x, y)| x.to_bits() == y.to_bits())
    }
}

/// The rows of a `metrics.csv`, its columns matched by the names in its first line: a file written
/// before a column existed (e.g. `termination_share`) reads with NaN there. A column this version
/// does not know, a missing `iteration` or `global_step`, or a row that does not parse is an error
/// naming it.
fn read_metrics(text: &str) -> std::result::Result<Vec<IterationLog>, String> {
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    if let Some(c) = header.iter().find(|c| !IterationLog::COLUMNS.contains(c)) {
        return Err(format!("column {c:?} of line 1 is not a metric"));
    }
    let at: Vec<Option<usize>> = IterationLog::COLUMNS
        .iter()
        .map(|c| header.iter().position(|h| h == c))
        .collect();
    for c in ["iteration", "global_step"] {
        if !header.contains(&c) {
            return Err(format!("line 1 has no {c:?} column"));
        }
    }
    lines
        .enumerate()
        .map(|(k, line)| {
            let f: Vec<f64> = line
                .split(',')
                .map(|x| x.parse().ok())
                .collect::<Option<_>>()
                .filter(|f: &Vec<f64>| f.len() == header.len())
                .ok_or_else(|| format!("line {} is not a metrics row", k + 2))?;
            let v: Vec<f64> = at.iter().map(|i| i.map_or(f64::NAN, |i| f[i])).collect();
            Ok(IterationLog::from_values(&v).expect("one value per column"))
        })
        .collect()
}

/// The open logs of a run directory.
pub struct RunLog {
    dir: PathBuf,
    csv: std::fs::File,
    tb: EventWriter,
    history: Vec<IterationLog>,
}

impl RunLog {
    /// Open `dir`: write `config.toml`, keep the rows of `metrics.csv` up to `iteration` (rewriting it)
    /// and start a new TensorBoard event file under `dir/tensorboard`.
    pub fn open(dir: &Path, config: &str, iteration: usize) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        wary_nn::checkpoint::write_atomic(&dir.join("config.toml"), config.as_bytes())?;
        let csv_path = dir.join("metrics.csv");
        let mut history = Vec::new();
        if let Ok(text) = std::fs::read_to_string(&csv_path) {
            for log in read_metrics(&text).map_err(|reason| Error::Checkpoint {
                path: csv_path.clone(),
                reason,
            })? {
                if log.iteration as usize <= iteration {
                    history.push(log);
                }
            }
        }
        let mut text = IterationLog::COLUMNS.join(",");
        text.push('\n');
        for h in &history {
            text.push_str(&csv_row(h));
        }
        wary_nn::checkpoint::write_atomic(&csv_path, text.as_bytes())?;
        let csv = std::fs::OpenOptions::new()
            .append(true)
            .open(&csv_path)
            .map_err(io(&csv_path))?;
        let tb = EventWriter::create(&dir.join("tensorboard"))?;
        Ok(Self {
            dir: dir.into(),
            csv,
            tb,
            history,
        })
    }

    /// The run directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Rows read back from `metrics.csv` when opened.
    pub fn history(&self) -> &[IterationLog] {
        &self.history
    }

    /// Append one iteration to the CSV and the event file.
    pub fn write(&mut self, log: &IterationLog) -> Result<()> {
        let path = self.dir.join("metrics.csv");
        self.csv
            .write_all(csv_row(log).as_bytes())
            .map_err(io(&path))?;
        self.csv.flush().map_err(io(&path))?;
        let vals = log.values();
        let scalars: Vec<(&str, f32)> = IterationLog::TAGS
            .iter()
            .copied()
            .zip(vals.iter().map(|&v| v as f32))
            .filter(|(_, v)| v.is_finite())
            .collect();
        self.tb.scalars(log.global_step as i64, &scalars)
    }
}

fn csv_row(log: &IterationLog) -> String {
    let mut s = log
        .values()
        .iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    s
}

/// A progress bar over iterations `from..until` (on stderr; hidden when it is not a terminal).
#[cfg(feature = "progress")]
pub fn progress_bar(from: usize, until: usize) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(until as u64);
    bar.set_position(from as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] it {pos}/{len} | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

/// Show an iteration's mean return and steps/s on the bar.
#[cfg(feature = "progress")]
pub fn progress_update(bar: &indicatif::ProgressBar, log: &IterationLog) {
    bar.set_position(log.iteration as u64);
    bar.set_message(format!(
        "return {:.1} | {:.0} steps/s | {} steps",
        log.mean_return, log.steps_per_s, log.global_step
    ));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_metrics_file_without_a_newer_column_reads_with_nan_there() {
        let cols: Vec<&str> = IterationLog::COLUMNS
            .iter()
            .copied()
            .filter(|&c| c != "termination_share")
            .collect();
        let row: Vec<String> = (0..cols.len())
            .map(|k| format!("{}", k as f64 + 0.5))
            .collect();
        let text = format!("{}\n{}\n", cols.join(","), row.join(","));
        let logs = read_metrics(&text).unwrap();
        assert_eq!(logs.len(), 1);
        let l = &logs[0];
        assert!(l.termination_share.is_nan());
        assert_eq!((l.iteration, l.global_step, l.mean_return), (0.5, 1.5, 2.5));
        assert_eq!(l.mean_step_reward, 5.5);
        assert_eq!(l.steps_per_s, cols.len() as f64 - 0.5);
        // Today's layout round-trips.
        let now = format!("{}\n{}", IterationLog::COLUMNS.join(","), csv_row(l));
        assert!(read_metrics(&now).unwrap()[0].same_metrics(l));
    }

    #[test]
    fn a_bad_metrics_file_names_the_column_or_the_line() {
        let err = read_metrics("iteration,global_step,speed\n1,2,3\n").unwrap_err();
        assert!(err.contains("\"speed\""), "{err}");
        let err = read_metrics("global_step,kl\n1,2\n").unwrap_err();
        assert!(err.contains("\"iteration\""), "{err}");
        let err = read_metrics("iteration,global_step\n1,2\n3\n").unwrap_err();
        assert!(err.contains("line 3"), "{err}");
        let err = read_metrics("iteration,global_step\n1,x\n").unwrap_err();
        assert!(err.contains("line 2"), "{err}");
    }
}
