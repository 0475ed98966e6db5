//! PCA surface normals (radius + max neighbours, as Open3D's `KDTreeSearchParamHybrid`),
//! oriented deterministically.

use nalgebra::Matrix3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{check_points, eigen3::smallest_eigenvector, GeometryError, KdTree3};

/// Which way a normal's sign is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum NormalOrientation {
    /// Flip every normal so that it points towards this viewpoint (the sensor).
    TowardsViewpoint([f32; 3]),
    /// Keep the sign the eigen-solver gives (deterministic, but not consistent).
    Unoriented,
    /// Away from the mean of a larger neighbourhood of the point (the convex side of the
    /// local surface): a function of the geometry alone, so the same surface gets the same
    /// sign whatever rigid motion was applied to the cloud first. Needs the larger
    /// neighbourhood, so it is resolved by the describer (FPFH: its feature radius); here
    /// it keeps the eigen-solver's sign.
    LocalConvex,
}

/// Normal estimation parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormalConfig {
    /// Neighbourhood radius (strict).
    pub radius_m: f32,
    /// At most this many nearest neighbours (the point itself included).
    pub max_nn: usize,
    /// Default: towards the origin, where a scan's sensor usually is.
    pub orientation: NormalOrientation,
}

impl NormalConfig {
    /// `radius_m`, 30 neighbours, oriented towards the origin.
    pub fn new(radius_m: f32) -> Self {
        Self {
            radius_m,
            max_nn: 30,
            orientation: NormalOrientation::TowardsViewpoint([0.0; 3]),
        }
    }
}

/// The PCA normal of one neighbourhood: the eigenvector of the smallest eigenvalue of
/// the neighbours' covariance (computed in `f64`), oriented as asked for `point`.
///
/// Fewer than 3 neighbours give `[0, 0, 1]` (as Open3D) before orientation.
pub fn normal_of_neighbourhood(
    point: &[f32; 3],
    neighbours: impl Iterator<Item = [f32; 3]> + Clone,
    orientation: NormalOrientation,
) -> [f32; 3] {
    let mut n = 0usize;
    let mut mean = [0f64; 3];
    for p in neighbours.clone() {
        n += 1;
        for a in 0..3 {
            mean[a] += p[a] as f64;
        }
    }
    let mut normal = [0.0f64, 0.0, 1.0];
    if n >= 3 {
        for m in &mut mean {
            *m /= n as f64;
        }
        let mut c = Matrix3::<f64>::zeros();
        for p in neighbours {
            let d = [
                p[0] as f64 - mean[0],
                p[1] as f64 - mean[1],
                p[2] as f64 - mean[2],
            ];
            for r in 0..3 {
                for s in r..3 {
                    c[(r, s)] += d[r] * d[s];
                }
            }
        }
        for r in 0..3 {
            for s in 0..r {
                c[(r, s)] = c[(s, r)];
            }
        }
        let (v, _) = smallest_eigenvector(&c);
        normal = [v.x, v.y, v.z];
    }
    if let NormalOrientation::TowardsViewpoint(vp) = orientation {
        let dot: f64 = (0..3)
            .map(|a| normal[a] * (vp[a] as f64 - point[a] as f64))
            .sum();
        if dot < 0.0 {
            normal = [-normal[0], -normal[1], -normal[2]];
        }
    }
    [normal[0] as f32, normal[1] as f32, normal[2] as f32]
}

/// Normals of every point of `points`.
///
/// # Shapes
/// `points`: `[n, 3]` -> `[n, 3]` unit normals.
///
/// # Errors
/// Non-finite points, a radius `<= 0` or non-finite.
pub fn estimate_normals(
    points: &[[f32; 3]],
    cfg: &NormalConfig,
) -> Result<Vec<[f32; 3]>, GeometryError> {
    check_points(points)?;
    let tree = KdTree3::new(points)?;
    estimate_normals_with_tree(&tree, points, cfg)
}

/// [`estimate_normals`] with a tree already built over `points`.
pub fn estimate_normals_with_tree(
    tree: &KdTree3,
    points: &[[f32; 3]],
    cfg: &NormalConfig,
) -> Result<Vec<[f32; 3]>, GeometryError> {
    if !(cfg.radius_m > 0.0 && cfg.radius_m.is_finite()) {
        return Err(GeometryError::InvalidRadius {
            radius_m: cfg.radius_m,
        });
    }
    Ok(points
        .par_iter()
        .map_init(
            || Vec::with_capacity(cfg.max_nn * 2),
            |buf, p| {
                tree.radius_into(p, cfg.radius_m, cfg.max_nn, buf);
                normal_of_neighbourhood(
                    p,
                    buf.iter().map(|&(_, j)| points[j as usize]),
                    cfg.orientation,
                )
            },
        )
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_normals_point_to_the_viewpoint() {
        // A tilted plane z = 0.5 x + 2 sampled on a grid; viewpoint at the origin (below).
        let pts: Vec<[f32; 3]> = (0..400)
            .map(|i| {
                let (x, y) = ((i % 20) as f32 * 0.05, (i / 20) as f32 * 0.05);
                [x, y, 0.5 * x + 2.0]
            })
            .collect();
        let ns = estimate_normals(&pts, &NormalConfig::new(0.12)).unwrap();
        let k = 1.0 / (1.25f32).sqrt();
        for n in &ns {
            // True normal +-(-0.5, 0, 1)/|.|; towards the origin means negative z.
            assert!(
                (n[0] - 0.5 * k).abs() < 1e-4 && n[1].abs() < 1e-4 && (n[2] + k).abs() < 1e-4,
                "{n:?}"
            );
        }
        let up = NormalConfig {
            orientation: NormalOrientation::TowardsViewpoint([0.0, 0.0, 10.0]),
            ..NormalConfig::new(0.12)
        };
        assert!(estimate_normals(&pts, &up)
            .unwrap()
            .iter()
            .all(|n| n[2] > 0.0));
    }

    #[test]
    fn too_few_neighbours_and_bad_radius() {
        let pts = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]];
        let ns = estimate_normals(
            &pts,
            &NormalConfig {
                orientation: NormalOrientation::Unoriented,
                ..NormalConfig::new(1.0)
            },
        )
        .unwrap();
        assert_eq!(ns, vec![[0.0, 0.0, 1.0]; 2]);
        assert!(matches!(
            estimate_normals(&pts, &NormalConfig::new(-1.0)),
            Err(GeometryError::InvalidRadius { .. })
        ));
    }
}
