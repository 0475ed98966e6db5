//! A bounding-volume hierarchy over primitives (binned surface-area heuristic,
//! leaves of a few primitives).

use super::{Aabb, Material, Primitive, Ray};
use nalgebra::Vector3;

const LEAF_SIZE: usize = 4;

/// The nearest surface a ray meets.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the (unit) ray, metres.
    pub t: f32,
    /// World unit normal, facing the ray.
    pub normal: Vector3<f32>,
    pub material: Material,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    aabb: Aabb,
    /// Leaf: index of the first primitive; inner: index of the left child
    /// (the right child follows the left subtree, at `right`).
    first: u32,
    /// Leaf: primitive count (> 0); inner: 0.
    count: u32,
    right: u32,
}

/// An immutable scene ready for ray queries.
#[derive(Clone, Debug)]
pub struct Bvh {
    prims: Vec<Primitive>,
    nodes: Vec<Node>,
}

impl Bvh {
    /// Builds the hierarchy; the order of `prims` only breaks ties, so the same
    /// input gives the same tree.
    pub fn build(prims: Vec<Primitive>) -> Self {
        let boxes: Vec<Aabb> = prims.iter().map(|p| p.aabb()).collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * prims.len() / LEAF_SIZE + 1);
        if !prims.is_empty() {
            build_node(&boxes, &mut order, 0, &mut nodes);
        }
        let prims = order.iter().map(|&i| prims[i as usize]).collect();
        Self { prims, nodes }
    }

    #[cfg(test)]
    pub fn primitives(&self) -> &[Primitive] {
        &self.prims
    }

    /// The nearest hit with `t < t_max`.
    pub fn cast(&self, ray: &Ray, t_max: f32) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        let origin = [ray.origin.x, ray.origin.y, ray.origin.z];
        let inv = [1.0 / ray.dir.x, 1.0 / ray.dir.y, 1.0 / ray.dir.z];
        let mut best_t = t_max;
        let mut best: Option<Hit> = None;
        self.nodes[0].aabb.hit(&origin, &inv, best_t)?;
        // (node, entry distance): a node is skipped once a nearer hit is known.
        let mut stack = [(0u32, 0.0f32); 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let (ni, t_entry) = stack[sp];
            if t_entry > best_t {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let first = node.first as usize;
                for p in &self.prims[first..first + node.count as usize] {
                    if let Some((t, normal)) = p.intersect(ray, best_t) {
                        best_t = t;
                        best = Some(Hit {
                            t,
                            normal,
                            material: p.material,
                        });
                    }
                }
                continue;
            }
            let (l, r) = (node.first, node.right);
            let tl = self.nodes[l as usize].aabb.hit(&origin, &inv, best_t);
            let tr = self.nodes[r as usize].aabb.hit(&origin, &inv, best_t);
            // Push the farther child first so the nearer one is visited next.
            match (tl, tr) {
                (Some(a), Some(b)) if sp + 2 <= stack.len() => {
                    let (near, far) = if a <= b {
                        ((l, a), (r, b))
                    } else {
                        ((r, b), (l, a))
                    };
                    stack[sp] = far;
                    stack[sp + 1] = near;
                    sp += 2;
                }
                (Some(a), _) if sp < stack.len() => {
                    stack[sp] = (l, a);
                    sp += 1;
                }
                (_, Some(b)) if sp < stack.len() => {
                    stack[sp] = (r, b);
                    sp += 1;
                }
                _ => {}
            }
        }
        best
    }
}

fn surface(b: &Aabb) -> f32 {
    let d = [
        b.max[0] - b.min[0],
        b.max[1] - b.min[1],
        b.max[2] - b.min[2],
    ];
    if d[0] < 0.0 {
        return 0.0;
    }
    d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
}

const BINS: usize = 12;

