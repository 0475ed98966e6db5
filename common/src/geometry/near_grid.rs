//! The nearest point within a fixed radius, on a hashed grid of cubic cells at least as
//! large as the radius: a point closer than the radius lies in the query's cell or one of
//! its 26 neighbours, so one query reads at most 27 cells.
//!
//! Why not the kd-tree: the fitness evaluation (`d3former_model::fitness`) asks, for every
//! point of a whole source cloud, for its nearest target point within the correspondence
//! threshold. On the real LiDAR pair (70 k points a side, threshold 0.6 m) kiddo's
//! `nearest_one` took 1-1.5 us a query per core, the largest stage of `register --method
//! fpfh` (`cargo bench -p d3former-common --bench nearest`). Here a query scans its own
//! cell (contiguous points, sorted by cell) and then only the neighbour cells whose box is
//! closer than the best distance so far, which in dense regions (hundreds of points per
//! cell near the sensor) is none of them.

use std::collections::HashMap;

use rayon::prelude::*;
use rustc_hash::FxBuildHasher;

use super::{check_points, GeometryError};

/// Cell coordinates beyond this (in cells) are refused: `floor(c / cell)` then fits an
/// `i32` with room for the neighbours' `+- 1`.
const MAX_CELL: f64 = (1u64 << 30) as f64;

/// A cell's integer coordinates.
type Cell = [i32; 3];

/// Points sorted by cell, with each occupied cell's range.
pub struct NearGrid {
    radius_m: f64,
    cell_m: f64,
    /// The points sorted by cell, one array per axis (so a cell's scan vectorises).
    xyz: [Vec<f32>; 3],
    cells: HashMap<Cell, (u32, u32), FxBuildHasher>,
}

impl NearGrid {
    /// A grid over `points` for queries of radius `radius_m` (cells 0.1 % larger than the
    /// radius, so that the rounding of a coordinate to its cell cannot push a point within
    /// the radius two cells away).
    ///
    /// # Errors
    /// [`GeometryError::InvalidRadius`], [`GeometryError::NonFinitePoint`],
    /// [`GeometryError::TooManyPoints`], and [`GeometryError::GridTooLarge`] for a point
    /// more than 2^30 cells from the origin.
    pub fn new(points: &[[f32; 3]], radius_m: f64) -> Result<Self, GeometryError> {
        if !(radius_m > 0.0 && radius_m.is_finite()) {
            return Err(GeometryError::InvalidRadius {
                radius_m: radius_m as f32,
            });
        }
        check_points(points)?;
        let cell_m = radius_m * 1.001;
        for p in points {
            if let Some(axis) = (0..3).find(|&a| (p[a] as f64 / cell_m).abs() >= MAX_CELL) {
                return Err(GeometryError::GridTooLarge {
                    axis,
                    cells: (p[axis] as f64 / cell_m).abs(),
                    voxel_size_m: cell_m as f32,
                });
            }
        }
        // (cell as (z, y, x), input index): the index keeps the sort total.
        let mut keyed: Vec<(Cell, u32)> = points
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let c = cell_of(p, cell_m);
                ([c[2], c[1], c[0]], i as u32)
            })
            .collect();
        keyed.par_sort_unstable();
        let xyz: [Vec<f32>; 3] =
            std::array::from_fn(|a| keyed.iter().map(|&(_, i)| points[i as usize][a]).collect());
        let mut cells = HashMap::with_capacity_and_hasher(keyed.len() / 4 + 1, FxBuildHasher);
        let mut lo = 0;
        for i in 1..=keyed.len() {
            if i == keyed.len() || keyed[i].0 != keyed[lo].0 {
                let [z, y, x] = keyed[lo].0;
                cells.insert([x, y, z], (lo as u32, i as u32));
                lo = i;
            }
        }
        Ok(NearGrid {
            radius_m,
            cell_m,
            xyz,
            cells,
        })
    }

    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    pub fn len(&self) -> usize {
        self.xyz[0].len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The least `dist2(q, p)` over the points `lo..hi`, or `best` if none is less: eight
    /// at a time in lanes (`dist2`'s operations per lane, so the same bits; the minimum of
    /// non-negative values does not depend on the order it is taken in).
    #[inline]
    fn scan(&self, q: &[f32; 3], lo: usize, hi: usize, best: f32) -> f32 {
        const L: usize = 8;
        let [xs, ys, zs] = &self.xyz;
        let (xs, ys, zs) = (&xs[lo..hi], &ys[lo..hi], &zs[lo..hi]);
        let mut lanes = [best; L];
        let whole = xs.len() / L * L;
        for i in (0..whole).step_by(L) {
            let (x, y, z) = (&xs[i..i + L], &ys[i..i + L], &zs[i..i + L]);
            for l in 0..L {
                let d2 = super::dist2(q, &[x[l], y[l], z[l]]);
                lanes[l] = if d2 < lanes[l] { d2 } else { lanes[l] };
            }
        }
        let less = |m: f32, x: f32| if x < m { x } else { m };
        let tail = (whole..xs.len()).map(|i| super::dist2(q, &[xs[i], ys[i], zs[i]]));
        lanes.into_iter().chain(tail).fold(best, less)
    }

    /// The least squared distance from `q` to a grid point, when one is within the radius
    /// (`d2 < radius^2` in `f64`; `None` otherwise). Computed as [`super::dist2`] computes it, so it is the bits a
    /// kd-tree's nearest neighbour gives whenever that one is within the radius.
    pub fn nearest_d2(&self, q: &[f32; 3]) -> Option<f32> {
        if !q.iter().all(|x| x.is_finite()) {
            return None;
        }
        let c = cell_of(q, self.cell_m);
        let r2 = self.radius_m * self.radius_m;
        // The query's offsets from its cell's lower faces, and to the upper faces.
        let below: [f64; 3] = std::array::from_fn(|a| q[a] as f64 - c[a] as f64 * self.cell_m);
        let above: [f64; 3] = std::array::from_fn(|a| self.cell_m - below[a]);
        let mut best = f32::INFINITY;
        let scan = |cell: Cell, best: &mut f32| {
            if let Some(&(lo, hi)) = self.cells.get(&cell) {
                *best = self.scan(q, lo as usize, hi as usize, *best);
            }
        };
        scan(c, &mut best);
        for dz in -1i32..=1 {
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    if dx == 0 && dy == 0 && dz == 0 {
                        continue;
                    }
                    // The squared distance from `q` to that cell's box: a lower bound of
                    // every distance in it. With a margin far above the rounding of the
                    // points' `dist2`, a cell is skipped only when nothing in it can beat
                    // the best distance or fall within the radius.
                    let gap = |d: i32, a: usize| match d {
                        -1 => below[a].max(0.0),
                        1 => above[a].max(0.0),
                        _ => 0.0,
                    };
                    let box2 = gap(dx, 0).powi(2) + gap(dy, 1).powi(2) + gap(dz, 2).powi(2);
                    if box2 * (1.0 - 1e-5) >= r2.min(best as f64) {
                        continue;
                    }
                    scan([c[0] + dx, c[1] + dy, c[2] + dz], &mut best);
                }
            }
        }
        ((best as f64) < r2).then_some(best)
    }
}

