//! Street furniture: parked cars, street lights, sign poles, trees (trunk +
//! porous crown), pedestrians, and fences / walls along open lots.

// The generator's ranges (0..3.14, 0..6.28) and angles (1.5708) are part of its versioned
// definition: writing them as consts::PI / TAU would change every generated dataset.
#![allow(clippy::approx_constant)]

use super::path::Centreline;
use super::street::Section;
use crate::raycast::{Material, Primitive};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Places `local` (x along the road, y left, z up, relative to the road point at
/// `(s, lateral)` on the ground) into the world.
fn put(line: &Centreline, s: f32, lateral: f32, ground: f32, local: Primitive) -> Primitive {
    let rot = line.upright(s);
    let base = line.point(s, lateral, ground);
    let p = rot * local.pos;
    Primitive {
        pos: Vector3::new(base[0] + p.x, base[1] + p.y, base[2] + p.z),
        rot: rot * local.rot,
        ..local
    }
}

fn wheel_rot() -> Matrix3<f32> {
    *Rotation3::from_axis_angle(&Vector3::x_axis(), std::f32::consts::FRAC_PI_2).matrix()
}

/// One side of a stretch of street: arc lengths `[s0, s1]` along `line`, on side `side`
/// (+1 left, -1 right) of a street with cross-section `sec`.
#[derive(Clone, Copy)]
pub struct Frontage<'a> {
    pub line: &'a Centreline,
    pub sec: &'a Section,
    pub side: f32,
    pub s0: f32,
    pub s1: f32,
}

/// Cars, poles, trees, signs and pedestrians along one frontage.
pub fn street_furniture(r: &mut ChaCha8Rng, f: Frontage<'_>, out: &mut Vec<Primitive>) {
    let (line, sec, side, s0, s1) = (f.line, f.sec, f.side, f.s0, f.s1);
    // Parked cars along the curb.
    let mut s = s0 + r.random_range(0.0f32..10.0);
    while s < s1 {
        let len = r.random_range(3.8f32..4.9);
        if r.random_bool(0.6) {
            car(r, line, s + 0.5 * len, side * (sec.road_half - 1.1), out);
        }
        s += len + r.random_range(0.6f32..8.0);
    }
    // Street lights near the curb, on the sidewalk.
    let mut s = s0 + r.random_range(0.0f32..20.0);
    let spacing = r.random_range(20.0f32..40.0);
    while s < s1 {
        let lat = side * (sec.road_half + 0.5);
        let h = r.random_range(5.0f32..8.0);
        let metal = Material::new(0.5, 0.0);
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cylinder([0.0, 0.0, 0.5 * h], 0.08, 0.5 * h).with_material(metal),
        ));
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cuboid([0.0, -side * 0.7, h], [0.06, 0.7, 0.05], 0.0).with_material(metal),
        ));
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cuboid([0.0, -side * 1.3, h - 0.1], [0.25, 0.15, 0.08], 0.0)
                .with_material(Material::new(0.8, 0.0)),
        ));
        s += spacing;
    }
    // Trees (some streets have none).
    if r.random_bool(0.6) {
        let mut s = s0 + r.random_range(0.0f32..10.0);
        let spacing = r.random_range(7.0f32..16.0);
        while s < s1 {
            tree(
                r,
                line,
                s,
                side * (sec.road_half + 0.5 * sec.walk + 0.3),
                sec.curb,
                out,
            );
            s += spacing * r.random_range(0.7f32..1.3);
        }
    }
    // Sign poles and pedestrians.
    for _ in 0..((s1 - s0) / 25.0) as usize {
        let s = r.random_range(s0..s1);
        let lat = side * (sec.road_half + r.random_range(0.3f32..0.8));
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cylinder([0.0, 0.0, 1.3], 0.04, 1.3),
        ));
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cuboid([0.0, 0.0, 2.4], [0.02, 0.3, 0.3], 0.0)
                .with_material(Material::new(0.95, 0.0)),
        ));
    }
    for _ in 0..((s1 - s0) / 12.0) as usize {
        let s = r.random_range(s0..s1);
        let lat = side * (sec.road_half + r.random_range(0.8f32..sec.walk.max(1.0)));
        let h = r.random_range(1.0f32..1.35);
        let m = Material::new(r.random_range(0.2f32..0.6), 0.0);
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::ellipsoid(
                [0.0, 0.0, 0.5 * h],
                [0.2, 0.28, 0.5 * h],
                r.random_range(0.0f32..6.28),
            )
            .with_material(m),
        ));
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::sphere([0.0, 0.0, h + 0.15], 0.11).with_material(m),
        ));
    }
}

