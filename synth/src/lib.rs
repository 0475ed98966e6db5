//! Synthetic scan generator.
