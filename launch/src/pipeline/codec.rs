//! What each channel carries, as tensors: clouds, per-cloud features, correspondences,
//! pose results, error records and control messages. Encoders write each tensor once into
//! the loaned sample; decoders read the validated views (one copy into the owned `Vec`s
//! the stage crates take).

use d3former_common::msg::{
    now_ns, MsgError, MsgHeader, MsgKind, MsgView, StageId, StageTime, TensorName, TensorPublisher, TensorSpec,
    TensorWriter, Layout,
};
use d3former_common::{Correspondences, PointCloud, Transform};
use d3former_fpfh::{Described, FPFH_BINS};
use d3former_pose::RegistrationResult;

use crate::registration::CloudFeatures;

/// The ids, trail and timing of the message about to be sent.
pub struct Envelope<'a> {
    /// Ids and timing trail to carry over (tensors are not carried).
    pub base: &'a MsgHeader,
    pub kind: MsgKind,
    pub sender: StageId,
    /// This stage's timing entry; `t_out_ns` is set at send time. `None`: add no entry.
    pub time: Option<StageTime>,
}

/// Loans a sample for `specs`, lets `fill` write the tensors in place, stamps and sends it.
pub fn send(
    publisher: &TensorPublisher,
    env: Envelope<'_>,
    specs: &[TensorSpec],
    fill: impl FnOnce(&mut TensorWriter<'_>),
) -> Result<(), MsgError> {
    let layout = Layout::new(&publisher.channel, specs)?;
    let mut msg = publisher.loan(layout)?;
    fill(&mut msg.writer());
    let h = msg.header_mut();
    h.inherit(env.base);
    h.kind = env.kind as u32;
    h.sender_stage = env.sender as u32;
    if let Some(mut t) = env.time {
        t.t_out_ns = now_ns();
        h.push_time(t);
    }
    publisher.send(msg)?;
    Ok(())
}

/// An error record for the ids of `base`.
pub fn send_error(publisher: &TensorPublisher, base: &MsgHeader, sender: StageId, time: Option<StageTime>, text: &str) -> Result<(), MsgError> {
    let bytes = text.as_bytes();
    let env = Envelope { base, kind: MsgKind::Error, sender, time };
    send(publisher, env, &[TensorSpec::u8(TensorName::ErrorText, bytes.len().max(1))], |w| {
        let out = w.u8_mut(0);
        out.fill(b' ');
        out[..bytes.len()].copy_from_slice(bytes);
    })
}

/// A message with no tensors (pair announcements, control).
pub fn send_empty(publisher: &TensorPublisher, env: Envelope<'_>) -> Result<(), MsgError> {
    send(publisher, env, &[], |_| {})
}

pub fn send_cloud(publisher: &TensorPublisher, env: Envelope<'_>, cloud: &PointCloud) -> Result<(), MsgError> {
    send(publisher, env, &[TensorSpec::f32(TensorName::Points, &[cloud.len(), 3])], |w| w.write(0, &cloud.points))
}

pub fn decode_cloud(view: &MsgView<'_>) -> Result<PointCloud, MsgError> {
    Ok(PointCloud::new(view.points(TensorName::Points, 0)?.to_vec()))
}

pub fn send_features(publisher: &TensorPublisher, env: Envelope<'_>, features: &CloudFeatures) -> Result<(), MsgError> {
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
        CloudFeatures::Learned(_) => Err(MsgError::Layout {
            channel: "features".into(),
            reason: "learned backbone outputs travel on the backbone stage's channels, not the FPFH features channel".into(),
        }),
    }
}

pub fn decode_features(view: &MsgView<'_>) -> Result<CloudFeatures, MsgError> {
    let points = view.points(TensorName::Keypoints, 0)?.to_vec();
    let normals = view.points(TensorName::Features, 0)?.to_vec();
    let (flat, _) = view.f32(TensorName::Descriptors, 0, &[Some(points.len()), Some(FPFH_BINS)])?;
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
    Ok(CloudFeatures::Fpfh(Described { points, normals, descriptors }))
}

pub fn send_corr(publisher: &TensorPublisher, env: Envelope<'_>, corr: &Correspondences) -> Result<(), MsgError> {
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
    Ok(Correspondences { src, tgt: tgt.to_vec(), weights: weights.to_vec(), patch: patch.to_vec() })
}

pub fn send_result(publisher: &TensorPublisher, env: Envelope<'_>, r: &RegistrationResult) -> Result<(), MsgError> {
    let specs = [TensorSpec::f64(TensorName::Transform, &[4, 4]), TensorSpec::f64(TensorName::Stats, &[6])];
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