/// Binned surface-area-heuristic split: `(axis, bin)` of the cheapest split
/// (left = bins `..=bin`), or `None` when no split beats a leaf.
fn sah_split(boxes: &[Aabb], order: &[u32], cb: &Aabb, bounds: &Aabb) -> Option<(usize, usize)> {
    let mut best: Option<(f32, usize, usize)> = None;
    for axis in 0..3 {
        let (lo, ext) = (cb.min[axis], cb.max[axis] - cb.min[axis]);
        if ext <= 0.0 {
            continue;
        }
        let mut bin_box = [Aabb::EMPTY; BINS];
        let mut bin_n = [0usize; BINS];
        for &i in order {
            let b = &boxes[i as usize];
            let k = (((b.centre(axis) - lo) / ext * BINS as f32) as usize).min(BINS - 1);
            bin_box[k] = bin_box[k].union(b);
            bin_n[k] += 1;
        }
        let mut right_area = [0.0f32; BINS];
        let mut acc = Aabb::EMPTY;
        let mut acc_n = 0;
        let mut right_n = [0usize; BINS];
        for k in (1..BINS).rev() {
            acc = acc.union(&bin_box[k]);
            acc_n += bin_n[k];
            right_area[k] = surface(&acc);
            right_n[k] = acc_n;
        }
        let mut left = Aabb::EMPTY;
        let mut left_n = 0;
        for k in 0..BINS - 1 {
            left = left.union(&bin_box[k]);
            left_n += bin_n[k];
            if left_n == 0 || right_n[k + 1] == 0 {
                continue;
            }
            let cost = surface(&left) * left_n as f32 + right_area[k + 1] * right_n[k + 1] as f32;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, k));
            }
        }
    }
    let (cost, axis, bin) = best?;
    let leaf_cost = surface(bounds) * order.len() as f32;
    (order.len() > 2 * LEAF_SIZE || cost < leaf_cost).then_some((axis, bin))
}

fn build_node(boxes: &[Aabb], order: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
    let mut bounds = Aabb::EMPTY;
    let mut cb = Aabb::EMPTY;
    for &i in order.iter() {
        let b = &boxes[i as usize];
        bounds = bounds.union(b);
        cb.grow_point(&Vector3::new(b.centre(0), b.centre(1), b.centre(2)));
    }
    let index = nodes.len() as u32;
    nodes.push(Node {
        aabb: bounds,
        first: offset as u32,
        count: order.len() as u32,
        right: 0,
    });
    if order.len() <= LEAF_SIZE {
        return index;
    }
    let Some((axis, bin)) = sah_split(boxes, order, &cb, &bounds) else {
        return index; // a leaf is cheaper, or all centroids coincide
    };
    let (lo, ext) = (cb.min[axis], cb.max[axis] - cb.min[axis]);
    let bin_of = |i: u32| {
        (((boxes[i as usize].centre(axis) - lo) / ext * BINS as f32) as usize).min(BINS - 1)
    };
    // Stable partition by (side, index): the same input gives the same tree.
    order.sort_unstable_by_key(|&i| (bin_of(i) > bin, i));
    let mid = order
        .iter()
        .position(|&i| bin_of(i) > bin)
        .unwrap_or(order.len() / 2);
    let (lo_part, hi_part) = order.split_at_mut(mid);
    let left = build_node(boxes, lo_part, offset, nodes);
    let right = build_node(boxes, hi_part, offset + mid, nodes);
    nodes[index as usize] = Node {
        aabb: bounds,
        first: left,
        count: 0,
        right,
    };
    index
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(prims: &[Primitive], ray: &Ray) -> Option<f32> {
        prims
            .iter()
            .filter_map(|p| p.intersect(ray, 1e9).map(|h| h.0))
            .min_by(|a, b| a.total_cmp(b))
    }

    #[test]
    fn bvh_matches_brute_force() {
        let mut prims = Vec::new();
        for i in 0..40 {
            let f = i as f32;
            prims.push(Primitive::cuboid(
                [f * 0.7 - 14.0, (f * 1.3).sin() * 3.0, (f * 0.3).cos()],
                [0.3, 0.2, 0.4],
                f,
            ));
            prims.push(Primitive::cylinder(
                [(f * 2.1).sin() * 10.0, f * 0.5 - 10.0, 0.0],
                0.2,
                1.0,
            ));
            prims.push(Primitive::sphere(
                [(f * 0.9).cos() * 8.0, (f * 0.4).sin() * 8.0, 1.0],
                0.4,
            ));
        }
        let bvh = Bvh::build(prims.clone());
        let mut hits = 0;
        for k in 0..500 {
            let a = k as f32 * 0.0127;
            let b = (k as f32 * 0.31).sin() * 0.3;
            let ray = Ray::new(
                Vector3::new(0.0, 0.0, 0.5),
                Vector3::new(a.cos(), a.sin(), b),
            );
            let got = bvh.cast(&ray, 1e9).map(|h| h.t);
            let want = brute(&prims, &ray);
            assert_eq!(got.is_some(), want.is_some(), "ray {k}");
            if let (Some(g), Some(w)) = (got, want) {
                assert!((g - w).abs() < 1e-5);
                hits += 1;
            }
        }
        assert!(hits > 50, "test scene too sparse: {hits}");
    }

    #[test]
    fn empty_scene_has_no_hits() {
        let bvh = Bvh::build(Vec::new());
        let ray = Ray::new(Vector3::zeros(), Vector3::x());
        assert!(bvh.cast(&ray, 10.0).is_none());
    }
}
