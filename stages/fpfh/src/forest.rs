//! Approximate nearest neighbours in descriptor space: a randomised kd-forest searched
//! best-bin-first with a bounded number of distance evaluations (Silpa-Anan & Hartley
//! 2008, Muja & Lowe's FLANN, which Open3D's FPFH matching used).
//!
//! In 33-d an exact kd-tree visits most leaves (measured: kiddo's exact search on the
//! 8x-tiled real pair took 61 s against brute force's 8 s), so the search stops after
//! `checks` candidates; the share of brute force's mutual matches it keeps is measured by
//! `d3former-fpfh`'s bench and test. Every candidate's squared distance is summed in the
//! same order as brute force's and ties go to the lower index, so whenever the true nearest
//! neighbour is among the candidates the answer is brute force's, bit for bit. Building
//! is sequential and seeded, queries are independent: results do not depend on the
//! thread count.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::histogram::FPFH_BINS;
use crate::nearest::{better, Best, NONE};

type Desc = [f32; FPFH_BINS];

/// Search parameters of the forest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestParams {
    /// Randomised trees searched together (1 = one tree on the highest-variance splits).
    pub trees: usize,
    /// Candidates whose full distance is computed per query (at least one leaf per tree).
    pub checks: usize,
    /// Points per leaf.
    pub leaf_size: usize,
    /// Seed of the split-dimension choice of trees 1.. (tree 0 always takes the largest variance).
    pub seed: u64,
}

impl Default for ForestParams {
    /// One tree, 2048 candidates in leaves of 128, measured against brute force on the real
    /// pair tiled 1, 2, 4, 8 times (`cargo bench -p d3former-fpfh --bench nearest`, README):
    /// at equal checks more randomised trees kept fewer of the mutual matches than one tree
    /// on the principal axes, and larger leaves cost fewer heap operations per candidate.
    fn default() -> Self {
        Self {
            trees: 1,
            checks: 2048,
            leaf_size: 128,
            seed: 0,
        }
    }
}

/// Tree node: `dim == u32::MAX` marks a leaf over `perm[lo..hi]`.
#[derive(Clone, Copy, Debug)]
struct Node {
    dim: u32,
    split: f32,
    /// Inner: children; leaf: `lo`, `hi`.
    a: u32,
    b: u32,
}

const LEAF: u32 = u32::MAX;
/// Points sampled per node to estimate the per-dimension variance (as FLANN).
const VARIANCE_SAMPLE: usize = 100;
/// Trees 1.. pick their split dimension among this many of largest variance.
const RANDOM_DIMS: usize = 5;

struct Tree {
    nodes: Vec<Node>,
    /// Descriptor indices in leaf order.
    perm: Vec<u32>,
    /// The original descriptors of each leaf, transposed in blocks of [`LANES`]
    /// (`[33][8]`, padding lanes far away): a leaf scan computes eight distances at
    /// once, each summed in brute force's order.
    blocks: Vec<Block>,
    /// Per block, the descriptor index of each lane (`u32::MAX` = padding).
    lanes: Vec<[u32; LANES]>,
    /// Per leaf node, its block range (`Node::a`, `Node::b` index this after the build).
    leaf_blocks: Vec<(u32, u32)>,
}

const LANES: usize = 8;
type Block = [[f32; LANES]; FPFH_BINS];
/// Padding lanes: far from any histogram (values <= 200), still finite when squared.
const PAD: f32 = 1e15;

fn build_tree(data: &[Desc], leaf_size: usize, rng: Option<&mut ChaCha8Rng>) -> Tree {
    let mut perm: Vec<u32> = (0..data.len() as u32).collect();
    let mut nodes = Vec::new();
    let mut rng = rng;
    build_node(data, &mut perm, 0, leaf_size.max(1), &mut nodes, &mut rng);
    Tree {
        nodes,
        perm,
        blocks: Vec::new(),
        lanes: Vec::new(),
        leaf_blocks: Vec::new(),
    }
}

