//! A bounding-volume hierarchy over primitives (median split on the longest
//! centroid axis, leaves of at most `LEAF_SIZE` primitives).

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

    pub fn primitives(&self) -> &[Primitive] {
        &self.prims
    }

    /// Bounds of the whole scene (`Aabb::EMPTY` when empty).
    pub fn bounds(&self) -> Aabb {
        self.nodes.first().map_or(Aabb::EMPTY, |n| n.aabb)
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
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if node.aabb.hit(&origin, &inv, best_t).is_none() {
                continue;
            }
            if node.count > 0 {
                let first = node.first as usize;
                for p in &self.prims[first..first + node.count as usize] {
                    if let Some((t, normal)) = p.intersect(ray, best_t) {
                        best_t = t;
                        best = Some(Hit { t, normal, material: p.material });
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
                    let (near, far) = if a <= b { (l, r) } else { (r, l) };
                    stack[sp] = far;
                    stack[sp + 1] = near;
                    sp += 2;
                }
                (Some(_), _) if sp < stack.len() => {
                    stack[sp] = l;
                    sp += 1;
                }
                (_, Some(_)) if sp < stack.len() => {
                    stack[sp] = r;
                    sp += 1;
                }
                _ => {}
            }
        }
        best
    }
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
    nodes.push(Node { aabb: bounds, first: offset as u32, count: order.len() as u32, right: 0 });
    if order.len() <= LEAF_SIZE {
        return index;
    }
    let extent = |a: usize| cb.max[a] - cb.min[a];
    let axis = (0..3).fold(0, |best, a| if extent(a) > extent(best) { a } else { best });
    if extent(axis) <= 0.0 {
        return index; // all centroids coincide: keep one (large) leaf
    }
    order.sort_unstable_by(|&a, &b| {
        boxes[a as usize]
            .centre(axis)
            .total_cmp(&boxes[b as usize].centre(axis))
            .then(a.cmp(&b))
    });
    let mid = order.len() / 2;
    let (lo, hi) = order.split_at_mut(mid);
    let left = build_node(boxes, lo, offset, nodes);
    let right = build_node(boxes, hi, offset + mid, nodes);
    nodes[index as usize] = Node { aabb: bounds, first: left, count: 0, right };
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
            prims.push(Primitive::cuboid([f * 0.7 - 14.0, (f * 1.3).sin() * 3.0, (f * 0.3).cos()], [0.3, 0.2, 0.4], f));
            prims.push(Primitive::cylinder([(f * 2.1).sin() * 10.0, f * 0.5 - 10.0, 0.0], 0.2, 1.0));
            prims.push(Primitive::sphere([(f * 0.9).cos() * 8.0, (f * 0.4).sin() * 8.0, 1.0], 0.4));
        }
        let bvh = Bvh::build(prims.clone());
        let mut hits = 0;
        for k in 0..500 {
            let a = k as f32 * 0.0127;
            let b = (k as f32 * 0.31).sin() * 0.3;
            let ray = Ray::new(Vector3::new(0.0, 0.0, 0.5), Vector3::new(a.cos(), a.sin(), b));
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
