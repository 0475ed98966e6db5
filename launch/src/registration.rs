//! In-process registration: one function from two clouds to `T_target_source`.
