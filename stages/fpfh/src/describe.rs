//! `Fpfh`: voxelise a cloud, estimate normals, compute FPFH descriptors.

use d3former_common::geometry::{
    normal_of_neighbourhood, voxel_downsample, KdTree3, NormalOrientation,
};
use d3former_common::{Correspondences, PointCloud};
use rayon::prelude::*;

use crate::histogram::{fpfh, spfh, Neighbourhoods, FPFH_BINS};
use crate::{match_descriptors, FpfhConfig, FpfhError};

/// `n` or `-n`, whichever points away from the mean of `neighbours` (the feature
/// neighbourhood of `p`): towards the convex side of the local surface. The sign then
/// follows the geometry, not the frame; on a plane (mean on the plane) the eigen-solver's
/// sign stays, as it would with any rule.
fn convex_side<'a>(
    n: [f32; 3],
    p: &[f32; 3],
    neighbours: impl Iterator<Item = &'a [f32; 3]>,
) -> [f32; 3] {
    let (mut mean, mut count) = ([0f64; 3], 0usize);
    for q in neighbours {
        for a in 0..3 {
            mean[a] += q[a] as f64;
        }
        count += 1;
    }
    let k = count.max(1) as f64;
    let dot: f64 = (0..3)
        .map(|a| n[a] as f64 * (p[a] as f64 - mean[a] / k))
        .sum();
    if dot < 0.0 {
        [-n[0], -n[1], -n[2]]
    } else {
        n
    }
}

/// The voxelised points, their normals and their neighbourhoods.
pub(crate) type Neighboured = (Vec<[f32; 3]>, Vec<[f32; 3]>, Neighbourhoods);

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
        let (points, normals, nb) = self.neighbourhoods(cloud)?;
        let rf2 = cfg.feature_radius_m() * cfg.feature_radius_m();
        let s = spfh(&points, &normals, &nb, rf2, cfg.max_nn_feature);
        let descriptors = fpfh(&s, &nb, rf2, cfg.max_nn_feature);
        Ok(Described {
            points,
            normals,
            descriptors,
        })
    }

    /// The voxelised points, their normals and the sorted neighbourhoods that serve both
    /// (what [`Fpfh::describe`] computes before the histograms).
    pub(crate) fn neighbourhoods(&self, cloud: &PointCloud) -> Result<Neighboured, FpfhError> {
        let cfg = &self.cfg;
        let points = voxel_downsample(&cloud.points, cfg.voxel_size_m)?.points; // [m, 3]
        let tree = KdTree3::new(&points)?;
        let (rn, rf) = (cfg.normal_radius_m(), cfg.feature_radius_m());
        let radius = rn.max(rf);
        let k = cfg.max_nn_normal.max(cfg.max_nn_feature);
        let m = points.len();

        let mut nb = Neighbourhoods {
            k,
            counts: vec![0; m],
            index: vec![0; m * k],
            dist2: vec![0.0; m * k],
        };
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
        let local = cfg.normal_orientation == NormalOrientation::LocalConvex;
        let normals: Vec<[f32; 3]> = (0..m)
            .into_par_iter()
            .map(|i| {
                let nbrs = nb
                    .prefix(i, rn2, cfg.max_nn_normal)
                    .map(|(j, _)| points[j as usize]);
                let n = normal_of_neighbourhood(&points[i], nbrs, cfg.normal_orientation);
                if local {
                    convex_side(
                        n,
                        &points[i],
                        nb.prefix(i, rf2, cfg.max_nn_feature)
                            .map(|(j, _)| &points[j as usize]),
                    )
                } else {
                    n
                }
            })
            .collect();
        Ok((points, normals, nb))
    }

    /// Nearest neighbours in descriptor space between two described clouds, mutual if
    /// the config says so; `src` = first argument = the source cloud.
    pub fn match_descriptors(&self, src: &Described, tgt: &Described) -> Correspondences {
        match_descriptors(src, tgt, self.cfg.mutual)
    }
}
