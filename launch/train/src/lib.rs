//! Training machinery for the learned model (docs/method.md §11, issue 5).
//!
//! - losses: [`loss_circle`] (overlap-aware circle loss on superpoints) and
//!   [`loss_fine`] (Sinkhorn log-assignment NLL), with GT [`targets`];
//! - [`optim`]: Adam / AdamW with serialisable state, LR schedule, gradient clipping.

pub mod checkpoint;
pub mod data;
pub mod forward;
pub mod loss_circle;
pub mod loss_fine;
pub mod optim;
pub mod targets;
pub mod trainer;
pub mod validate;

#[cfg(test)]
pub(crate) mod gradcheck;
#[cfg(test)]
pub(crate) mod testdata;
