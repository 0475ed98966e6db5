//! d3former pose stage.