fn car(r: &mut ChaCha8Rng, line: &Centreline, s: f32, lat: f32, out: &mut Vec<Primitive>) {
    let (hl, hw) = (r.random_range(1.9f32..2.45), r.random_range(0.85f32..0.95));
    let paint = Material::new(r.random_range(0.2f32..0.9), 0.0);
    let glass = Material::new(0.1, 0.3);
    let yaw = r.random_range(-0.05f32..0.05);
    let clear = 0.25;
    let body_h = r.random_range(0.55f32..0.75);
    out.push(put(
        line,
        s,
        lat,
        0.0,
        Primitive::cuboid(
            [0.0, 0.0, clear + 0.5 * body_h],
            [hl, hw, 0.5 * body_h],
            yaw,
        )
        .with_material(paint),
    ));
    let cab_h = r.random_range(0.4f32..0.6);
    let cab_l = hl * r.random_range(0.45f32..0.6);
    out.push(put(
        line,
        s,
        lat,
        0.0,
        Primitive::cuboid(
            [-0.15 * hl, 0.0, clear + body_h + 0.5 * cab_h],
            [cab_l, hw - 0.08, 0.5 * cab_h],
            yaw,
        )
        .with_material(glass),
    ));
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let w = Primitive::cylinder_rot(
            [sx * (hl - 0.65), sy * (hw - 0.1), 0.32],
            0.32,
            0.1,
            wheel_rot(),
        )
        .with_material(Material::new(0.05, 0.0));
        out.push(put(line, s, lat, 0.0, w));
    }
}

fn tree(
    r: &mut ChaCha8Rng,
    line: &Centreline,
    s: f32,
    lat: f32,
    ground: f32,
    out: &mut Vec<Primitive>,
) {
    let trunk_h = r.random_range(2.0f32..3.5);
    let bark = Material::new(0.35, 0.0);
    out.push(put(
        line,
        s,
        lat,
        ground,
        Primitive::cylinder(
            [0.0, 0.0, 0.5 * trunk_h],
            r.random_range(0.12f32..0.3),
            0.5 * trunk_h,
        )
        .with_material(bark),
    ));
    let leaves = Material::new(0.45, 0.55);
    let crown = r.random_range(1.5f32..3.0);
    for _ in 0..r.random_range(2..5) {
        let c = [
            r.random_range(-0.6f32..0.6) * crown,
            r.random_range(-0.6f32..0.6) * crown,
            trunk_h + crown * r.random_range(0.6f32..1.2),
        ];
        let rr = crown * r.random_range(0.6f32..1.0);
        out.push(put(
            line,
            s,
            lat,
            ground,
            Primitive::ellipsoid(c, [rr, rr, rr * 0.8], 0.0).with_material(leaves),
        ));
    }
}

/// A fence (posts + rails + mesh) or a wall along an open lot (the frontage).
pub fn boundary(r: &mut ChaCha8Rng, f: Frontage<'_>, out: &mut Vec<Primitive>) {
    let (line, sec, side, s0, s1) = (f.line, f.sec, f.side, f.s0, f.s1);
    let lat = side * (sec.road_half + sec.walk);
    let c = 0.5 * (s0 + s1);
    let half = 0.5 * (s1 - s0);
    if r.random_bool(0.5) {
        let h = r.random_range(0.6f32..2.0);
        out.push(put(
            line,
            c,
            lat,
            sec.curb - 0.3,
            Primitive::cuboid(
                [0.0, 0.0, 0.5 * h + 0.15],
                [half, 0.12, 0.5 * h + 0.15],
                0.0,
            )
            .with_material(Material::new(0.5, 0.0)),
        ));
        return;
    }
    let h = r.random_range(1.0f32..2.0);
    let metal = Material::new(0.6, 0.0);
    let mut s = s0;
    while s <= s1 {
        out.push(put(
            line,
            s,
            lat,
            sec.curb,
            Primitive::cuboid([0.0, 0.0, 0.5 * h], [0.03, 0.03, 0.5 * h], 0.0).with_material(metal),
        ));
        s += 2.0;
    }
    for z in [0.15, h - 0.05] {
        out.push(put(
            line,
            c,
            lat,
            sec.curb,
            Primitive::cuboid([0.0, 0.0, z], [half, 0.02, 0.025], 0.0).with_material(metal),
        ));
    }
    out.push(put(
        line,
        c,
        lat,
        sec.curb,
        Primitive::cuboid([0.0, 0.0, 0.5 * h], [half, 0.01, 0.5 * h - 0.1], 0.0)
            .with_material(Material::new(0.5, 0.7)),
    ));
}
