//! The multi-process pipeline: launcher, supervisor, stage processes (the pipeline engineer fills this in).
