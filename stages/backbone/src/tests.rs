//! Whole-backbone tests: parameter counts, key paths, fused = generic, determinism,
//! gradients.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use d3former_common::geometry::build_pyramid;
use rand::{Rng, SeedableRng};

use crate::*;

fn model(cfg: &BackboneConfig, seed: u64) -> (VarMap, KpConvFpn) {
    let map = VarMap::new();
    let vb = seeded_var_builder(&map, seed, Default::default(), DType::F32, &Device::Cpu);
    let m = KpConvFpn::new(vb.pp("backbone"), cfg).unwrap();
    (map, m)
}

/// A synthetic room corner: three noisy planes, `n` points each, in a 1.6 m box.
fn room(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut pts = Vec::new();
    for axis in 0..3 {
        for _ in 0..n {
            let mut p = [
                rng.random::<f32>() * 1.6,
                rng.random::<f32>() * 1.6,
                rng.random::<f32>() * 1.6,
            ];
            p[axis] = rng.random::<f32>() * 0.01;
            pts.push(p);
        }
    }
    pts
}

fn inputs(cfg: &BackboneConfig, pts: &[[f32; 3]]) -> PyramidTensors {
    PyramidTensors::new(&build_pyramid(pts, &cfg.pyramid).unwrap(), &Device::Cpu).unwrap()
}

fn max_abs(t: &Tensor) -> f32 {
    let m = t.abs().and_then(|a| a.max_all());
    m.and_then(|m| m.to_scalar::<f32>()).unwrap()
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
    max_abs(&(a - b).unwrap())
}

#[test]
fn parameter_counts_of_the_presets() {
    let count = |cfg: BackboneConfig| parameter_count(&model(&cfg, 0).0);
    let c3 = count(BackboneConfig::default());
    let ck = count(crate::test_preset("kitti"));
    let ci = count(crate::test_preset("indoor-small"));
    let co = count(crate::test_preset("outdoor-small"));
    println!(
        "backbone parameters: 3dmatch {c3}, kitti {ck}, indoor-small {ci}, outdoor-small {co}"
    );
    assert!(
        (c3 as f64 - 6.0e6).abs() / 6.0e6 < 0.01,
        "3dmatch backbone has {c3} parameters"
    );
    // GeoTransformer KITTI: about 25.5 M in total, of which the transformer (hidden 128)
    // is about 1.2 M.
    assert!(
        (24.0e6..24.6e6).contains(&(ck as f64)),
        "kitti backbone has {ck}"
    );
    assert!(ci < 500_000 && co < 2_000_000);
}

#[test]
fn key_paths_mirror_geotransformer() {
    let (map, m) = model(&BackboneConfig::default(), 0);
    let data = map.data().lock().unwrap();
    let shape = |k: &str| {
        data.get(k)
            .unwrap_or_else(|| panic!("missing {k}"))
            .dims()
            .to_vec()
    };
    assert_eq!(shape("backbone.encoder1_1.KPConv.weights"), vec![15, 1, 64]);
    assert_eq!(shape("backbone.encoder1_1.KPConv.bias"), vec![64]);
    assert_eq!(shape("backbone.encoder1_1.norm.norm.weight"), vec![64]);
    assert_eq!(shape("backbone.encoder1_2.unary1.mlp.weight"), vec![32, 64]);
    assert_eq!(
        shape("backbone.encoder1_2.unary_shortcut.norm.norm.bias"),
        vec![128]
    );
    assert_eq!(shape("backbone.encoder2_1.norm_conv.norm.weight"), vec![32]);
    assert_eq!(
        shape("backbone.encoder4_3.unary2.mlp.weight"),
        vec![1024, 256]
    );
    assert_eq!(shape("backbone.decoder3.mlp.weight"), vec![512, 1536]);
    assert_eq!(shape("backbone.decoder3.norm.norm.weight"), vec![512]);
    assert_eq!(shape("backbone.decoder2.mlp.weight"), vec![256, 768]);
    assert!(!data.contains_key("backbone.encoder2_1.unary_shortcut.mlp.weight"));
    assert!(!data.contains_key("backbone.encoder1_1.KPConv.kernel_points"));
    let buffers = m.named_buffers();
    assert_eq!(buffers.len(), 2 + 3 * 3);
    assert_eq!(buffers[0].0, "backbone.encoder1_1.KPConv.kernel_points");
    assert_eq!(buffers[0].1.dims(), &[15, 3]);
}

