//! Integration tests of the top-level package (one test binary; each area is a module).

mod top;
