//! What each channel carries, as tensors: clouds, per-cloud features (FPFH or the learned
//! backbone's output), FEDL's per-pair superpoint features, correspondences,
//! pose results, error records and control messages. Encoders write each tensor once into
//! the loaned sample; decoders read the validated views (one copy into the owned `Vec`s
//! the stage crates take).

use candle_core::{Device, Tensor};
use d3former_backbone::BackboneOutput;
use d3former_common::geometry::NeighborTable;
use d3former_common::{Correspondences, PointCloud, Transform};
use d3former_fpfh::{Described, FPFH_BINS};
use d3former_msg::{
    now_ns, write_table, Block64, Layout, MsgError, MsgHeader, MsgKind, MsgView, StageId,
    StageTime, TensorName, TensorPublisher, TensorSpec, TensorWriter,
};
use d3former_pose::RegistrationResult;

use d3former_model::{CloudFeatures, LearnedCloud};

/// The ids, trail and timing of the message about to be sent.
pub struct Envelope<'a> {
    /// Ids and timing trail to carry over (tensors are not carried).
    pub base: &'a MsgHeader,
    pub kind: MsgKind,
    pub sender: StageId,
    /// This stage's timing entry; `t_out_ns` is set at send time. `None`: add no entry.
    pub time: Option<StageTime>,
}

/// Where encoded messages go: a channel's publisher, or a [`Captured`] buffer.
pub trait MsgOut {
    /// The channel's name, for errors.
    fn channel(&self) -> &str;
    /// Provides a message of `layout` (its tensor table written), lets `fill` write the
    /// tensors and `stamp` the rest of the header, and sends it.
    fn put(
        &self,
        layout: Layout,
        fill: impl FnOnce(&mut TensorWriter<'_>),
        stamp: impl FnOnce(&mut MsgHeader),
    ) -> Result<(), MsgError>;
}

impl MsgOut for TensorPublisher {
    fn channel(&self) -> &str {
        &self.channel
    }

    fn put(
        &self,
        layout: Layout,
        fill: impl FnOnce(&mut TensorWriter<'_>),
        stamp: impl FnOnce(&mut MsgHeader),
    ) -> Result<(), MsgError> {
        let mut msg = self.loan(layout)?;
        fill(&mut msg.writer());
        stamp(msg.header_mut());
        self.send(msg)?;
        Ok(())
    }
}

/// Messages encoded into memory instead of shared memory: the same bytes a subscriber
/// would see (seed inputs of the message fuzzer, decoder tests).
pub struct Captured {
    pub channel: String,
    pub messages: std::cell::RefCell<Vec<(MsgHeader, Vec<Block64>)>>,
}

impl Captured {
    pub fn new(channel: &str) -> Self {
        Captured {
            channel: channel.to_string(),
            messages: Default::default(),
        }
    }
}

impl MsgOut for Captured {
    fn channel(&self) -> &str {
        &self.channel
    }

