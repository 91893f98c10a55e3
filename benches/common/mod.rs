//! Shared by the benches: criterion measured in CPU time of the benchmarking thread.
//!
//! This machine kind is a shared VM: under other tenants' load the hypervisor takes the core away
//! (the `steal` column of `/proc/stat`; over 60% at times), and wall time then mostly measures the
//! wait for it. The thread's own CPU time (Linux `/proc/thread-self/schedstat`, which advances at
//! scheduler ticks, hence flat sampling with long samples) leaves that wait out. The PyTorch peers in
//! `benches/anchors/` report the same clock (`time.thread_time`).

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, SamplingMode};

/// CPU time of the calling thread in ns (Linux), `None` elsewhere.
pub fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// A criterion measurement: CPU time of the benchmarking thread (ns), formatted like wall time.
pub struct ThreadCpu {
    wall: WallTime,
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns().unwrap_or(0)
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns().unwrap_or(0).saturating_sub(start)
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        self.wall.formatter()
    }
}

/// criterion with the [`ThreadCpu`] measurement (for `criterion_group!`'s `config`).
pub fn cpu_criterion() -> Criterion<ThreadCpu> {
    Criterion::default().with_measurement(ThreadCpu { wall: WallTime })
}

/// Whether the CPU-time groups can run here; prints why not when they cannot.
pub fn cpu_clock_available(group: &str) -> bool {
    let ok = thread_cpu_ns().is_some();
    if !ok {
        eprintln!("{group}: no /proc/thread-self/schedstat, skipped");
    }
    ok
}

/// Flat sampling: schedstat advances at scheduler ticks (1–4 ms), so every sample must be long.
pub fn flat<M: Measurement>(group: &mut criterion::BenchmarkGroup<'_, M>) {
    group.sampling_mode(SamplingMode::Flat);
}
