//! `Fpfh`: voxelise a cloud, estimate normals, compute FPFH descriptors.

use d3former_common::geometry::{normal_of_neighbourhood, voxel_downsample, KdTree3};
use d3former_common::{Correspondences, PointCloud};
use rayon::prelude::*;

use crate::histogram::{fpfh, spfh, Neighbourhoods, FPFH_BINS};
use crate::{match_descriptors, FpfhConfig, FpfhError};

/// One described cloud.
///
/// # Shapes
/// `points`, `normals`: `[m, 3]` (the voxelised cloud); `descriptors`: `[m, 33]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Described {
    pub points: Vec<[f32; 3]>,
    pub normals: Vec<[f32; 3]>,
    pub descriptors: Vec<[f32; FPFH_BINS]>,
}

/// The FPFH stage: [`Fpfh::describe`] once per cloud, then [`Fpfh::match_descriptors`].
#[derive(Clone, Debug)]
pub struct Fpfh {
    cfg: FpfhConfig,
}

impl Fpfh {
    /// # Errors
    /// An invalid config (see [`FpfhConfig::validate`]).
    pub fn new(cfg: FpfhConfig) -> Result<Self, FpfhError> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    pub fn config(&self) -> &FpfhConfig {
        &self.cfg
    }

    /// Voxelises `cloud` at `voxel_size_m`, estimates PCA normals (radius
    /// `normal_radius_factor * v`, `max_nn_normal`) and computes FPFH descriptors
    /// (radius `feature_radius_factor * v`, `max_nn_feature`).
    ///
    /// One kd-tree search per point serves both: the sorted hybrid neighbourhood of the
    /// larger radius / limit contains the other as a prefix.
    ///
    /// # Shapes
    /// `cloud`: `[n, 3]` -> [`Described`] with `m <= n` points.
    ///
    /// # Errors
    /// Non-finite coordinates, a grid too large for the voxel size.
    pub fn describe(&self, cloud: &PointCloud) -> Result<Described, FpfhError> {
        let cfg = &self.cfg;
        let points = voxel_downsample(&cloud.points, cfg.voxel_size_m)?.points; // [m, 3]
        let tree = KdTree3::new(&points)?;
        let (rn, rf) = (cfg.normal_radius_m(), cfg.feature_radius_m());
        let radius = rn.max(rf);
        let k = cfg.max_nn_normal.max(cfg.max_nn_feature);
        let m = points.len();

        let mut nb = Neighbourhoods { k, counts: vec![0; m], index: vec![0; m * k], dist2: vec![0.0; m * k] };
        nb.index
            .par_chunks_mut(k)
            .zip(nb.dist2.par_chunks_mut(k))
            .zip(nb.counts.par_iter_mut())
            .zip(points.par_iter())
            .for_each_init(
                || Vec::with_capacity(4 * k),
                |buf, (((idx, d2), count), p)| {
                    tree.radius_into(p, radius, k, buf);
                    *count = buf.len() as u32;
                    for (slot, &(d, j)) in buf.iter().enumerate() {
                        idx[slot] = j;
                        d2[slot] = d;
                    }
                },
            );

        let (rn2, rf2) = (rn * rn, rf * rf);
        let normals: Vec<[f32; 3]> = (0..m)
            .into_par_iter()
            .map(|i| {
                let nbrs = nb.prefix(i, rn2, cfg.max_nn_normal).map(|(j, _)| points[j as usize]);
                normal_of_neighbourhood(&points[i], nbrs, cfg.normal_orientation)
            })
            .collect();
        let s = spfh(&points, &normals, &nb, rf2, cfg.max_nn_feature);
        let descriptors = fpfh(&s, &nb, rf2, cfg.max_nn_feature);
        Ok(Described { points, normals, descriptors })
    }

    /// Nearest neighbours in descriptor space between two described clouds, mutual if
    /// the config says so; `src` = first argument = the source cloud.
    pub fn match_descriptors(&self, src: &Described, tgt: &Described) -> Correspondences {
        match_descriptors(src, tgt, self.cfg.mutual)
    }
}
