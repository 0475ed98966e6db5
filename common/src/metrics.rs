//! Benchmark metrics (DESIGN.md §12).
