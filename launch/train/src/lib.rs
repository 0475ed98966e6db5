//! Training machinery for the learned model (docs/method.md §11): the [`Trainer`] (data
//! order, augmentation, checkpoints that resume bit for bit, validation through the model's
//! inference path) around the model's training forward, with
//!
//! - the losses: the overlap-aware circle loss on superpoints and the Sinkhorn
//!   log-assignment NLL, with their GT targets;
//! - Adam / AdamW with serialisable state, the LR schedule, gradient clipping.

mod checkpoint;
mod config;
mod data;
mod forward;
mod loss_circle;
mod loss_fine;
mod optim;
mod targets;
mod trainer;
mod validate;

pub use config::{Phase, SegmentWith, TrainConfig};
pub use data::{DataConfig, Layout};
pub use forward::{train_losses, LossConfig, Segmenter, StepLosses};
pub use trainer::{build_model, Trainer};

#[cfg(test)]
pub(crate) mod gradcheck;
#[cfg(test)]
pub(crate) mod testdata;
