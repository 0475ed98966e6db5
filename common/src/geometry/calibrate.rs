//! Neighbour-limit calibration (GeoTransformer's `calibrate_neighbors_stack_mode`).

use rayon::prelude::*;

use super::{pyramid::stage_points, GeometryError, KdTree3, PyramidConfig};

/// The smallest limit `L` such that at least `keep` of the neighbourhoods have
/// `count <= L` (so they are not truncated). `0` for no counts.
pub fn neighbor_count_limit(counts: &[usize], keep: f32) -> usize {
    if counts.is_empty() {
        return 0;
    }
    let mut sorted = counts.to_vec();
    sorted.sort_unstable();
    // Need #(count <= L) >= keep * total, i.e. position ceil(keep * total) - 1.
    // The tolerance absorbs f32 -> f64 rounding of `keep` (0.8f32 > 0.8).
    let need = ((keep as f64) * sorted.len() as f64 - 1e-6).ceil().max(1.0) as usize;
    sorted[need.min(sorted.len()) - 1]
}

/// Per stage, the smallest same-level neighbour limit that keeps `keep` (GeoTransformer:
/// 0.8) of all neighbourhoods of all `clouds` untruncated. Neighbourhoods count the
/// point itself. `cfg.neighbor_limits` is ignored.
///
/// # Shapes
/// `clouds`: raw clouds `[n_c, 3]` -> `[cfg.num_stages]` limits.
///
/// # Errors
/// An invalid config, `keep` outside (0, 1], non-finite points.
pub fn calibrate_neighbor_limits(
    clouds: &[&[[f32; 3]]],
    cfg: &PyramidConfig,
    keep: f32,
) -> Result<Vec<usize>, GeometryError> {
    let probe = PyramidConfig {
        neighbor_limits: vec![0; cfg.num_stages],
        ..cfg.clone()
    };
    probe.validate()?;
    if !(keep > 0.0 && keep <= 1.0) {
        return Err(GeometryError::InvalidConfig {
            reason: format!("keep ratio {keep} outside (0, 1]"),
        });
    }
    let mut counts: Vec<Vec<usize>> = vec![Vec::new(); cfg.num_stages];
    for cloud in clouds {
        let stages = stage_points(cloud, &probe)?;
        for (i, pts) in stages.iter().enumerate() {
            let (_, radius, _) = probe.stage_sizes(i);
            let tree = KdTree3::new(pts)?;
            let c: Vec<usize> = pts
                .par_iter()
                .map(|p| tree.radius_count(p, radius))
                .collect();
            counts[i].extend(c);
        }
    }
    Ok(counts
        .iter()
        .map(|c| neighbor_count_limit(c, keep))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_is_the_keep_quantile() {
        // 10 counts 1..=10: 80% untruncated needs L = 8.
        let c: Vec<usize> = (1..=10).collect();
        assert_eq!(neighbor_count_limit(&c, 0.8), 8);
        assert_eq!(neighbor_count_limit(&c, 1.0), 10);
        assert_eq!(neighbor_count_limit(&c, 0.05), 1);
        assert_eq!(neighbor_count_limit(&[], 0.8), 0);
    }

    #[test]
    fn calibration_on_a_grid() {
        // 10 x 10 x 1 grid of spacing 1 voxelised at 1: interior points have 5
        // neighbours within r = 1.2 (itself + 4), edges 4, corners 3.
        let pts: Vec<[f32; 3]> = (0..100)
            .map(|i| [(i % 10) as f32 + 0.5, (i / 10) as f32 + 0.5, 0.5])
            .collect();
        let cfg = PyramidConfig {
            num_stages: 1,
            init_voxel_size: 1.0,
            init_radius: 1.2,
            init_sigma: 1.0,
            neighbor_limits: vec![],
        };
        assert_eq!(
            calibrate_neighbor_limits(&[&pts], &cfg, 0.8).unwrap(),
            vec![5]
        );
        // 64 interior + 32 edge + 4 corner: keep 0.3 -> the 30th smallest = 4.
        assert_eq!(
            calibrate_neighbor_limits(&[&pts], &cfg, 0.3).unwrap(),
            vec![4]
        );
        assert!(calibrate_neighbor_limits(&[&pts], &cfg, 0.0).is_err());
    }
}