    fn put(
        &self,
        layout: Layout,
        fill: impl FnOnce(&mut TensorWriter<'_>),
        stamp: impl FnOnce(&mut MsgHeader),
    ) -> Result<(), MsgError> {
        let mut header = MsgHeader::default();
        write_table(&mut header, &layout);
        let mut blocks = vec![Block64::default(); layout.blocks()];
        fill(&mut TensorWriter::new(&mut blocks, &layout));
        stamp(&mut header);
        self.messages.borrow_mut().push((header, blocks));
        Ok(())
    }
}

/// Lays out `specs`, lets `fill` write the tensors in place, stamps and sends the message.
pub fn send(
    out: &impl MsgOut,
    env: Envelope<'_>,
    specs: &[TensorSpec],
    fill: impl FnOnce(&mut TensorWriter<'_>),
) -> Result<(), MsgError> {
    let layout = Layout::new(out.channel(), specs)?;
    out.put(layout, fill, |h| {
        h.inherit(env.base);
        h.kind = env.kind as u32;
        h.sender_stage = env.sender as u32;
        if let Some(mut t) = env.time {
            t.t_out_ns = now_ns();
            h.push_time(t);
        }
    })
}

/// An error record for the ids of `base`.
pub fn send_error(
    publisher: &impl MsgOut,
    base: &MsgHeader,
    sender: StageId,
    time: Option<StageTime>,
    text: &str,
) -> Result<(), MsgError> {
    let bytes = text.as_bytes();
    let env = Envelope {
        base,
        kind: MsgKind::Error,
        sender,
        time,
    };
    send(
        publisher,
        env,
        &[TensorSpec::u8(TensorName::ErrorText, bytes.len().max(1))],
        |w| {
            let out = w.u8_mut(0);
            out.fill(b' ');
            out[..bytes.len()].copy_from_slice(bytes);
        },
    )
}

/// A message with no tensors (pair announcements, control).
pub fn send_empty(publisher: &impl MsgOut, env: Envelope<'_>) -> Result<(), MsgError> {
    send(publisher, env, &[], |_| {})
}

pub fn send_cloud(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    cloud: &PointCloud,
) -> Result<(), MsgError> {
    send(
        publisher,
        env,
        &[TensorSpec::f32(TensorName::Points, &[cloud.len(), 3])],
        |w| w.write(0, &cloud.points),
    )
}

pub fn decode_cloud(view: &MsgView<'_>) -> Result<PointCloud, MsgError> {
    Ok(PointCloud::new(
        view.points(TensorName::Points, 0)?.to_vec(),
    ))
}

pub fn send_features(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    features: &CloudFeatures,
) -> Result<(), MsgError> {
    match features {
        CloudFeatures::Fpfh(d) => {
            let m = d.points.len();
            let specs = [
                TensorSpec::f32(TensorName::Keypoints, &[m, 3]),
                TensorSpec::f32(TensorName::Features, &[m, 3]),
                TensorSpec::f32(TensorName::Descriptors, &[d.descriptors.len(), FPFH_BINS]),
            ];
            send(publisher, env, &specs, |w| {
                w.write(0, &d.points);
                w.write(1, &d.normals);
                let out = w.f32_mut(2);
                for (row, d) in out.chunks_exact_mut(FPFH_BINS).zip(&d.descriptors) {
                    row.copy_from_slice(d);
                }
            })
        }
        CloudFeatures::Learned(c) => send_backbone(publisher, env, c),
    }
}

/// A candle tensor's f32 elements in row-major order: borrowed straight from its CPU storage
/// when it is contiguous f32 (the backbone's and FEDL's outputs are), so the encoder copies
/// them once, into the loaned sample; copied out first otherwise.
enum F32s<'a> {
    Borrowed(candle_core::StorageRef<'a>, usize, usize),
    Owned(Vec<f32>),
}

impl F32s<'_> {
    fn of<'t>(t: &'t Tensor, channel: &str, what: &str) -> Result<F32s<'t>, MsgError> {
        let (storage, layout) = t.storage_and_layout();
        if matches!(
            &*storage,
            candle_core::Storage::Cpu(candle_core::CpuStorage::F32(_))
        ) {
            if let Some((a, b)) = layout.contiguous_offsets() {
                return Ok(F32s::Borrowed(storage, a, b));
            }
        }
        drop(storage);
        let v = t
            .to_dtype(candle_core::DType::F32)
            .and_then(|t| t.flatten_all())
            .and_then(|t| t.to_vec1::<f32>())
            .map_err(|e| MsgError::Layout {
                channel: channel.into(),
                reason: format!("{what}: {e}"),
            })?;
        Ok(F32s::Owned(v))
    }

