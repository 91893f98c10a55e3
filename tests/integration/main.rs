//! The top-level package's integration tests, linked into one test binary; each module is one
//! contract.

mod env_state;
