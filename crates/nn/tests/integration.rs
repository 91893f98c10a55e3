//! wary-nn's integration tests, linked into one test binary (one link instead of one per file);
//! each module is one former `tests/<name>.rs`.

mod checkpoint;
mod dropout;
mod golden;
mod grad;
mod numerics;
mod optim;
mod shapes;
