//! Seed inputs: small valid files of every format, written by the project's own writers
//! and encoders (and by the Python fixture scripts for LAS / LAZ / E57 / MCAP, which use
//! other implementations), plus cut-down copies of the real files in `../shared/data`.
//! libFuzzer grows the corpus from them; `fuzz/run.sh seeds` writes them.

use std::path::Path;
use std::process::Command;

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor};
use d3former_common::io::{
    write_npy_cloud, write_npy_f64, write_ply, write_ply_rgb, write_velodyne,
};
use d3former_common::{Correspondences, PointCloud, Transform};
use d3former_fpfh::{Described, FPFH_BINS};
use d3former_msg::{MsgHeader, MsgKind, StageId};
use d3former_pipeline::codec::{self, Captured, Envelope};
use d3former_pose::RegistrationResult;

use crate::message_bytes;

/// A small cloud: a tilted 4 x 3 grid.
fn grid() -> PointCloud {
    PointCloud::new(
        (0..12)
            .map(|i| {
                let (x, y) = ((i % 4) as f32 * 0.1, (i / 4) as f32 * 0.1);
                [x, y, 0.3 * x - 0.2 * y + 1.0]
            })
            .collect(),
    )
}

/// Writes every seed under `corpus/<target>/seed-*`; how many. `shared` is the folder of
/// the real scans (`../shared/data`); `fixtures` the Python fixture scripts.
pub fn write_seeds(corpus: &Path, shared: &Path, fixtures: &Path) -> Result<usize> {
    let tmp = tempfile::tempdir()?;
    let t = tmp.path();
    let mut n = 0;
    let mut put = |target: &str, name: &str, bytes: &[u8]| -> Result<()> {
        let dir = corpus.join(target);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join(format!("seed-{name}")), bytes)?;
        n += 1;
        Ok(())
    };
    let cloud = grid();
    let read = |p: &Path| std::fs::read(p).with_context(|| format!("read {}", p.display()));
    let head = |p: &Path, k: usize| -> Result<Vec<u8>> {
        let b = read(p)?;
        Ok(b[..k.min(b.len())].to_vec())
    };

    // Clouds written by our writers.
    write_ply(&t.join("a.ply"), &cloud)?;
    put("ply", "binary", &read(&t.join("a.ply"))?)?;
    write_ply_rgb(&t.join("c.ply"), &cloud, &vec![[10, 20, 30]; cloud.len()])?;
    put("ply", "rgb", &read(&t.join("c.ply"))?)?;
    put(
        "ply",
        "ascii-list",
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
          property list uchar int f\nproperty float z\nelement face 1\nproperty list uchar int v\n\
          end_header\n1 2 2 7 7 3\n4 5 0 6\n3 0 1 1\n",
    )?;
    put(
        "ply",
        "kpconv-kernel",
        &read(&shared.join("kpconv/k_015_center_3D.ply"))?,
    )?;
    write_npy_cloud(&t.join("a.npy"), &cloud)?;
    put("npy", "f32", &read(&t.join("a.npy"))?)?;
    let flat: Vec<f64> = cloud.points.iter().flatten().map(|&v| v as f64).collect();
    write_npy_f64(&t.join("b.npy"), &[cloud.len(), 3], &flat)?;
    put("npy", "f64", &read(&t.join("b.npy"))?)?;
    put(
        "npy",
        "real-transform",
        &read(&shared.join("real/3dmatch-redkitchen-0-6/T_target_source.npy"))?,
    )?;
    write_velodyne(&t.join("a.bin"), &cloud, Some(&vec![0.5; cloud.len()]))?;
    put("velodyne", "grid", &read(&t.join("a.bin"))?)?;
    put("xyz", "xyz", b"0 0 1\n0.1 0 1.03\n0.2, 0.1, 1.04\n")?;
    put(
        "xyz",
        "pts",
        b"3\n0 0 1 7 1 2 3\n0.1 0 1.03 7 1 2 3\n0.2 0.1 1.04 7 1 2 3\n",
    )?;
    put("xyz", "xyzn", b"0 0 1 0 0 1\n0.1 0 1.03 0 0 1\n")?;

    // PCD: ASCII, binary, LZF-compressed, and the real LiDAR file's header with a few points.
    let le = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    put(
        "pcd",
        "ascii",
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n\
          WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\n4 nan 6\n",
    )?;
    let mut pcd_bin = b"FIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n".to_vec();
    pcd_bin.extend(le(&[1.0, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 0.25]));
    put("pcd", "binary", &pcd_bin)?;
    // binary_compressed: sizes, then LZF data; a literal run (control byte 23 = 24 bytes).
    let mut pcd_lzf =
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n"
            .to_vec();
    pcd_lzf.extend_from_slice(&25u32.to_le_bytes());
    pcd_lzf.extend_from_slice(&24u32.to_le_bytes());
    pcd_lzf.push(23);
    pcd_lzf.extend(le(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]));
    put("pcd", "lzf", &pcd_lzf)?;
    let real = read(&shared.join("real/lidar-urban-pair/source.pcd"))?;
    if let Some(end) = real.windows(5).position(|w| w == b"DATA ").and_then(|at| {
        real[at..]
            .iter()
            .position(|&c| c == b'\n')
            .map(|k| at + k + 1)
    }) {
        put(
            "pcd",
            "real-header-cut",
            &real[..(end + 256).min(real.len())],
        )?;
    }

    // Benchmark and transform files, cut from the real ones.
    let bench = shared.join("real/3dmatch-benchmark-redkitchen");
    put("gt_files", "gt-log", &head(&bench.join("gt.log"), 5 * 80)?)?;
    put(
        "gt_files",
        "gt-info",
        &head(&bench.join("gt.info"), 2 * 7 * 90)?,
    )?;
    put(
        "gt_files",
        "gt-overlap",
        &head(&bench.join("gt_overlap.log"), 200)?,
    )?;
    put(
        "transform",
        "real-txt",
        &read(&shared.join("real/3dmatch-redkitchen-0-6/T_target_source.txt"))?,
    )?;
    put(
        "transform",
        "real-npy",
        &read(&shared.join("real/3dmatch-redkitchen-0-6/T_target_source.npy"))?,
    )?;
    put("transform", "three-rows", b"1 0 0 0.5\n0 1 0 0\n0 0 1 -2\n")?;
    put(
        "kitti_text",
        "poses",
        b"1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0.8 0 1 0 0.01 0 0 1 1.2e-2\n",
    )?;
    put(
        "kitti_text",
        "calib",
        b"P0: 7.1e2 0 6.0e2 0 0 7.1e2 1.8e2 0 0 0 1 0\nTr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
    )?;
    put("kitti_text", "pairs", b"0 0 11\n0 11 22\n8 100 110\n")?;

    // Configs: the repository's own.
    let root = fixtures.join("../..");
    for dir in ["configs", "configs/train", "configs/synth"] {
        let mut files: Vec<_> = std::fs::read_dir(root.join(dir))
            .with_context(|| format!("list {dir}"))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        for f in files {
            let name = format!("{}-{}", dir.replace('/', "-"), crate::file_name(&f));
            put("configs", &name, &read(&f)?)?;
        }
    }
    put(
        "configs",
        "pipeline-example",
        d3former_pipeline::EXAMPLE_TOML.as_bytes(),
    )?;

    // Weights: safetensors files with the preset's names at wrong and right shapes.
    let w1 = Tensor::zeros((2, 3), candle_core::DType::F32, &Device::Cpu)?;
    let w2 = Tensor::ones(4, candle_core::DType::F32, &Device::Cpu)?;
    let mut names: Vec<String> =
        d3former_model::expected_shapes(&d3former_model::ModelConfig::preset("indoor-small")?)?
            .into_keys()
            .collect();
    names.sort();
    let pick = [names[0].clone(), names[names.len() / 2].clone()];
    candle_core::safetensors::save(
        &[(pick[0].clone(), w1), (pick[1].clone(), w2)]
            .into_iter()
            .collect(),
        t.join("w.safetensors"),
    )?;
    put("weights", "two-tensors", &read(&t.join("w.safetensors"))?)?;

    // Tensor messages, encoded by the stages' own encoders.
    let base = MsgHeader {
        pair_id: 7,
        cloud_id: 3,
        ..MsgHeader::default()
    };
    let env = |kind| Envelope {
        base: &base,
        kind,
        sender: StageId::Source,
        time: None,
    };
    let out = Captured::new("seed");
    codec::send_cloud(&out, env(MsgKind::Data), &cloud)?;
    let described = Described {
        points: cloud.points.clone(),
        normals: vec![[0.0, 0.0, 1.0]; cloud.len()],
        descriptors: vec![[1.0 / FPFH_BINS as f32; FPFH_BINS]; cloud.len()],
    };
    codec::send_features(
        &out,
        env(MsgKind::Data),
        &d3former_model::CloudFeatures::Fpfh(described),
    )?;
    let feats = Tensor::ones((3, 4), candle_core::DType::F32, &Device::Cpu)?;
    codec::send_fedl(&out, env(MsgKind::Data), &feats, &feats)?;
    codec::send_corr(
        &out,
        env(MsgKind::Data),
        &Correspondences {
            src: cloud.points[..4].to_vec(),
            tgt: cloud.points[4..8].to_vec(),
            weights: vec![1.0; 4],
            patch: vec![0, 0, 1, 1],
        },
    )?;
    codec::send_result(
        &out,
        env(MsgKind::Data),
        &RegistrationResult {
            t_target_source: Transform::identity(),
            num_inliers: 4,
            inlier_rmse_m: 0.01,
            num_correspondences: 4,
            num_hypotheses: 10,
            num_hypotheses_scored: 9,
            refine_iters: 2,
        },
    )?;
    codec::send_error(&out, &base, StageId::Source, None, "no points")?;
    codec::send_empty(&out, env(MsgKind::Data))?;
    for (i, (h, blocks)) in out.messages.borrow().iter().enumerate() {
        put("msg", &format!("encoded-{i}"), &message_bytes(h, blocks))?;
    }

    // Other implementations: laspy / lazrs / pye57 and the Python mcap writer.
    let npy = t.join("a.npy");
    let python = |args: &[&str]| -> Result<()> {
        let status = Command::new("python3")
            .args(args)
            .status()
            .context("python3")?;
        if !status.success() {
            bail!("python3 {args:?} failed");
        }
        Ok(())
    };
    let scans = fixtures.join("make_scans.py");
    let mcap = fixtures.join("make_mcap.py");
    let s = |p: &Path| p.to_string_lossy().into_owned();
    for (kind, target, file) in [("las", "las", "a.las"), ("laz", "las", "a.laz")] {
        python(&[
            &s(&scans),
            kind,
            &s(&t.join(file)),
            &s(&npy),
            &s(&t.join("same.npy")),
        ])?;
        put(target, kind, &read(&t.join(file))?)?;
    }
    python(&[&s(&scans), "e57", &s(&t.join("a.e57")), &s(&npy)])?;
    put("e57", "pye57", &read(&t.join("a.e57"))?)?;
    for kind in ["foxglove-protobuf", "foxglove-json", "ros2"] {
        let f = t.join(format!("{kind}.mcap"));
        python(&[&s(&mcap), kind, &s(&f), &s(&npy), &s(&npy)])?;
        put("mcap", kind, &read(&f)?)?;
    }
    Ok(n)
}