/// Builds the subtree over `perm` (whose first element sits at `offset` of the tree's
/// permutation) and returns its node index.
fn build_node(
    data: &[Desc],
    perm: &mut [u32],
    offset: usize,
    leaf_size: usize,
    nodes: &mut Vec<Node>,
    rng: &mut Option<&mut ChaCha8Rng>,
) -> u32 {
    let me = nodes.len() as u32;
    let leaf = Node {
        dim: LEAF,
        split: 0.0,
        a: offset as u32,
        b: (offset + perm.len()) as u32,
    };
    nodes.push(leaf);
    if perm.len() <= leaf_size {
        return me;
    }
    // Per-dimension variance over about VARIANCE_SAMPLE points spread over the node (the
    // node keeps index order, and neighbouring indices are neighbouring points).
    let sample: Vec<u32> = perm
        .iter()
        .copied()
        .step_by(perm.len().div_ceil(VARIANCE_SAMPLE))
        .collect();
    let mut mean = [0f64; FPFH_BINS];
    for &i in &sample {
        for k in 0..FPFH_BINS {
            mean[k] += data[i as usize][k] as f64;
        }
    }
    let n = sample.len() as f64;
    mean.iter_mut().for_each(|m| *m /= n);
    let mut var = [0f64; FPFH_BINS];
    for &i in &sample {
        for k in 0..FPFH_BINS {
            var[k] += (data[i as usize][k] as f64 - mean[k]).powi(2);
        }
    }
    let mut dims: Vec<usize> = (0..FPFH_BINS).collect();
    // Largest variance first, ties to the lower dimension.
    dims.sort_by(|&x, &y| var[y].total_cmp(&var[x]).then(x.cmp(&y)));
    let dim = match rng.as_deref_mut() {
        Some(r) => dims[r.random_range(0..RANDOM_DIMS.min(FPFH_BINS))],
        None => dims[0],
    };
    // Split at the median along `dim` (`< split` goes left); when the median is also the
    // smallest value (FPFH bins are often 0), at the next larger value; when the dimension
    // is constant here, along the next one by variance; a node of identical descriptors
    // stays a leaf.
    let order = std::iter::once(dim).chain(dims.iter().copied().filter(|&d| d != dim));
    let Some((dim, split)) = order
        .into_iter()
        .find_map(|d| split_value(data, perm, d).map(|v| (d, v)))
    else {
        return me;
    };
    // Stable partition: left keeps its order, so the build is deterministic.
    let (lo, hi): (Vec<u32>, Vec<u32>) = perm.iter().partition(|&&i| data[i as usize][dim] < split);
    let left_len = lo.len();
    perm[..left_len].copy_from_slice(&lo);
    perm[left_len..].copy_from_slice(&hi);
    let (l, r) = perm.split_at_mut(left_len);
    let a = build_node(data, l, offset, leaf_size, nodes, rng);
    let b = build_node(data, r, offset + left_len, leaf_size, nodes, rng);
    nodes[me as usize] = Node {
        dim: dim as u32,
        split,
        a,
        b,
    };
    me
}

/// A value of dimension `d` that splits `perm` into two non-empty sides (`< v`, `>= v`):
/// the median, or the smallest value above it when nothing is below the median.
fn split_value(data: &[Desc], perm: &[u32], d: usize) -> Option<f32> {
    let mut vals: Vec<f32> = perm.iter().map(|&i| data[i as usize][d]).collect();
    let mid = vals.len() / 2;
    let (below, &mut m, above) = vals.select_nth_unstable_by(mid, f32::total_cmp);
    if below.iter().any(|&v| v < m) {
        return Some(m);
    }
    above
        .iter()
        .copied()
        .filter(|&v| v > m)
        .min_by(f32::total_cmp)
}

/// A randomised kd-forest over a descriptor set.
pub(crate) struct Forest<'a> {
    data: &'a [Desc],
    /// The principal axes of `data` (rows, largest variance first) and its mean: the trees
    /// split rotated coordinates, where the variance sits in few axes.
    axes: [[f32; FPFH_BINS]; FPFH_BINS],
    mean: Desc,
    trees: Vec<Tree>,
    params: ForestParams,
}

