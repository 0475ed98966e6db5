use super::*;
use crate::ModelConfig;
use d3former_common::geometry::radius_neighbors;
use std::time::Instant;

// The stage functions before the pipeline's (per-cloud pyramid neighbours reused), kept as
// the references the tests compare with.
/// One cloud through preprocessing, the pyramid and the backbone.
fn backbone_stage(model: &impl CloudModel, cloud: &PointCloud) -> Result<BackboneOutput> {
    backbone_on_pyramid(model, &cloud_pyramid(model, cloud)?)
}

/// The dense level's radius neighbours, recomputed from the dense points exactly
/// as the pyramid builds them (same radius, limit and kd-tree search).
fn dense_neighbors(model: &impl CloudModel, out: &BackboneOutput) -> Result<NeighborTable> {
    let b = &model.config().backbone;
    let radius = b.radius_m(out.dense_level) as f32;
    let limit = b.pyramid.neighbor_limits[out.dense_level];
    Ok(radius_neighbors(
        &out.dense_points,
        &out.dense_points,
        radius,
        limit,
    )?)
}

/// RKDL for one pair with the Table 1 plan of `samples`.
fn rkdl_stage(
    model: &Model,
    fedl: &FedlOutput,
    src: &BackboneOutput,
    tgt: &BackboneOutput,
    samples: usize,
) -> Result<RkdlOutput> {
    let (ns, nt) = (dense_neighbors(model, src)?, dense_neighbors(model, tgt)?);
    rkdl_with_neighbors(model, fedl, (src, &ns), (tgt, &nt), samples)
}

fn rkdl_with_neighbors(
    model: &Model,
    fedl: &FedlOutput,
    src: (&BackboneOutput, &NeighborTable),
    tgt: (&BackboneOutput, &NeighborTable),
    samples: usize,
) -> Result<RkdlOutput> {
    rkdl_on_feats(
        &model.rkdl,
        (&fedl.src_feats, &fedl.tgt_feats),
        src,
        tgt,
        samples,
    )
}

/// `(stage name, milliseconds)`.
type StageTimes = Vec<(String, f64)>;

/// [`describe_learned`] on both clouds and [`match_learned`], timed (`describe`, `match`).
fn learned_matching(
    model: &Model,
    src: &PointCloud,
    tgt: &PointCloud,
    samples: usize,
) -> Result<(RkdlOutput, StageTimes)> {
    let mut times = StageTimes::new();
    let t = Instant::now();
    let s = describe_learned(model, src, None).context("source")?;
    let g = describe_learned(model, tgt, None).context("target")?;
    times.push(("describe".into(), t.elapsed().as_secs_f64() * 1e3));
    let t = Instant::now();
    let out = match_learned(model, &s, &g, samples)?;
    times.push(("match".into(), t.elapsed().as_secs_f64() * 1e3));
    Ok((out, times))
}

/// A small room-like cloud: two walls and a floor with some boxes, 0.02 m spacing.
fn room(shift: [f32; 3]) -> PointCloud {
    let mut pts = Vec::new();
    for i in 0..60 {
        for j in 0..40 {
            let (u, v) = (i as f32 * 0.03, j as f32 * 0.03);
            pts.push([u, v, 0.0]);
            pts.push([u, 0.0, v]);
            pts.push([0.0, u * 0.8, v]);
            if i < 15 && j < 15 {
                pts.push([0.6 + u * 0.5, 0.5 + v * 0.5, 0.3]);
            }
        }
    }
    PointCloud::new(
        pts.into_iter()
            .map(|p| [p[0] + shift[0], p[1] + shift[1], p[2] + shift[2]])
            .collect(),
    )
}

#[test]
fn point_limit_subsample_is_seeded_and_ordered() {
    let mut cfg = ModelConfig::preset("indoor-small").unwrap();
    cfg.point_limit = Some(500);
    let model = Model::random(&cfg, 3).unwrap();
    let c = room([0.0; 3]);
    let a = preprocess(&model, &c).unwrap();
    assert_eq!(a.len(), 500);
    assert_eq!(a, preprocess(&model, &c).unwrap());
    let all = voxel_downsample(&c.points, cfg.pyramid().init_voxel_size)
        .unwrap()
        .points;
    // A subsequence of the voxelised cloud, in order.
    let mut it = all.iter();
    assert!(a.iter().all(|p| it.any(|q| q == p)));
}

