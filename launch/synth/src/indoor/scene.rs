//! One indoor scene: the apartment shell plus clutter placed with random poses.

use super::furniture::{self, Item, Kind};
use super::layout::{build_layout, Layout, Rect};
use crate::raycast::primitive::yaw_rotation;
use crate::raycast::{Bvh, Primitive};
use crate::seed::{rng, Stream};
use nalgebra::Vector3;
use rand::distr::{weighted::WeightedIndex, Distribution};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f32::consts::{FRAC_PI_2, PI, TAU};

/// Scene-content parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IndoorSceneConfig {
    /// Furniture items per square metre of floor (0.3).
    pub clutter_per_m2: f32,
    /// Wall panels (pictures, boards) per metre of wall (0.15).
    pub panels_per_m: f32,
}

impl Default for IndoorSceneConfig {
    fn default() -> Self {
        Self {
            clutter_per_m2: 0.3,
            panels_per_m: 0.15,
        }
    }
}

/// A ray-castable indoor scene with what the camera planner needs.
#[derive(Clone, Debug)]
pub struct IndoorScene {
    pub bvh: Bvh,
    pub layout: Layout,
    /// World footprints of items that reach camera height.
    pub obstacles: Vec<Rect>,
}

/// Builds scene `index` of the dataset with seed `seed`.
pub fn build_scene(seed: u64, index: u64, cfg: &IndoorSceneConfig) -> IndoorScene {
    let mut r = rng(seed, Stream::IndoorScene, &[index]);
    let mut prims = Vec::new();
    let layout = build_layout(&mut r, &mut prims);
    let mut placed: Vec<Rect> = door_zones(&layout);
    let n_doors = placed.len();
    let mut obstacles = Vec::new();
    let weights = WeightedIndex::new(Kind::WEIGHTS).ok();
    let half_th = 0.5 * layout.wall_thickness_m;
    for room in layout.rooms.clone() {
        let inner = Rect {
            lo: [room.lo[0] + half_th, room.lo[1] + half_th],
            hi: [room.hi[0] - half_th, room.hi[1] - half_th],
        };
        let area = inner.size(0) * inner.size(1);
        let n = (area * cfg.clutter_per_m2 * r.random_range(0.6f32..1.4)).round() as usize;
        for _ in 0..n {
            let kind = weights
                .as_ref()
                .map_or(Kind::Boxes, |w| Kind::ALL[w.sample(&mut r)]);
            let item = furniture::build(kind, &mut r, layout.ceiling_m);
            let Some((yaw, at, fp)) =
                find_spot(&mut r, &item, kind.against_wall(), &inner, &placed)
            else {
                continue;
            };
            emit(&item, yaw, at, &mut prims);
            placed.push(fp);
            if item.tall {
                obstacles.push(fp);
            }
            if kind == Kind::Table {
                add_chairs(&mut r, &layout, &inner, at, &item, &mut placed, &mut prims);
            }
        }
        let perimeter = 2.0 * (inner.size(0) + inner.size(1));
        for _ in 0..(perimeter * cfg.panels_per_m * r.random_range(0.5f32..1.5)).round() as usize {
            let item = furniture::wall_panel(&mut r, layout.ceiling_m);
            // Panels hang above furniture: only doors and windows are checked.
            if let Some((yaw, at, _)) = find_spot(&mut r, &item, true, &inner, &placed[..n_doors]) {
                emit(&item, yaw, at, &mut prims);
            }
        }
    }
    IndoorScene {
        bvh: Bvh::build(prims),
        layout,
        obstacles,
    }
}

/// Floor zones in front of doors that stay free (so the camera can pass).
fn door_zones(layout: &Layout) -> Vec<Rect> {
    layout
        .doors
        .iter()
        .map(|d| {
            let a = 1 - d.normal_axis; // along the wall
            let mut lo = [0.0; 2];
            let mut hi = [0.0; 2];
            lo[a] = d.centre[a] - 0.5 * d.width - 0.2;
            hi[a] = d.centre[a] + 0.5 * d.width + 0.2;
            lo[d.normal_axis] = d.centre[d.normal_axis] - 1.0;
            hi[d.normal_axis] = d.centre[d.normal_axis] + 1.0;
            Rect { lo, hi }
        })
        .collect()
}

/// World footprint of an item rotated by `yaw` at `at`.
fn footprint(item: &Item, yaw: f32, at: [f32; 2]) -> Rect {
    let (s, c) = yaw.sin_cos();
    let ex = c.abs() * item.half[0] + s.abs() * item.half[1];
    let ey = s.abs() * item.half[0] + c.abs() * item.half[1];
    Rect {
        lo: [at[0] - ex, at[1] - ey],
        hi: [at[0] + ex, at[1] + ey],
    }
}

