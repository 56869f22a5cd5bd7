//! Cross-crate integration tests of gene live in `tests/tests/`; this library is empty.
