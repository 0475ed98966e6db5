//! The per-cloud stages, once per cloud. `describe` (FPFH, `Registrar::describe`: voxel
//! grid, normals, descriptors) publishes on `features`; `backbone` (learned,
//! `BackboneStage::describe`: voxel grid, pyramid, KPConv-FPN; the backbone's weights only)
//! publishes the backbone output on `backbone` (see `codec::send_backbone`).
//! Replica `r` of `n` takes the clouds with `cloud_id % n == r`.

use d3former_common::PointCloud;
use d3former_model::{BackboneStage, CloudFeatures, Registrar};
use d3former_msg::{MsgError, MsgView, TensorPublisher};

use crate::codec::{decode_cloud, send_features, Envelope};
use crate::dag::{BACKBONE, CLOUDS, FEATURES};
use crate::node::{self, Clouds, Key, Node};
use crate::stage_ctx::StageCtx;

/// The FPFH `describe` stage.
pub fn run(ctx: StageCtx) -> anyhow::Result<()> {
    let registrar = ctx.registrar()?;
    node::run(ctx, Describe::<false, _>(registrar))
}

/// The learned `backbone` stage: the backbone's weights only.
pub fn run_backbone(ctx: StageCtx) -> anyhow::Result<()> {
    let (opts, scene) = ctx.spec.register_options()?;
    let stage = BackboneStage::load(&opts, scene)?;
    node::run(ctx, Describe::<true, _>(stage))
}

/// One cloud's description, by either method.
trait Describer {
    fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures>;
}

impl Describer for Registrar {
    fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures> {
        Registrar::describe(self, cloud)
    }
}

impl Describer for BackboneStage {
    fn describe(&self, cloud: &PointCloud) -> anyhow::Result<CloudFeatures> {
        BackboneStage::describe(self, cloud)
    }
}

/// `describe` (`LEARNED = false`) or `backbone`: one cloud in, its features out.
struct Describe<const LEARNED: bool, D>(D);

impl<const LEARNED: bool, D: Describer> Node for Describe<LEARNED, D> {
    type Input = PointCloud;
    type Output = CloudFeatures;
    const INPUT: &'static str = CLOUDS;
    const JOIN: Option<&'static str> = None;
    const OUTPUT: &'static str = if LEARNED { BACKBONE } else { FEATURES };
    const KEY: Key = Key::Cloud;

    fn decode(view: &MsgView<'_>) -> Result<PointCloud, MsgError> {
        decode_cloud(view)
    }

    fn process(&self, cloud: PointCloud, _: Option<Clouds<'_>>) -> anyhow::Result<CloudFeatures> {
        self.0.describe(&cloud)
    }

    fn send(out: &TensorPublisher, env: Envelope<'_>, f: &CloudFeatures) -> Result<(), MsgError> {
        send_features(out, env, f)
    }
}