#[test]
fn end_to_end_random_weights_is_deterministic() {
    let cfg = ModelConfig::preset("indoor-small").unwrap();
    let model = Model::random(&cfg, 11).unwrap();
    let (src, tgt) = (room([0.05, -0.02, 0.01]), room([0.0; 3]));
    let (a, times) = learned_matching(&model, &src, &tgt, 250).unwrap();
    let (b, _) = learned_matching(&model, &src, &tgt, 250).unwrap();
    assert_eq!(a.correspondences, b.correspondences);
    let c = &a.correspondences;
    assert!(
        c.is_consistent() && !c.is_empty() && c.len() <= 250,
        "{} correspondences",
        c.len()
    );
    assert!(c
        .patch
        .iter()
        .all(|&p| (p as usize) < a.superpoint_matches.len()));
    assert!(c.weights.iter().all(|&w| w > cfg.rkdl.confidence_threshold));
    assert_eq!(
        times.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        ["describe", "match"]
    );
    // The stage functions give the same as the convenience path.
    let (bs, bt) = (
        backbone_stage(&model, &src).unwrap(),
        backbone_stage(&model, &tgt).unwrap(),
    );
    let f = fedl_stage(&model.fedl, &bs, &bt).unwrap();
    let r = rkdl_stage(&model, &f, &bs, &bt, 250).unwrap();
    assert_eq!(r.correspondences, a.correspondences);
}

#[test]
fn recomputed_dense_neighbors_equal_the_pyramid() {
    let cfg = ModelConfig::preset("indoor-small").unwrap();
    let model = Model::random(&cfg, 1).unwrap();
    let p = cloud_pyramid(&model, &room([0.0; 3])).unwrap();
    let out = backbone_on_pyramid(&model, &p).unwrap();
    assert_eq!(
        dense_neighbors(&model, &out).unwrap(),
        p.levels[out.dense_level].neighbors
    );
}

/// The pipeline's `backbone`, `fedl` and `rkdl` processes build their stage alone from the
/// weights (`ModelWeights::backbone` / `fedl` / `rkdl`: the other stages' tensors are
/// dropped), and compute what
/// the whole model computes, bit for bit. A tensor the filter dropped by mistake would be
/// drawn at random by the frozen var builder and change the numbers.
#[test]
fn a_stage_built_alone_from_the_weights_computes_what_the_whole_model_does() {
    let bits = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    // The indoor default: what the backbone stage loads below without a preset.
    let name = crate::default_preset(crate::registration::Scene::Indoor);
    let model = crate::embedded(name).unwrap();
    let weights = || crate::embedded_weights(name).unwrap();
    let (fedl, rkdl) = (weights().fedl().unwrap(), weights().rkdl().unwrap());
    let (src, tgt) = (room([0.0; 3]), room([0.05, -0.03, 0.02]));
    let s = describe_learned(&model, &src, None).unwrap();
    let t = describe_learned(&model, &tgt, None).unwrap();
    // The backbone process's stage: the model's config and the backbone's tensors.
    let opts = crate::registration::RegisterOptions {
        method: crate::registration::Method::Learned,
        ..Default::default()
    };
    let stage = crate::registration::BackboneStage::load(&opts, crate::registration::Scene::Indoor)
        .unwrap();
    let crate::registration::CloudFeatures::Learned(alone) = stage.describe(&src).unwrap() else {
        panic!("the backbone stage described by FPFH");
    };
    assert_eq!(
        bits(&alone.backbone.dense_feats),
        bits(&s.backbone.dense_feats)
    );
    assert_eq!(
        bits(&alone.backbone.superpoint_feats),
        bits(&s.backbone.superpoint_feats)
    );
    assert_eq!(alone.backbone.superpoints, s.backbone.superpoints);
    let whole = fedl_stage(&model.fedl, &s.backbone, &t.backbone).unwrap();
    let alone = fedl_stage(&fedl, &s.backbone, &t.backbone).unwrap();
    assert_eq!(bits(&whole.src_feats), bits(&alone.src_feats));
    assert_eq!(bits(&whole.tgt_feats), bits(&alone.tgt_feats));
    let feats = (&whole.src_feats, &whole.tgt_feats);
    let on = |r: &Rkdl| {
        rkdl_on_feats(
            r,
            feats,
            (&s.backbone, &s.dense_neighbors),
            (&t.backbone, &t.dense_neighbors),
            1000,
        )
        .unwrap()
        .correspondences
    };
    let c = on(&model.rkdl);
    assert!(c.len() > 10, "{} correspondences", c.len());
    assert_eq!(c, on(&rkdl));
}
