//! Voxel-grid subsampling that keeps each voxel's barycentre.

use rayon::prelude::*;

use super::{check_points, GeometryError};

/// Bits per axis in the packed voxel key (3 x 21 = 63 bits).
const KEY_BITS: u32 = 21;
const MAX_CELLS: f64 = (1u64 << KEY_BITS) as f64;

/// The result of [`voxel_downsample`].
///
/// # Shapes
/// `points`: `[m, 3]` voxel barycentres; `counts`: `[m]` input points per voxel;
/// `voxel_of_point`: `[n]`, the output index (row of `points`) of every input point.
///
/// Voxels are ordered by their integer grid key `(iz, iy, ix)` (lexicographic, with
/// the grid origin at `floor(min / v) * v`), so the order does not depend on the input
/// order or on the thread count.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VoxelGrid {
    pub points: Vec<[f32; 3]>,
    pub counts: Vec<u32>,
    pub voxel_of_point: Vec<u32>,
}

/// Subsamples `points` on a grid of cubic voxels of side `voxel_size_m`, keeping the
/// barycentre (mean, accumulated in `f64` in input order) of the points of each voxel.
///
/// An empty input gives an empty grid.
///
/// # Errors
/// [`GeometryError::InvalidVoxelSize`] for a voxel `<= 0` or non-finite,
/// [`GeometryError::NonFinitePoint`] for a NaN/inf coordinate,
/// [`GeometryError::GridTooLarge`] when the cloud spans more than 2^21 voxels on an axis.
pub fn voxel_downsample(
    points: &[[f32; 3]],
    voxel_size_m: f32,
) -> Result<VoxelGrid, GeometryError> {
    if !(voxel_size_m > 0.0 && voxel_size_m.is_finite()) {
        return Err(GeometryError::InvalidVoxelSize { voxel_size_m });
    }
    check_points(points)?;
    if points.is_empty() {
        return Ok(VoxelGrid::default());
    }
    let v = voxel_size_m as f64;
    // Integer cell of a coordinate; the origin floor(min/v)*v makes the local cell
    // floor(c/v) - floor(min/v).
    let cell = |c: f32| (c as f64 / v).floor();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            let c = cell(p[a]);
            lo[a] = lo[a].min(c);
            hi[a] = hi[a].max(c);
        }
    }
    for a in 0..3 {
        let cells = hi[a] - lo[a] + 1.0;
        if cells >= MAX_CELLS {
            return Err(GeometryError::GridTooLarge {
                axis: a,
                cells,
                voxel_size_m,
            });
        }
    }
    // [n] (packed key, input index); the index makes the sort total and stable.
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let ix = (cell(p[0]) - lo[0]) as u64;
            let iy = (cell(p[1]) - lo[1]) as u64;
            let iz = (cell(p[2]) - lo[2]) as u64;
            ((iz << (2 * KEY_BITS)) | (iy << KEY_BITS) | ix, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();

    // Run starts: [m + 1] offsets into `keyed`.
    let mut starts = Vec::with_capacity(keyed.len() / 2 + 2);
    starts.push(0usize);
    for i in 1..keyed.len() {
        if keyed[i].0 != keyed[i - 1].0 {
            starts.push(i);
        }
    }
    starts.push(keyed.len());
    let num_voxels = starts.len() - 1;

    let (centres, counts): (Vec<[f32; 3]>, Vec<u32>) = (0..num_voxels)
        .into_par_iter()
        .map(|j| {
            let run = &keyed[starts[j]..starts[j + 1]];
            let mut sum = [0f64; 3];
            for &(_, i) in run {
                let p = points[i as usize];
                for a in 0..3 {
                    sum[a] += p[a] as f64;
                }
            }
            let n = run.len() as f64;
            (
                [
                    (sum[0] / n) as f32,
                    (sum[1] / n) as f32,
                    (sum[2] / n) as f32,
                ],
                run.len() as u32,
            )
        })
        .unzip();

    let mut voxel_of_point = vec![0u32; points.len()];
    for j in 0..num_voxels {
        for &(_, i) in &keyed[starts[j]..starts[j + 1]] {
            voxel_of_point[i as usize] = j as u32;
        }
    }
    Ok(VoxelGrid {
        points: centres,
        counts,
        voxel_of_point,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn barycentres_counts_and_membership() {
        // Two points in cell (0,0,0), one in (1,0,0) and one in (0,0,1) at v = 1.
        let pts = [
            [0.2, 0.2, 0.2],
            [1.5, 0.5, 0.5],
            [0.4, 0.6, 0.8],
            [0.5, 0.5, 1.5],
        ];
        let g = voxel_downsample(&pts, 1.0).unwrap();
        // Order by (iz, iy, ix): (0,0,0), (0,0,1)=x-cell 1, then z-cell 1.
        assert_eq!(g.counts, vec![2, 1, 1]);
        let c0 = g.points[0];
        assert!(
            (c0[0] - 0.3).abs() < 1e-6 && (c0[1] - 0.4).abs() < 1e-6 && (c0[2] - 0.5).abs() < 1e-6
        );
        assert_eq!(g.points[1], [1.5, 0.5, 0.5]);
        assert_eq!(g.points[2], [0.5, 0.5, 1.5]);
        assert_eq!(g.voxel_of_point, vec![0, 1, 0, 2]);
    }

    #[test]
    fn origin_is_floor_of_min_and_negative_coordinates_work() {
        // At v = 0.5: -0.1 and -0.4 share cell -1; 0.1 is cell 0.
        let pts = [[-0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [-0.4, 0.0, 0.0]];
        let g = voxel_downsample(&pts, 0.5).unwrap();
        assert_eq!(g.counts, vec![2, 1]);
        assert!((g.points[0][0] + 0.25).abs() < 1e-6);
        assert_eq!(g.voxel_of_point, vec![0, 1, 0]);
    }

    #[test]
    fn output_is_independent_of_input_order() {
        let pts: Vec<[f32; 3]> = (0..500)
            .map(|i| {
                [
                    (i as f32 * 0.37).sin(),
                    (i as f32 * 0.11).cos(),
                    i as f32 * 0.003,
                ]
            })
            .collect();
        let mut rev = pts.clone();
        rev.reverse();
        let a = voxel_downsample(&pts, 0.2).unwrap();
        let b = voxel_downsample(&rev, 0.2).unwrap();
        assert_eq!(a.counts, b.counts);
        for (p, q) in a.points.iter().zip(&b.points) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-6);
            }
        }
        assert_eq!(a.counts.iter().sum::<u32>(), 500);
    }

    #[test]
    fn bad_voxel_and_points_are_typed_errors() {
        let pts = [[0.0, 0.0, 0.0]];
        for v in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            assert!(matches!(
                voxel_downsample(&pts, v),
                Err(GeometryError::InvalidVoxelSize { .. })
            ));
        }
        let bad = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
        assert!(matches!(
            voxel_downsample(&bad, 1.0),
            Err(GeometryError::NonFinitePoint { index: 1, .. })
        ));
        let huge = [[0.0, 0.0, 0.0], [1e6, 0.0, 0.0]];
        assert!(matches!(
            voxel_downsample(&huge, 1e-3),
            Err(GeometryError::GridTooLarge { axis: 0, .. })
        ));
        assert_eq!(voxel_downsample(&[], 1.0).unwrap(), VoxelGrid::default());
    }
}
