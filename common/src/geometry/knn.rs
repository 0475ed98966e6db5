//! A 3D kd-tree (kiddo 6) with sorted radius, kNN and nearest queries, and the
//! batch (parallel) forms that build [`NeighborTable`]s.
//!
//! Radius queries are strict (`|q - p| < r`, as nanoflann in KPConv/GeoTransformer)
//! and sorted by `(squared distance, index)`, so ties are deterministic.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::{check_points, pyramid::NeighborTable, GeometryError};

/// A static kd-tree over `[n, 3]` points; results are `(squared distance, index)`.
pub struct KdTree3 {
    /// `None` for an empty point set (kiddo does not build empty trees).
    tree: Option<ImmutableKdTree<f32, 3>>,
    len: usize,
}

/// Sorts `v` by distance (`f32::total_cmp`), then index, through [`dist_index_key`]
/// computed once per entry: sorting the integers is faster than sorting the pairs under
/// a two-level comparison, or by a key recomputed at every comparison (both measured on
/// FPFH's neighbourhoods of the real 3DMatch pair, `cargo bench -p d3former-fpfh --bench
/// fpfh -- describe_source`: 15.3-16.6 ms with the comparison, 13.6-15.1 ms this way).
fn sort_by_key_bits(v: &mut [(f32, u32)]) {
    thread_local! {
        static KEYS: std::cell::RefCell<Vec<u64>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    KEYS.with_borrow_mut(|keys| {
        keys.clear();
        keys.extend(v.iter().map(dist_index_key));
        keys.sort_unstable();
        for (slot, &k) in v.iter_mut().zip(keys.iter()) {
            *slot = (key_distance(k), k as u32);
        }
    });
}

/// The distance of a [`dist_index_key`] (its inverse on the high half).
#[inline]
fn key_distance(k: u64) -> f32 {
    let total = (((k >> 32) as u32) ^ 0x8000_0000) as i32;
    f32::from_bits((total ^ ((((total >> 31) as u32) >> 1) as i32)) as u32)
}

/// One integer ordered as `(d, i)` is by distance (`f32::total_cmp`), then index: the
/// distance's bits mapped as `total_cmp` maps them (a negative value's magnitude bits
/// flipped, then the sign bit flipped so the order is unsigned) above the index.
#[inline]
fn dist_index_key(&(d, i): &(f32, u32)) -> u64 {
    let b = d.to_bits() as i32;
    let total = b ^ ((((b >> 31) as u32) >> 1) as i32);
    ((((total as u32) ^ 0x8000_0000) as u64) << 32) | i as u64
}

fn check_radius(radius_m: f32) -> Result<(), GeometryError> {
    if radius_m > 0.0 && radius_m.is_finite() {
        Ok(())
    } else {
        Err(GeometryError::InvalidRadius { radius_m })
    }
}

impl KdTree3 {
    /// Builds the tree.
    ///
    /// # Errors
    /// Non-finite coordinates or more than `u32::MAX - 1` points.
    pub fn new(points: &[[f32; 3]]) -> Result<Self, GeometryError> {
        check_points(points)?;
        let tree = if points.is_empty() {
            None
        } else {
            // Only fails on empty input, excluded above.
            ImmutableKdTree::new_from_slice(points).ok()
        };
        Ok(Self {
            tree,
            len: points.len(),
        })
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Writes into `out` (cleared first) the points strictly within `radius_m` of `query`,
    /// sorted by `(squared distance, index)` and truncated to `limit`.
    ///
    /// `out` is reused across calls so hot loops do not allocate.
    pub fn radius_into(
        &self,
        query: &[f32; 3],
        radius_m: f32,
        limit: usize,
        out: &mut Vec<(f32, u32)>,
    ) {
        out.clear();
        let Some(tree) = &self.tree else { return };
        tree.query(query)
            .within::<SquaredEuclidean<f32>>(radius_m * radius_m)
            .exclusive_boundaries()
            .unsorted()
            .visit(|it| out.push((it.distance, it.item)));
        if out.len() > limit {
            if limit == 0 {
                out.clear();
                return;
            }
            out.select_nth_unstable_by_key(limit - 1, dist_index_key);
            out.truncate(limit);
        }
        sort_by_key_bits(out);
    }

    /// The number of points strictly within `radius_m` of `query` (no truncation).
    pub fn radius_count(&self, query: &[f32; 3], radius_m: f32) -> usize {
        let Some(tree) = &self.tree else { return 0 };
        let mut n = 0usize;
        tree.query(query)
            .within::<SquaredEuclidean<f32>>(radius_m * radius_m)
            .exclusive_boundaries()
            .unsorted()
            .visit(|_| n += 1);
        n
    }

    /// The `k` nearest points, sorted by `(squared distance, index)`, into `out`.
    pub fn knn_into(&self, query: &[f32; 3], k: usize, out: &mut Vec<(f32, u32)>) {
        out.clear();
        let (Some(tree), Some(k)) = (&self.tree, NonZero::new(k)) else {
            return;
        };
        out.extend(
            tree.query(query)
                .nearest_n::<SquaredEuclidean<f32>>(k)
                .execute()
                .iter()
                .map(|it| (it.distance, it.item)),
        );
        sort_by_key_bits(out);
    }

    /// The nearest point `(squared distance, index)`; `None` when the tree is empty.
    pub fn nearest(&self, query: &[f32; 3]) -> Option<(f32, u32)> {
        let tree = self.tree.as_ref()?;
        let it = tree
            .query(query)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        Some((it.distance, it.item))
    }
}

/// Radius neighbours of every query among `support`, as a padded table.
///
/// # Shapes
/// `queries`: `[m, 3]`, `support`: `[n, 3]` -> table `[m, limit]` of support indices
/// sorted nearest first, padded with the shadow index `n`.
pub fn radius_neighbors(
    queries: &[[f32; 3]],
    support: &[[f32; 3]],
    radius_m: f32,
    limit: usize,
) -> Result<NeighborTable, GeometryError> {
    check_points(queries)?;
    let tree = KdTree3::new(support)?;
    radius_neighbors_with_tree(&tree, queries, radius_m, limit)
}

/// [`radius_neighbors`] with a tree already built over the support points.
pub fn radius_neighbors_with_tree(
    tree: &KdTree3,
    queries: &[[f32; 3]],
    radius_m: f32,
    limit: usize,
) -> Result<NeighborTable, GeometryError> {
    check_radius(radius_m)?;
    let shadow = tree.len() as u32;
    let mut indices = vec![shadow; queries.len() * limit]; // [m * limit]
    if limit > 0 {
        indices
            .par_chunks_mut(limit)
            .zip(queries.par_iter())
            .for_each_init(
                || Vec::with_capacity(limit * 2),
                |buf, (row, q)| {
                    tree.radius_into(q, radius_m, limit, buf);
                    for (slot, &(_, j)) in row.iter_mut().zip(buf.iter()) {
                        *slot = j;
                    }
                },
            );
    }
    Ok(NeighborTable {
        indices,
        num_queries: queries.len(),
        k: limit,
        num_support: tree.len(),
    })
}

/// The `k` nearest support points of every query, `[m][<= k]` `(squared distance, index)`.
pub fn knn_batch(tree: &KdTree3, queries: &[[f32; 3]], k: usize) -> Vec<Vec<(f32, u32)>> {
    queries
        .par_iter()
        .map(|q| {
            let mut out = Vec::with_capacity(k);
            tree.knn_into(q, k, &mut out);
            out
        })
        .collect()
}

/// The nearest support point of every query, `[m]` `(squared distance, index)`;
/// empty when the tree is.
pub fn nearest_batch(tree: &KdTree3, queries: &[[f32; 3]]) -> Vec<(f32, u32)> {
    if tree.is_empty() {
        return Vec::new();
    }
    queries.par_iter().filter_map(|q| tree.nearest(q)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5 x 5 x 1 grid of spacing 1.
    fn grid() -> Vec<[f32; 3]> {
        (0..25)
            .map(|i| [(i % 5) as f32, (i / 5) as f32, 0.0])
            .collect()
    }

    fn brute(q: &[f32; 3], pts: &[[f32; 3]], r: f32) -> Vec<(f32, u32)> {
        let mut v: Vec<(f32, u32)> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (super::super::dist2(q, p), i as u32))
            .filter(|&(d, _)| d < r * r)
            .collect();
        v.sort_by(by_dist_then_index);
        v
    }

    /// The order every search returns: distance (`total_cmp`), then index.
    fn by_dist_then_index(a: &(f32, u32), b: &(f32, u32)) -> std::cmp::Ordering {
        a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
    }

    #[test]
    fn the_sort_key_orders_as_distance_then_index() {
        let values = [
            f32::NEG_INFINITY,
            -3.5,
            -1e-40,
            -0.0,
            0.0,
            1e-40,
            f32::MIN_POSITIVE,
            0.25,
            0.25f32.next_up(),
            1.0,
            7e30,
            f32::INFINITY,
        ];
        let items: Vec<(f32, u32)> = values
            .iter()
            .flat_map(|&d| [(d, 0u32), (d, 1), (d, 77), (d, u32::MAX)])
            .collect();
        for a in &items {
            for b in &items {
                assert_eq!(
                    dist_index_key(a).cmp(&dist_index_key(b)),
                    by_dist_then_index(a, b),
                    "{a:?} vs {b:?}"
                );
                let k = dist_index_key(a);
                assert_eq!((key_distance(k).to_bits(), k as u32), (a.0.to_bits(), a.1));
            }
        }
    }

    #[test]
    fn radius_is_strict_sorted_and_ties_broken_by_index() {
        let pts = grid();
        let tree = KdTree3::new(&pts).unwrap();
        let mut out = Vec::new();
        // Centre (2,2) = index 12; at r = 1.5: itself, 4 at distance 1, 4 at sqrt 2.
        tree.radius_into(&pts[12], 1.5, 100, &mut out);
        let idx: Vec<u32> = out.iter().map(|x| x.1).collect();
        assert_eq!(idx, vec![12, 7, 11, 13, 17, 6, 8, 16, 18]);
        // r = 1 exactly is strict: only the point itself.
        tree.radius_into(&pts[12], 1.0, 100, &mut out);
        assert_eq!(out, vec![(0.0, 12)]);
        // Truncation keeps the nearest, ties by index.
        tree.radius_into(&pts[12], 1.5, 3, &mut out);
        assert_eq!(out.iter().map(|x| x.1).collect::<Vec<_>>(), vec![12, 7, 11]);
        assert_eq!(tree.radius_count(&pts[12], 1.5), 9);
        let q = [1.3, 2.7, 0.4];
        tree.radius_into(&q, 2.2, 1000, &mut out);
        assert_eq!(out, brute(&q, &pts, 2.2));
    }

    #[test]
    fn knn_and_nearest() {
        let pts = grid();
        let tree = KdTree3::new(&pts).unwrap();
        let mut out = Vec::new();
        tree.knn_into(&[0.1, 0.0, 0.0], 3, &mut out);
        assert_eq!(out.iter().map(|x| x.1).collect::<Vec<_>>(), vec![0, 1, 5]);
        assert_eq!(tree.nearest(&[3.9, 4.2, 1.0]).map(|x| x.1), Some(24));
        let nn = nearest_batch(&tree, &[[0.0, 0.0, 0.0], [4.0, 0.1, 0.0]]);
        assert_eq!(nn.iter().map(|x| x.1).collect::<Vec<_>>(), vec![0, 4]);
        assert_eq!(knn_batch(&tree, &[[0.0; 3]], 2)[0].len(), 2);
        let empty = KdTree3::new(&[]).unwrap();
        assert_eq!(empty.nearest(&[0.0; 3]), None);
        empty.radius_into(&[0.0; 3], 1.0, 4, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn table_is_padded_with_shadow() {
        let pts = grid();
        let t = radius_neighbors(&[[0.0, 0.0, 0.0], [10.0, 10.0, 0.0]], &pts, 1.1, 4).unwrap();
        assert_eq!((t.num_queries, t.k, t.num_support), (2, 4, 25));
        assert_eq!(t.row(0), &[0, 1, 5, 25]);
        assert_eq!(t.row(1), &[25, 25, 25, 25]);
        assert!(matches!(
            radius_neighbors(&pts, &pts, 0.0, 4),
            Err(GeometryError::InvalidRadius { .. })
        ));
        assert!(matches!(
            radius_neighbors(&[[f32::NAN; 3]], &pts, 1.0, 4),
            Err(GeometryError::NonFinitePoint { index: 0, .. })
        ));
    }
}
