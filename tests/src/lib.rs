//! End-to-end tests across grip crates and processes: the suite in
//! `tests/e2e/` (one binary) and the Van der Pol headline in
//! `tests/tests/vdp_quick.rs` (a binary of its own: it sets the process's
//! environment). This library is empty.

#![warn(missing_docs)]
