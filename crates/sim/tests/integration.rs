//! wary-sim's integration tests, linked into one test binary (one link instead of one per file);
//! each module is one former `tests/<name>.rs`.

mod configs;
mod fixtures;
mod health;
mod noise;
mod parry_agreement;
mod scan;
mod snapshot;
mod task;
mod terrain;
mod urdf;