/// indoor-small with every kernel frame (global, local, cylindrical).
fn all_kernel_frames() -> [BackboneConfig; 3] {
    let global = crate::test_preset("indoor-small");
    let with = |kernel_frame| BackboneConfig {
        kernel_frame,
        ..global.clone()
    };
    let (local, cylindrical) = (with(KernelFrame::Local), with(KernelFrame::Cylindrical));
    [global, local, cylindrical]
}

#[test]
fn fused_inference_equals_the_generic_path() {
    all_kernel_frames().iter().for_each(fused_equals_generic);
}

fn fused_equals_generic(cfg: &BackboneConfig) {
    let (_, m) = model(cfg, 3);
    let pyr = inputs(cfg, &room(3000, 1));
    let a = m.forward(&pyr).unwrap();
    let b = m.forward_inference(&pyr).unwrap();
    assert_eq!(a.dense_feats.dims(), &[pyr.levels[0].points.len(), 128]);
    assert_eq!(
        a.superpoint_feats.dims(),
        &[pyr.levels[2].points.len(), 256]
    );
    let scale = max_abs(&a.dense_feats).max(1.0);
    assert!(max_abs_diff(&a.dense_feats, &b.dense_feats) / scale < 1e-4);
    assert!(max_abs_diff(&a.superpoint_feats, &b.superpoint_feats) / scale < 1e-4);
}

#[test]
fn deterministic_for_a_seed_and_any_thread_count() {
    let cfg = crate::test_preset("indoor-small");
    let pyr = inputs(&cfg, &room(2000, 2));
    let run = |threads: usize| {
        let (_, m) = model(&cfg, 11);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| m.forward_inference(&pyr).unwrap())
            .dense_feats
            .to_vec2::<f32>()
            .unwrap()
    };
    assert_eq!(run(1), run(2));
    // The custom ops run on candle's pool, whose size is fixed per process; run inside
    // one of its workers everything runs inline on that thread: one thread against all.
    // (Not through `run`: a rayon thread would call back into the busy pool.)
    let (_, m) = model(&cfg, 11);
    let serial = std::sync::Mutex::new(None);
    candle_core::utils::barrier_pool().execute(|tid| {
        if tid == 0 {
            let out = m.forward_inference(&pyr).unwrap().dense_feats;
            *serial.lock().unwrap() = Some(out.to_vec2::<f32>().unwrap());
        }
    });
    assert_eq!(serial.into_inner().unwrap().unwrap(), run(2));
    let (_, other) = model(&cfg, 12);
    assert_ne!(
        run(1),
        other
            .forward_inference(&pyr)
            .unwrap()
            .dense_feats
            .to_vec2::<f32>()
            .unwrap()
    );
}

#[test]
fn gradients_reach_every_trainable_tensor() {
    let cfg = crate::test_preset("indoor-small");
    let (map, m) = model(&cfg, 5);
    let pyr = inputs(&cfg, &room(1000, 3));
    let out = m.forward(&pyr).unwrap();
    let loss = (out.dense_feats.sqr().unwrap().mean_all().unwrap()
        + out.superpoint_feats.sqr().unwrap().mean_all().unwrap())
    .unwrap();
    let grads = loss.backward().unwrap();
    for (name, var) in map.data().lock().unwrap().iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("no gradient for {name}"));
        assert_eq!(g.dims(), var.dims(), "{name}");
    }
    let w = map.data().lock().unwrap()["backbone.encoder1_1.KPConv.weights"].clone();
    let g = grads
        .get(w.as_tensor())
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(g > 0.0);
}

#[test]
fn pyramid_of_the_wrong_depth_is_an_error() {
    let cfg = crate::test_preset("indoor-small");
    let (_, m) = model(&cfg, 0);
    let pyr = inputs(
        &crate::test_preset("outdoor-small"),
        &room(500, 4)
            .iter()
            .map(|p| [p[0] * 20.0, p[1] * 20.0, p[2] * 20.0])
            .collect::<Vec<_>>(),
    );
    assert!(matches!(m.forward(&pyr), Err(BackboneError::Pyramid(_))));
}

