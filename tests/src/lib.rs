//! End-to-end tests across grip crates (and, once the fleet exists, across
//! processes). The tests live in `tests/tests/`; this library is empty.
