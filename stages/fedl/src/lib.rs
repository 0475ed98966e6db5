//! d3former fedl stage.
