//! Scan readers and writers, transform files and benchmark layouts.
