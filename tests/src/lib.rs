//! Cross-crate integration and property tests live in `tests/`. The workspace README is
//! included here so that its examples are doc-tested.
#![doc = include_str!("../../README.md")]