/// The cell of `p`. The grid's points are within `MAX_CELL` cells of the origin
/// ([`NearGrid::new`] checks); a query farther out is clamped just beyond that, where its
/// cell and its neighbours hold nothing (and `+- 1` cannot overflow).
#[inline]
fn cell_of(p: &[f32; 3], cell_m: f64) -> Cell {
    std::array::from_fn(|a| {
        (p[a] as f64 / cell_m)
            .floor()
            .clamp(-MAX_CELL - 4.0, MAX_CELL + 4.0) as i32
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::KdTree3;
    use rand::{Rng, SeedableRng};

    /// A dense cluster, a sparse spread and points on cell boundaries.
    fn cloud(seed: u64, n: usize) -> Vec<[f32; 3]> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut pts: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                let s = if i % 3 == 0 { 0.05 } else { 10.0 };
                std::array::from_fn(|_| (rng.random::<f32>() - 0.5) * s)
            })
            .collect();
        pts.extend((0..50).map(|i| [i as f32 * 0.3003, -0.3003, 0.6006]));
        pts
    }

    #[test]
    fn the_grid_gives_the_kd_trees_nearest_distance_within_the_radius() {
        let target = cloud(1, 3000);
        let queries = cloud(2, 3000);
        let tree = KdTree3::new(&target).unwrap();
        for radius in [0.3f64, 0.05, 0.6] {
            let grid = NearGrid::new(&target, radius).unwrap();
            let (mut within, mut beyond) = (0, 0);
            for q in queries.iter().chain(&target) {
                let (d2, _) = tree.nearest(q).unwrap();
                let want = ((d2 as f64) < radius * radius).then_some(d2);
                let got = grid.nearest_d2(q);
                assert_eq!(
                    got.map(f32::to_bits),
                    want.map(f32::to_bits),
                    "{q:?} r {radius}"
                );
                match got {
                    Some(_) => within += 1,
                    None => beyond += 1,
                }
            }
            // Both outcomes are exercised.
            assert!(
                within > 100 && beyond > 100,
                "r {radius}: {within} / {beyond}"
            );
        }
    }

    #[test]
    fn bad_radii_points_and_far_coordinates_are_errors() {
        assert!(matches!(
            NearGrid::new(&[[0.0; 3]], 0.0),
            Err(GeometryError::InvalidRadius { .. })
        ));
        assert!(matches!(
            NearGrid::new(&[[0.0; 3], [f32::NAN, 0.0, 0.0]], 0.1),
            Err(GeometryError::NonFinitePoint { index: 1, .. })
        ));
        assert!(matches!(
            NearGrid::new(&[[0.0, 0.0, 3e8]], 0.1),
            Err(GeometryError::GridTooLarge { axis: 2, .. })
        ));
        let empty = NearGrid::new(&[], 0.1).unwrap();
        assert!(empty.is_empty() && empty.nearest_d2(&[0.0; 3]).is_none());
    }
}