    fn slice(&self) -> &[f32] {
        match self {
            F32s::Borrowed(storage, a, b) => match &**storage {
                candle_core::Storage::Cpu(candle_core::CpuStorage::F32(v)) => &v[*a..*b],
                _ => unreachable!("checked in F32s::of"),
            },
            F32s::Owned(v) => v,
        }
    }
}

/// `[rows, cols]` of a 2-D tensor, as a layout error otherwise.
fn dims2(t: &Tensor, channel: &str, what: &str) -> Result<(usize, usize), MsgError> {
    t.dims2().map_err(|e| MsgError::Layout {
        channel: channel.into(),
        reason: format!("{what}: {e}"),
    })
}

/// The one copy from the shared-memory payload into candle: `[rows, cols]` f32 on the CPU.
fn tensor_from(
    view: &MsgView<'_>,
    flat: &[f32],
    rows: usize,
    cols: usize,
    what: &str,
) -> Result<Tensor, MsgError> {
    Tensor::from_slice(flat, (rows, cols), &Device::Cpu).map_err(|e| MsgError::Layout {
        channel: view.channel.to_string(),
        reason: format!("{what}: {e}"),
    })
}

fn neighbor_spec(
    name_index: u16,
    t: &NeighborTable,
    n: usize,
    channel: &str,
) -> Result<TensorSpec, MsgError> {
    if t.num_queries != n || t.num_support != n || t.indices.len() != t.num_queries * t.k {
        return Err(MsgError::Layout {
            channel: channel.into(),
            reason: format!(
                "neighbour table {name_index}: {} queries x {} over {} supports ({} indices), expected same-level over {n} points",
                t.num_queries, t.k, t.num_support, t.indices.len()
            ),
        });
    }
    Ok(TensorSpec::u32(TensorName::Neighbors, &[n, t.k]).with_index(name_index))
}

/// A same-level neighbour table over `n` points; every index must be a point or the shadow `n`.
fn decode_neighbors(view: &MsgView<'_>, index: u16, n: usize) -> Result<NeighborTable, MsgError> {
    let (indices, shape) = view.u32(TensorName::Neighbors, index, &[Some(n), None])?;
    if let Some(bad) = indices.iter().find(|&&i| i as usize > n) {
        return Err(MsgError::Unexpected {
            channel: view.channel.to_string(),
            tensor: format!("Neighbors[{index}]"),
            expected: format!("indices <= {n} (the shadow index)"),
            got: format!("index {bad}"),
        });
    }
    Ok(NeighborTable {
        indices: indices.to_vec(),
        num_queries: n,
        k: shape[1],
        num_support: n,
    })
}

/// One cloud's backbone output on the `backbone` channel:
///
/// | tensor | shape | what |
/// |---|---|---|
/// | `SuperPoints[0]` | `[n_s, 3]` f32 | superpoints (coarsest level) |
/// | `SuperFeatures[0]` | `[n_s, c_s]` f32 | superpoint features (FEDL's input) |
/// | `Neighbors[0]` | `[n_s, k_s]` u32 | superpoint radius neighbours, shadow index `n_s` |
/// | `Points[0]` | `[n_d, 3]` f32 | dense points (level `dense_level`) |
/// | `Features[0]` | `[n_d, c_d]` f32 | dense features (RKDL's input) |
/// | `Neighbors[1]` | `[n_d, k_d]` u32 | dense radius neighbours, shadow index `n_d` |
/// | `Stats[0]` | `[2]` f64 | `superpoint_level`, `dense_level` |
///
/// `level_points` (every pyramid level's points) is not sent: no later stage reads it, and a
/// decoded output has it empty.
pub fn send_backbone(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    c: &LearnedCloud,
) -> Result<(), MsgError> {
    let ch = publisher.channel();
    let b = &c.backbone;
    let (n_s, c_s) = dims2(&b.superpoint_feats, ch, "superpoint feats")?;
    let (n_d, c_d) = dims2(&b.dense_feats, ch, "dense feats")?;
    if n_s != b.superpoints.len() || n_d != b.dense_points.len() {
        return Err(MsgError::Layout {
            channel: ch.into(),
            reason: format!(
                "{} superpoints with {n_s} feature rows, {} dense points with {n_d} feature rows",
                b.superpoints.len(),
                b.dense_points.len()
            ),
        });
    }
    let specs = [
        TensorSpec::f32(TensorName::SuperPoints, &[n_s, 3]),
        TensorSpec::f32(TensorName::SuperFeatures, &[n_s, c_s]),
        neighbor_spec(0, &b.superpoint_neighbors, n_s, ch)?,
        TensorSpec::f32(TensorName::Points, &[n_d, 3]),
        TensorSpec::f32(TensorName::Features, &[n_d, c_d]),
        neighbor_spec(1, &c.dense_neighbors, n_d, ch)?,
        TensorSpec::f64(TensorName::Stats, &[2]),
    ];
    let (sf, df) = (
        F32s::of(&b.superpoint_feats, ch, "superpoint feats")?,
        F32s::of(&b.dense_feats, ch, "dense feats")?,
    );
    send(publisher, env, &specs, |w| {
        w.write(0, &b.superpoints);
        w.write(1, sf.slice());
        w.write(2, &b.superpoint_neighbors.indices);
        w.write(3, &b.dense_points);
        w.write(4, df.slice());
        w.write(5, &c.dense_neighbors.indices);
        w.f64_mut(6)
            .copy_from_slice(&[b.superpoint_level as f64, b.dense_level as f64]);
    })
}

pub fn decode_backbone(view: &MsgView<'_>) -> Result<LearnedCloud, MsgError> {
    let superpoints = view.points(TensorName::SuperPoints, 0)?;
    let n_s = superpoints.len();
    let (sf, sf_shape) = view.f32(TensorName::SuperFeatures, 0, &[Some(n_s), None])?;
    let superpoint_neighbors = decode_neighbors(view, 0, n_s)?;
    let dense_points = view.points(TensorName::Points, 0)?;
    let n_d = dense_points.len();
    let (df, df_shape) = view.f32(TensorName::Features, 0, &[Some(n_d), None])?;
    let dense_neighbors = decode_neighbors(view, 1, n_d)?;
    let (levels, _) = view.f64(TensorName::Stats, 0, &[Some(2)])?;
    let level = |v: f64, what: &str| {
        if v >= 0.0 && v.fract() == 0.0 && v < 64.0 {
            Ok(v as usize)
        } else {
            Err(MsgError::Unexpected {
                channel: view.channel.to_string(),
                tensor: "Stats[0]".into(),
                expected: format!("{what}: a pyramid level index"),
                got: v.to_string(),
            })
        }
    };
    let backbone = BackboneOutput {
        superpoints: superpoints.to_vec(),
        superpoint_feats: tensor_from(view, sf, n_s, sf_shape[1], "superpoint feats")?,
        dense_points: dense_points.to_vec(),
        dense_feats: tensor_from(view, df, n_d, df_shape[1], "dense feats")?,
        level_points: Vec::new(),
        superpoint_neighbors,
        superpoint_level: level(levels[0], "superpoint level")?,
        dense_level: level(levels[1], "dense level")?,
    };
    Ok(LearnedCloud {
        backbone,
        dense_neighbors,
    })
}

/// FEDL's output for one pair on the `fedl` channel: `SuperFeatures[0]` `[n_s, c]` (source)
/// and `SuperFeatures[1]` `[n_t, c]` (target), f32.
pub fn send_fedl(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    src: &Tensor,
    tgt: &Tensor,
) -> Result<(), MsgError> {
    let ch = publisher.channel();
    let (n_s, c) = dims2(src, ch, "source feats")?;
    let (n_t, c_t) = dims2(tgt, ch, "target feats")?;
    let specs = [
        TensorSpec::f32(TensorName::SuperFeatures, &[n_s, c]),
        TensorSpec::f32(TensorName::SuperFeatures, &[n_t, c_t]).with_index(1),
    ];
    let (s, t) = (
        F32s::of(src, ch, "source feats")?,
        F32s::of(tgt, ch, "target feats")?,
    );
    send(publisher, env, &specs, |w| {
        w.write(0, s.slice());
        w.write(1, t.slice());
    })
}

/// `(source [n_s, c], target [n_t, c])`.
pub fn decode_fedl(view: &MsgView<'_>) -> Result<(Tensor, Tensor), MsgError> {
    let (s, s_shape) = view.f32(TensorName::SuperFeatures, 0, &[None, None])?;
    let (t, t_shape) = view.f32(TensorName::SuperFeatures, 1, &[None, Some(s_shape[1])])?;
    Ok((
        tensor_from(view, s, s_shape[0], s_shape[1], "source feats")?,
        tensor_from(view, t, t_shape[0], t_shape[1], "target feats")?,
    ))
}

/// Either kind of per-cloud output: a backbone output (it has `SuperPoints`) or FPFH's.
pub fn decode_features(view: &MsgView<'_>) -> Result<CloudFeatures, MsgError> {
    if view.get(TensorName::SuperPoints, 0).is_some() {
        return Ok(CloudFeatures::Learned(Box::new(decode_backbone(view)?)));
    }
    let points = view.points(TensorName::Keypoints, 0)?.to_vec();
    let normals = view.points(TensorName::Features, 0)?.to_vec();
    let (flat, _) = view.f32(
        TensorName::Descriptors,
        0,
        &[Some(points.len()), Some(FPFH_BINS)],
    )?;
    let descriptors: Vec<[f32; FPFH_BINS]> = flat
        .chunks_exact(FPFH_BINS)
        .map(|row| {
            let mut d = [0f32; FPFH_BINS];
            d.copy_from_slice(row);
            d
        })
        .collect();
    if normals.len() != points.len() {
        return Err(MsgError::Unexpected {
            channel: view.channel.to_string(),
            tensor: "Features[0] (normals)".into(),
            expected: format!("[{}, 3]", points.len()),
            got: format!("[{}, 3]", normals.len()),
        });
    }
    Ok(CloudFeatures::Fpfh(Described {
        points,
        normals,
        descriptors,
    }))
}

pub fn send_corr(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    corr: &Correspondences,
) -> Result<(), MsgError> {
    let m = corr.len();
    let specs = [
        TensorSpec::f32(TensorName::SrcPoints, &[m, 3]),
        TensorSpec::f32(TensorName::TgtPoints, &[corr.tgt.len(), 3]),
        TensorSpec::f32(TensorName::Weights, &[corr.weights.len()]),
        TensorSpec::u32(TensorName::Patch, &[corr.patch.len()]),
    ];
    send(publisher, env, &specs, |w| {
        w.write(0, &corr.src);
        w.write(1, &corr.tgt);
        w.write(2, &corr.weights);
        w.write(3, &corr.patch);
    })
}

pub fn decode_corr(view: &MsgView<'_>) -> Result<Correspondences, MsgError> {
    let src = view.points(TensorName::SrcPoints, 0)?.to_vec();
    let m = Some(src.len());
    let tgt = view.points(TensorName::TgtPoints, 0)?;
    if tgt.len() != src.len() {
        return Err(MsgError::Unexpected {
            channel: view.channel.to_string(),
            tensor: "TgtPoints[0]".into(),
            expected: format!("[{}, 3]", src.len()),
            got: format!("[{}, 3]", tgt.len()),
        });
    }
    let (weights, _) = view.f32(TensorName::Weights, 0, &[m])?;
    let (patch, _) = view.u32(TensorName::Patch, 0, &[m])?;
    Ok(Correspondences {
        src,
        tgt: tgt.to_vec(),
        weights: weights.to_vec(),
        patch: patch.to_vec(),
    })
}

pub fn send_result(
    publisher: &impl MsgOut,
    env: Envelope<'_>,
    r: &RegistrationResult,
) -> Result<(), MsgError> {
    let specs = [
        TensorSpec::f64(TensorName::Transform, &[4, 4]),
        TensorSpec::f64(TensorName::Stats, &[6]),
    ];
    send(publisher, env, &specs, |w| {
        let t = w.f64_mut(0);
        for row in 0..4 {
            for col in 0..4 {
                t[row * 4 + col] = r.t_target_source[(row, col)];
            }
        }
        w.f64_mut(1).copy_from_slice(&[
            r.num_inliers as f64,
            r.inlier_rmse_m,
            r.num_correspondences as f64,
            r.num_hypotheses as f64,
            r.num_hypotheses_scored as f64,
            r.refine_iters as f64,
        ]);
    })
}

pub fn decode_result(view: &MsgView<'_>) -> Result<RegistrationResult, MsgError> {
    let (t, _) = view.f64(TensorName::Transform, 0, &[Some(4), Some(4)])?;
    let (s, _) = view.f64(TensorName::Stats, 0, &[Some(6)])?;
    Ok(RegistrationResult {
        t_target_source: Transform::from_row_slice(t),
        num_inliers: s[0] as usize,
        inlier_rmse_m: s[1],
        num_correspondences: s[2] as usize,
        num_hypotheses: s[3] as usize,
        num_hypotheses_scored: s[4] as usize,
        refine_iters: s[5] as usize,
    })
}
