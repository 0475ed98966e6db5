//! `d3former debug` (hidden): tools for testing a running pipeline from outside.
//!
//! `inject` opens one channel of a running pipeline as an extra publisher and sends one
//! malformed message, to check that the consumer turns it into an error record and goes on.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::Subcommand;
use d3former_msg::{IpcNode, Layout, MsgKind, StageId, TensorName, TensorSpec, NO_ID};

use d3former_pipeline::dag::{qos_for, CLOUDS, CORR, FEATURES, FEDL, PAIRS, RESULTS};
use d3former_pipeline::{quiet_iceoryx, RunSpec};

#[derive(clap::Args, Debug)]
pub struct DebugArgs {
    #[command(subcommand)]
    pub what: DebugWhat,
}

/// What is wrong with the injected message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Defect {
    /// The tensor table points past the end of the payload.
    Bounds,
    /// A well-formed table, but the tensor has the wrong shape for the channel ([7, 2]).
    Shape,
    /// The header's magic word is wrong.
    Magic,
    /// A point tensor holds a NaN.
    NonFinite,
}

#[derive(Subcommand, Debug)]
pub enum DebugWhat {
    /// Publish one malformed message on a channel of a running pipeline.
    Inject {
        /// The run spec of the running pipeline (`run_spec` in `<results>.pids.json`).
        #[arg(long)]
        run: PathBuf,
        /// clouds | pairs | features | corr | results
        #[arg(long)]
        channel: String,
        #[arg(long, value_enum)]
        defect: Defect,
        /// Pair id the message claims (default: one outside any plan).
        #[arg(long, default_value_t = 1_000_000)]
        pair: u64,
        /// Cloud id the message claims (per-cloud channels).
        #[arg(long, default_value_t = 1_000_000)]
        cloud: u64,
        /// Longest time to keep the publisher alive after sending (iceoryx2 drops the samples
        /// of a publisher that is gone before they were read). It leaves earlier when the
        /// run ends (the sink wrote its summary or the run spec is gone).
        #[arg(long, default_value_t = 30_000)]
        linger_ms: u64,
    },
}

pub fn run(args: DebugArgs) -> anyhow::Result<()> {
    match args.what {
        DebugWhat::Inject {
            run,
            channel,
            defect,
            pair,
            cloud,
            linger_ms,
        } => inject(
            &run,
            &channel,
            defect,
            pair,
            cloud,
            Duration::from_millis(linger_ms),
        ),
    }
}

/// The main tensor of each channel (the one a consumer reads first).
fn main_tensor(channel: &str) -> anyhow::Result<TensorName> {
    Ok(match channel {
        CLOUDS => TensorName::Points,
        FEATURES => TensorName::Keypoints,
        CORR => TensorName::SrcPoints,
        RESULTS => TensorName::Transform,
        PAIRS => TensorName::Points,
        FEDL => TensorName::SuperFeatures,
        other => {
            anyhow::bail!(
                "unknown channel {other:?} (clouds, pairs, features, fedl, corr, results)"
            )
        }
    })
}

fn inject(
    run: &Path,
    channel: &str,
    defect: Defect,
    pair: u64,
    cloud: u64,
    linger: Duration,
) -> anyhow::Result<()> {
    quiet_iceoryx();
    let spec = RunSpec::read(run)?;
    let name = main_tensor(channel)?;
    let node = IpcNode::new(&spec.pipeline_id, &format!("inject-{}", std::process::id()))?;
    let publisher = node
        .publisher(channel, &qos_for(channel, spec.qos()))
        .with_context(|| format!("open channel {channel} of pipeline {}", spec.pipeline_id))?;
    let shape: &[usize] = if defect == Defect::Shape {
        &[7, 2]
    } else {
        &[4, 3]
    };
    let layout = Layout::new(channel, &[TensorSpec::f32(name, shape)])?;
    let mut msg = publisher.loan(layout)?;
    {
        let mut w = msg.writer();
        let values = w.f32_mut(0);
        for (i, v) in values.iter_mut().enumerate() {
            *v = i as f32 * 0.25;
        }
        if defect == Defect::NonFinite {
            values[1] = f32::NAN;
        }
    }
    let h = msg.header_mut();
    h.kind = MsgKind::Data as u32;
    h.sender_stage = StageId::Source as u32;
    h.pair_id = pair;
    let per_cloud = matches!(channel, CLOUDS | FEATURES);
    h.cloud_id = if per_cloud { cloud } else { NO_ID };
    h.target_cloud_id = if per_cloud { NO_ID } else { cloud };
    h.source_cloud_id = if per_cloud { NO_ID } else { cloud };
    match defect {
        Defect::Bounds => {
            // Still consistent with its own shape, but far beyond the payload.
            h.tensors[0].shape[0] = 1 << 20;
            h.tensors[0].byte_len = (1u64 << 20) * 3 * 4;
        }
        Defect::Magic => h.magic = 0xBAD0_0BAD,
        Defect::Shape | Defect::NonFinite => {}
    }
    let receivers = publisher.send(msg)?;
    tracing::info!(
        "{defect:?} message on {channel} of {} ({receivers} subscriber(s))",
        spec.pipeline_id
    );
    let start = std::time::Instant::now();
    while start.elapsed() < linger
        && run.exists()
        && !spec.summary_path.exists()
        && !node.stop_requested()
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(())
}
