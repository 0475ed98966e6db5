//! d3former fpfh stage.
