//! d3former backbone stage.
