//! Procedural streets: road with curbs on a sloping, curving centreline,
//! sidewalks, building facades with recessed windows, gaps and alleys; street
//! furniture comes from [`super::objects`].

use super::objects::{self, Frontage};
use super::path::Centreline;
use crate::raycast::{Bvh, Material, Primitive};
use crate::seed::{rng, Stream};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Street parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StreetConfig {
    /// Extra street built before the first and after the last frame (80 m).
    pub margin_m: f32,
    /// Probability of a building (vs a gap) at each lot (0.8).
    pub building_density: f32,
}

impl Default for StreetConfig {
    fn default() -> Self {
        Self {
            margin_m: 80.0,
            building_density: 0.8,
        }
    }
}

/// A ray-castable street and its centreline.
#[derive(Clone, Debug)]
pub struct Street {
    pub bvh: Bvh,
    pub line: Centreline,
    /// Half width of the carriageway (m).
    pub road_half_m: f32,
}

/// Cross-section numbers shared by the builders (m): carriageway half width, curb height, sidewalk width.
pub struct Section {
    pub road_half: f32,
    pub curb: f32,
    pub walk: f32,
}

/// Builds the street of sequence `index`, long enough for arc lengths `[0, length_m]`.
pub fn build_street(seed: u64, index: u64, length_m: f32, cfg: &StreetConfig) -> Street {
    let mut r = rng(seed, Stream::OutdoorScene, &[index]);
    let (s0, s1) = (-cfg.margin_m, length_m + cfg.margin_m);
    let line = Centreline::random(&mut r, s0 - 20.0, s1 + 20.0);
    let sec = Section {
        road_half: r.random_range(3.5f32..7.0),
        curb: r.random_range(0.1f32..0.18),
        walk: r.random_range(2.0f32..5.0),
    };
    let mut prims = Vec::new();
    let asphalt = Material::new(0.15, 0.0);
    let pavement = Material::new(0.35, 0.0);
    let mut s = s0;
    while s < s1 {
        let step = 5.0;
        let c = s + 0.5 * step;
        let rot = line.frame(c);
        prims.push(
            Primitive::cuboid_rot(
                line.point(c, 0.0, -0.25),
                [0.5 * step + 0.05, sec.road_half, 0.25],
                rot,
            )
            .with_material(asphalt),
        );
        for side in [-1.0f32, 1.0] {
            // Sidewalk, and the ground behind it up to the buildings and beyond.
            let lat = side * (sec.road_half + 20.0);
            prims.push(
                Primitive::cuboid_rot(
                    line.point(c, lat, sec.curb - 0.25),
                    [0.5 * step + 0.05, 20.0, 0.25],
                    rot,
                )
                .with_material(pavement),
            );
        }
        s += step;
    }
    for side in [-1.0f32, 1.0] {
        let f = Frontage {
            line: &line,
            sec: &sec,
            side,
            s0,
            s1,
        };
        facades(&mut r, f, cfg, &mut prims);
        objects::street_furniture(&mut r, f, &mut prims);
    }
    Street {
        bvh: Bvh::build(prims),
        line,
        road_half_m: sec.road_half,
    }
}

/// Buildings along one frontage.
fn facades(r: &mut ChaCha8Rng, f: Frontage<'_>, cfg: &StreetConfig, out: &mut Vec<Primitive>) {
    let (line, sec, side, s0, s1) = (f.line, f.sec, f.side, f.s0, f.s1);
    let mut s = s0;
    while s < s1 {
        let width = r.random_range(8.0f32..30.0);
        if !r.random_bool(cfg.building_density as f64) {
            let gap = r.random_range(4.0f32..15.0);
            if r.random_bool(0.5) {
                let lot = Frontage {
                    s0: s,
                    s1: s + gap,
                    ..f
                };
                objects::boundary(r, lot, out);
            }
            s += gap;
            continue;
        }
        let c = s + 0.5 * width;
        let setback = if r.random_bool(0.6) {
            0.0
        } else {
            r.random_range(0.5f32..4.0)
        };
        let depth = r.random_range(8.0f32..15.0);
        let floors = r.random_range(2..8usize);
        let floor_h = r.random_range(2.8f32..3.6);
        let height = floors as f32 * floor_h + r.random_range(0.0f32..1.5);
        let recess = r.random_range(0.1f32..0.35);
        let front = sec.road_half + sec.walk + setback; // lateral distance of the facade plane
        let base = line.height(c) + sec.curb;
        let rot = line.upright(c);
        let mat = Material::new(r.random_range(0.25f32..0.8), 0.0);
        // Main block, its front recessed by `recess`.
        let lat = side * (front + recess + 0.5 * depth);
        let at = line.point(c, lat, 0.0);
        // Sunk 1.5 m so no gap opens under it on a slope.
        out.push(
            Primitive::cuboid_rot(
                [at[0], at[1], base + 0.5 * height - 0.75],
                [0.5 * width, 0.5 * depth, 0.5 * height + 0.75],
                rot,
            )
            .with_material(mat),
        );
        // Facade frame in front of it: piers between window columns, spandrels between floors.
        let lat_f = side * (front + 0.5 * recess);
        let spacing = r.random_range(2.0f32..3.5);
        let cols = ((width / spacing) as usize).max(1);
        let pier = r.random_range(0.4f32..1.0).min(0.5 * spacing);
        for k in 0..=cols {
            let sk = s + k as f32 * width / cols as f32;
            let p = line.point(c, lat_f, 0.0);
            let along = sk - c;
            let h = rot * nalgebra::Vector3::new(along, 0.0, 0.0);
            out.push(
                Primitive::cuboid_rot(
                    [p[0] + h.x, p[1] + h.y, base + 0.5 * height - 0.75],
                    [0.5 * pier, 0.5 * recess, 0.5 * height + 0.75],
                    rot,
                )
                .with_material(mat),
            );
        }
        let shop = r.random_bool(0.4);
        for f in 0..=floors {
            let z = base + f as f32 * floor_h;
            // Spandrel band under each window row (ground floor: shop fronts are taller).
            let band = if f == 0 {
                if shop {
                    0.3
                } else {
                    1.0
                }
            } else {
                r.random_range(0.8f32..1.3)
            };
            let p = line.point(c, lat_f, 0.0);
            out.push(
                Primitive::cuboid_rot(
                    [p[0], p[1], z + 0.5 * band],
                    [0.5 * width, 0.5 * recess, 0.5 * band],
                    rot,
                )
                .with_material(mat),
            );
            if f > 0 && f < floors && r.random_bool(0.15) {
                // A balcony slab with a solid parapet.
                let pb = line.point(c, side * (front - 0.6), 0.0);
                out.push(
                    Primitive::cuboid_rot([pb[0], pb[1], z + 0.1], [0.3 * width, 0.6, 0.1], rot)
                        .with_material(mat),
                );
                let pp = line.point(c, side * (front - 1.15), 0.0);
                out.push(
                    Primitive::cuboid_rot([pp[0], pp[1], z + 0.6], [0.3 * width, 0.05, 0.4], rot)
                        .with_material(mat),
                );
            }
        }
        s += width
            + if r.random_bool(0.3) {
                r.random_range(1.0f32..6.0)
            } else {
                0.0
            };
    }
}