/// Principal axes (rows, by decreasing eigenvalue) and mean of `data`.
fn principal_axes(data: &[Desc]) -> ([[f32; FPFH_BINS]; FPFH_BINS], Desc) {
    let n = data.len().max(1) as f64;
    let mut mean = [0f64; FPFH_BINS];
    for d in data {
        for k in 0..FPFH_BINS {
            mean[k] += d[k] as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n);
    let mut cov = nalgebra::SMatrix::<f64, FPFH_BINS, FPFH_BINS>::zeros();
    for d in data {
        let v = nalgebra::SVector::<f64, FPFH_BINS>::from_fn(|k, _| d[k] as f64 - mean[k]);
        cov += v * v.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(cov / n);
    let mut order: Vec<usize> = (0..FPFH_BINS).collect();
    order.sort_by(|&a, &b| {
        eig.eigenvalues[b]
            .total_cmp(&eig.eigenvalues[a])
            .then(a.cmp(&b))
    });
    let axes =
        std::array::from_fn(|r| std::array::from_fn(|k| eig.eigenvectors[(k, order[r])] as f32));
    (axes, std::array::from_fn(|k| mean[k] as f32))
}

/// Fills the tree's leaf blocks from the original descriptors and points every leaf node
/// at its block range.
fn pack_leaves(tree: &mut Tree, data: &[Desc]) {
    for ni in 0..tree.nodes.len() {
        let n = tree.nodes[ni];
        if n.dim != LEAF {
            continue;
        }
        let b0 = tree.blocks.len() as u32;
        for chunk in tree.perm[n.a as usize..n.b as usize].chunks(LANES) {
            let mut b = [[PAD; LANES]; FPFH_BINS];
            let mut ids = [u32::MAX; LANES];
            for (l, &i) in chunk.iter().enumerate() {
                ids[l] = i;
                for k in 0..FPFH_BINS {
                    b[k][l] = data[i as usize][k];
                }
            }
            tree.blocks.push(b);
            tree.lanes.push(ids);
        }
        tree.leaf_blocks.push((b0, tree.blocks.len() as u32));
        let leaf = (tree.leaf_blocks.len() - 1) as u32;
        tree.nodes[ni] = Node {
            dim: LEAF,
            split: 0.0,
            a: leaf,
            b: n.b - n.a,
        };
    }
}

/// Dimensions summed before the early exit of [`block_dist2`] is tried.
const PARTIAL_DIMS: usize = 16;

/// Squared distances of `q` to the eight lanes of `b`, each summed over k in order; `None`
/// when after [`PARTIAL_DIMS`] dimensions every lane already exceeds `limit` (the sums only
/// grow, so none of them could win or tie: skipping them changes no answer).
#[inline(always)]
fn block_dist2(q: &Desc, b: &Block, limit: f32) -> Option<[f32; LANES]> {
    let mut acc = [0f32; LANES];
    for k in 0..PARTIAL_DIMS {
        let x = q[k];
        for l in 0..LANES {
            let d = x - b[k][l];
            acc[l] += d * d;
        }
    }
    if acc.iter().all(|&a| a > limit) {
        return None;
    }
    for k in PARTIAL_DIMS..FPFH_BINS {
        let x = q[k];
        for l in 0..LANES {
            let d = x - b[k][l];
            acc[l] += d * d;
        }
    }
    Some(acc)
}

fn rotate(axes: &[[f32; FPFH_BINS]; FPFH_BINS], mean: &Desc, d: &Desc) -> Desc {
    let c: Desc = std::array::from_fn(|k| d[k] - mean[k]);
    std::array::from_fn(|r| axes[r].iter().zip(&c).map(|(a, x)| a * x).sum())
}

impl<'a> Forest<'a> {
    pub(crate) fn new(data: &'a [Desc], params: ForestParams) -> Self {
        let (axes, mean) = principal_axes(data);
        let rotated: Vec<Desc> = data.iter().map(|d| rotate(&axes, &mean, d)).collect();
        let trees = (0..params.trees.max(1))
            .map(|t| {
                let mut tree = if t == 0 {
                    build_tree(&rotated, params.leaf_size, None)
                } else {
                    let mut rng = ChaCha8Rng::seed_from_u64(params.seed.wrapping_add(t as u64));
                    build_tree(&rotated, params.leaf_size, Some(&mut rng))
                };
                pack_leaves(&mut tree, data);
                tree
            })
            .collect();
        Self {
            data,
            axes,
            mean,
            trees,
            params,
        }
    }

    /// The approximate nearest neighbour `(squared distance, index)` of `q`.
    #[inline(always)]
    pub(crate) fn nearest(
        &self,
        q: &Desc,
        heap: &mut BinaryHeap<Reverse<(u32, u32, u32)>>,
    ) -> Best {
        if self.data.is_empty() {
            return NONE;
        }
        heap.clear();
        let r = rotate(&self.axes, &self.mean, q);
        let mut best = NONE;
        let mut checked = 0usize;
        // Bounds are non-negative floats, whose bit patterns order like the values.
        for t in 0..self.trees.len() {
            self.descend(t, 0, 0.0, q, &r, &mut best, &mut checked, heap);
        }
        while let Some(Reverse((bound, t, node))) = heap.pop() {
            if checked >= self.params.checks || f32::from_bits(bound) > best.0 {
                break;
            }
            self.descend(
                t as usize,
                node,
                f32::from_bits(bound),
                q,
                &r,
                &mut best,
                &mut checked,
                heap,
            );
        }
        best
    }

    /// [`Self::nearest`] of each query, with AVX2 where the CPU has it.
    fn nearest_many(&self, qs: &[Desc]) -> Vec<Best> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { self.nearest_many_avx2(qs) };
        }
        self.nearest_many_body(qs)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn nearest_many_avx2(&self, qs: &[Desc]) -> Vec<Best> {
        self.nearest_many_body(qs)
    }

    #[inline(always)]
    fn nearest_many_body(&self, qs: &[Desc]) -> Vec<Best> {
        let mut heap = BinaryHeap::new();
        qs.iter().map(|q| self.nearest(q, &mut heap)).collect()
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn descend(
        &self,
        t: usize,
        mut node: u32,
        bound: f32,
        q: &Desc,
        r: &Desc,
        best: &mut Best,
        checked: &mut usize,
        heap: &mut BinaryHeap<Reverse<(u32, u32, u32)>>,
    ) {
        let tree = &self.trees[t];
        loop {
            let n = tree.nodes[node as usize];
            if n.dim == LEAF {
                let (b0, b1) = tree.leaf_blocks[n.a as usize];
                for bi in b0 as usize..b1 as usize {
                    let Some(d) = block_dist2(q, &tree.blocks[bi], best.0) else {
                        continue;
                    };
                    for (l, &i) in tree.lanes[bi].iter().enumerate() {
                        if i != u32::MAX && better((d[l], i), *best) {
                            *best = (d[l], i);
                        }
                    }
                }
                *checked += n.b as usize;
                return;
            }
            let diff = r[n.dim as usize] - n.split;
            let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
            let far_bound = bound + diff * diff;
            if far_bound <= best.0 {
                heap.push(Reverse((far_bound.to_bits(), t as u32, far)));
            }
            node = near;
        }
    }
}

/// For every `s[i]` its (approximate) nearest `t[j]`, and for every `t[j]` its nearest `s[i]`.
///
/// # Shapes
/// `s`: `[m_s, 33]`, `t`: `[m_t, 33]` -> (`[m_s]`, `[m_t]`).
pub(crate) fn nearest_both_ways_forest(
    s: &[Desc],
    t: &[Desc],
    params: ForestParams,
) -> (Vec<Best>, Vec<Best>) {
    if s.is_empty() || t.is_empty() {
        return (vec![NONE; s.len()], vec![NONE; t.len()]);
    }
    let (fs, ft) = rayon::join(|| Forest::new(s, params), || Forest::new(t, params));
    // Queries go in the leaf order of their own set's first tree, so that consecutive
    // queries are alike and walk the same part of the other tree (cache); each answer
    // depends on its query alone, so the order changes no result.
    let one_way = |f: &Forest, own: &Forest, queries: &[Desc]| -> Vec<Best> {
        let order = &own.trees[0].perm;
        let ordered: Vec<Desc> = order.iter().map(|&i| queries[i as usize]).collect();
        let found: Vec<Best> = ordered
            .par_chunks(256)
            .flat_map_iter(|qs| f.nearest_many(qs))
            .collect();
        let mut out = vec![NONE; queries.len()];
        for (&i, b) in order.iter().zip(found) {
            out[i as usize] = b;
        }
        out
    };
    rayon::join(|| one_way(&ft, &fs, s), || one_way(&fs, &ft, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nearest::nearest_both_ways;

    /// Histogram-like descriptors: three blocks of 11 bins, each summing to 200, on the
    /// segments between a few prototypes plus a little noise (of low intrinsic dimension,
    /// as FPFH is).
    fn descriptors(n: usize, seed: u64) -> Vec<Desc> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let protos: Vec<Desc> = (0..12)
            .map(|_| std::array::from_fn(|_| rng.random_range(0.0..1.0f32)))
            .collect();
        (0..n)
            .map(|_| {
                let (p, q) = (
                    &protos[rng.random_range(0..protos.len())],
                    &protos[rng.random_range(0..protos.len())],
                );
                let a = rng.random_range(0.0..1.0f32);
                let mut d: Desc = std::array::from_fn(|k| {
                    (a * p[k] + (1.0 - a) * q[k] + rng.random_range(0.0..0.02f32)).max(0.0)
                });
                for b in 0..3 {
                    let s: f32 = d[b * 11..(b + 1) * 11].iter().sum();
                    d[b * 11..(b + 1) * 11]
                        .iter_mut()
                        .for_each(|x| *x *= 200.0 / s);
                }
                d
            })
            .collect()
    }

    fn exact_dist(a: &Desc, b: &Desc) -> f32 {
        let mut acc = 0f32;
        for k in 0..FPFH_BINS {
            acc += (a[k] - b[k]) * (a[k] - b[k]);
        }
        acc
    }

    #[test]
    fn answers_are_true_candidates_never_better_than_brute_force_and_mostly_equal() {
        let (s, t) = (descriptors(3000, 1), descriptors(3500, 2));
        let (bs, bt) = nearest_both_ways(&s, &t);
        let params = ForestParams {
            checks: 512,
            leaf_size: 64,
            ..ForestParams::default()
        };
        let (fs, ft) = nearest_both_ways_forest(&s, &t, params);
        for (queries, data, brute, forest) in [(&s, &t, &bs, &fs), (&t, &s, &bt, &ft)] {
            let mut same = 0;
            for ((q, b), f) in queries.iter().zip(brute).zip(forest) {
                assert!(f.1 != u32::MAX);
                // The distance is brute force's value for that candidate, bit for bit ...
                assert_eq!(f.0, exact_dist(q, &data[f.1 as usize]));
                // ... and the answer is never better than the true nearest one.
                assert!(!better(*f, *b), "{f:?} beats brute force's {b:?}");
                same += usize::from(f == b);
            }
            // Measured 0.893 source -> target (these synthetic descriptors are harder than FPFH:
            // the real pair keeps all of its mutual matches, see `tests.rs`).
            let share = same as f64 / queries.len() as f64;
            assert!(share > 0.85, "only {share} of the nearest neighbours found");
        }
        // Enough checks to see every point: brute force's answer everywhere.
        let all = ForestParams {
            checks: usize::MAX,
            leaf_size: 32,
            ..ForestParams::default()
        };
        let (fs, _) = nearest_both_ways_forest(&s[..200], &t, all);
        let (bs, _) = nearest_both_ways(&s[..200], &t);
        let share = fs.iter().zip(&bs).filter(|(a, b)| a == b).count();
        assert!(share >= 198, "{share} of 200");
    }

    #[test]
    fn deterministic_across_thread_counts_and_seeded() {
        let (s, t) = (descriptors(2000, 3), descriptors(2500, 4));
        let params = ForestParams {
            trees: 3,
            checks: 128,
            leaf_size: 16,
            seed: 5,
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| nearest_both_ways_forest(&s, &t, params))
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
        // Another seed randomises trees 1.. differently (and so, somewhere, the answers).
        let other = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| nearest_both_ways_forest(&s, &t, ForestParams { seed: 6, ..params }));
        assert_ne!(one, other);
    }

    #[test]
    fn empty_and_tiny_inputs() {
        let t = descriptors(5, 7);
        let (a, b) = nearest_both_ways_forest(&[], &t, ForestParams::default());
        assert!(a.is_empty() && b.iter().all(|x| *x == NONE));
        let (a, _) = nearest_both_ways_forest(&t[..1], &t, ForestParams::default());
        assert_eq!(a, vec![(0.0, 0)]);
        // Identical descriptors only: one leaf, ties to the lowest index.
        let dup = vec![t[0]; 300];
        let (a, _) = nearest_both_ways_forest(
            &dup,
            &dup,
            ForestParams {
                leaf_size: 8,
                ..ForestParams::default()
            },
        );
        assert!(a.iter().all(|x| *x == (0.0, 0)));
    }
}
