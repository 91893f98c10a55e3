//! wary-uncertainty's integration tests, linked into one test binary (one link instead of one per file);
//! each module is one former `tests/<name>.rs`.

mod calibration;
mod estimator;
mod moments;
mod nll;
mod standardize;
mod toy;