#[test]
fn fused_gradients_equal_the_generic_gradients() {
    all_kernel_frames()
        .iter()
        .for_each(fused_gradients_equal_generic);
}

fn fused_gradients_equal_generic(cfg: &BackboneConfig) {
    let (map, m) = model(cfg, 8);
    let pyr = inputs(cfg, &room(1200, 6));
    let grads = |path: KpConvPath| {
        let out = m.forward_with(&pyr, path).unwrap();
        let loss = (out.dense_feats.sqr().unwrap().mean_all().unwrap()
            + out.superpoint_feats.sin().unwrap().mean_all().unwrap())
        .unwrap();
        loss.backward().unwrap()
    };
    let (g, f) = (grads(KpConvPath::Generic), grads(KpConvPath::Fused));
    for (name, var) in map.data().lock().unwrap().iter() {
        let (a, b) = (
            g.get(var.as_tensor()).unwrap(),
            f.get(var.as_tensor()).unwrap(),
        );
        // Biases right before a GroupNorm get ~0 gradients: compare with an absolute floor.
        let scale = max_abs(a);
        let diff = max_abs_diff(a, b);
        assert!(
            diff <= 5e-3 * scale + 1e-5,
            "{name}: max diff {diff} at scale {scale}"
        );
    }
}

/// Dense features of `pts` and of `pts` turned by `turn`, row-matched by position:
/// the largest feature difference relative to the largest feature.
fn feature_change_under(
    cfg: &BackboneConfig,
    pts: &[[f32; 3]],
    turn: fn([f32; 3]) -> [f32; 3],
) -> f32 {
    let (_, m) = model(cfg, 21);
    let turned: Vec<[f32; 3]> = pts.iter().map(|&p| turn(p)).collect();
    let (a, b) = (inputs(cfg, pts), inputs(cfg, &turned));
    let (fa, fb) = (
        m.forward_inference(&a).unwrap(),
        m.forward_inference(&b).unwrap(),
    );
    let (va, vb) = (
        fa.dense_feats.to_vec2::<f32>().unwrap(),
        fb.dense_feats.to_vec2::<f32>().unwrap(),
    );
    // The turns are exact on the voxel grid: the same barycentres, turned (in any order).
    assert_eq!(fa.dense_points.len(), fb.dense_points.len());
    let key = |p: [f32; 3]| p.map(|c| (c * 1e4).round() as i64);
    let index: std::collections::HashMap<_, _> = fb
        .dense_points
        .iter()
        .enumerate()
        .map(|(i, &p)| (key(p), i))
        .collect();
    let (mut worst, mut scale) = (0f32, 0f32);
    for (i, &p) in fa.dense_points.iter().enumerate() {
        let j = index[&key(turn(p))];
        for (x, y) in va[i].iter().zip(&vb[j]) {
            worst = worst.max((x - y).abs());
            scale = scale.max(x.abs());
        }
    }
    worst / scale.max(1e-6)
}

#[test]
fn local_kernel_frames_make_the_features_independent_of_a_rotation() {
    // Quarter turns map the voxel grid onto itself, so the pyramid is the same point set
    // turned and any change of the features comes from the kernels alone.
    let pts = room(1500, 9);
    let about_x: fn([f32; 3]) -> [f32; 3] = |p| [p[0], -p[2], p[1]];
    let about_y: fn([f32; 3]) -> [f32; 3] = |p| [p[2], p[1], -p[0]];
    let about_z: fn([f32; 3]) -> [f32; 3] = |p| [-p[1], p[0], p[2]];
    let [_, local, cylindrical] = all_kernel_frames();
    for turn in [about_x, about_y, about_z] {
        for cfg in [&local, &cylindrical] {
            let change = feature_change_under(cfg, &pts, turn);
            assert!(
                change < 1e-3,
                "{:?} frames: features changed by {change}",
                cfg.kernel_frame
            );
        }
        let global = feature_change_under(&crate::test_preset("indoor-small"), &pts, turn);
        assert!(
            global > 0.05,
            "global frame: features changed only by {global}"
        );
    }
}