fn find_spot(
    r: &mut ChaCha8Rng,
    item: &Item,
    wall: bool,
    inner: &Rect,
    placed: &[Rect],
) -> Option<(f32, [f32; 2], Rect)> {
    for _ in 0..25 {
        let (yaw, at) = if wall {
            let gap = r.random_range(0.0f32..0.03);
            let side = r.random_range(0..4);
            let (hx, hy) = (item.half[0], item.half[1] + gap);
            match side {
                0 => (
                    PI,
                    [
                        r.random_range(
                            inner.lo[0] + hx..(inner.hi[0] - hx).max(inner.lo[0] + hx + 1e-3),
                        ),
                        inner.lo[1] + hy,
                    ],
                ),
                1 => (
                    0.0,
                    [
                        r.random_range(
                            inner.lo[0] + hx..(inner.hi[0] - hx).max(inner.lo[0] + hx + 1e-3),
                        ),
                        inner.hi[1] - hy,
                    ],
                ),
                2 => (
                    FRAC_PI_2,
                    [
                        inner.lo[0] + hy,
                        r.random_range(
                            inner.lo[1] + hx..(inner.hi[1] - hx).max(inner.lo[1] + hx + 1e-3),
                        ),
                    ],
                ),
                _ => (
                    -FRAC_PI_2,
                    [
                        inner.hi[0] - hy,
                        r.random_range(
                            inner.lo[1] + hx..(inner.hi[1] - hx).max(inner.lo[1] + hx + 1e-3),
                        ),
                    ],
                ),
            }
        } else {
            let yaw = if r.random_bool(0.5) {
                r.random_range(0..4) as f32 * FRAC_PI_2 + r.random_range(-0.1f32..0.1)
            } else {
                r.random_range(0.0..TAU)
            };
            (
                yaw,
                [
                    r.random_range(inner.lo[0]..inner.hi[0]),
                    r.random_range(inner.lo[1]..inner.hi[1]),
                ],
            )
        };
        let fp = footprint(item, yaw, at);
        let inside = fp.lo[0] >= inner.lo[0] - 1e-3
            && fp.lo[1] >= inner.lo[1] - 1e-3
            && fp.hi[0] <= inner.hi[0] + 1e-3
            && fp.hi[1] <= inner.hi[1] + 1e-3;
        if inside && !placed.iter().any(|p| p.overlaps(&fp.inflated(0.03))) {
            return Some((yaw, at, fp));
        }
    }
    None
}

/// Chairs around a table, facing it.
fn add_chairs(
    r: &mut ChaCha8Rng,
    layout: &Layout,
    inner: &Rect,
    at: [f32; 2],
    table: &Item,
    placed: &mut Vec<Rect>,
    prims: &mut Vec<Primitive>,
) {
    for _ in 0..r.random_range(0..=4) {
        let chair = furniture::build(Kind::Chair, r, layout.ceiling_m);
        let ang = r.random_range(0.0f32..TAU);
        let dist = table.half[0].max(table.half[1]) * r.random_range(0.7f32..1.1) + 0.25;
        let pos = [at[0] + dist * ang.cos(), at[1] + dist * ang.sin()];
        // Local front (-y) faces the table: yaw so that -y points along -(cos, sin).
        let yaw = ang - FRAC_PI_2 + r.random_range(-0.3f32..0.3);
        let fp = footprint(&chair, yaw, pos);
        if inner.contains(fp.lo, 0.0)
            && inner.contains(fp.hi, 0.0)
            && !placed.iter().any(|p| p.overlaps(&fp))
        {
            emit(&chair, yaw, pos, prims);
            placed.push(fp);
        }
    }
}

fn emit(item: &Item, yaw: f32, at: [f32; 2], out: &mut Vec<Primitive>) {
    let rot = yaw_rotation(yaw);
    let t = Vector3::new(at[0], at[1], 0.0);
    out.extend(item.prims.iter().map(|p| Primitive {
        pos: rot * p.pos + t,
        rot: rot * p.rot,
        ..*p
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_cluttered_and_deterministic() {
        let cfg = IndoorSceneConfig::default();
        let a = build_scene(3, 1, &cfg);
        let b = build_scene(3, 1, &cfg);
        assert_eq!(a.bvh.primitives(), b.bvh.primitives());
        let c = build_scene(3, 2, &cfg);
        assert_ne!(a.bvh.primitives().len(), 0);
        assert_ne!(a.bvh.primitives(), c.bvh.primitives());
        let total: usize = (0..10)
            .map(|i| build_scene(9, i, &cfg).bvh.primitives().len())
            .sum();
        assert!(total / 10 > 60, "mean primitives per scene {}", total / 10);
    }

    #[test]
    fn a_chair_faces_its_table() {
        // yaw = ang - pi/2 maps local -y onto -(cos ang, sin ang).
        let ang = 0.7f32;
        let m = yaw_rotation(ang - FRAC_PI_2);
        let front = m * Vector3::new(0.0, -1.0, 0.0);
        assert!((front.x + ang.cos()).abs() < 1e-6 && (front.y + ang.sin()).abs() < 1e-6);
    }
}
