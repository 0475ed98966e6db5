//! Furniture and clutter, built in a local frame: origin at the footprint
//! centre on the floor, z up, front towards -y, back (the wall side) at +y.

// The generator's ranges (0..3.14, 0..6.28) and angles (1.5708) are part of its versioned
// definition: writing them as consts::PI / TAU would change every generated dataset.
#![allow(clippy::approx_constant)]

use crate::raycast::{Material, Primitive};
use nalgebra::Rotation3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One piece of furniture in its local frame.
pub struct Item {
    pub prims: Vec<Primitive>,
    /// Half footprint along local x and y.
    pub half: [f32; 2],
    /// Reaches camera height (the camera path must avoid it).
    pub tall: bool,
}

/// What kinds exist, and whether each stands against a wall.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Table,
    Chair,
    Sofa,
    Bed,
    Shelf,
    Cabinet,
    Boxes,
    Bin,
    Lamp,
    Pillar,
    Ball,
    Plant,
    Radiator,
    Desk,
}

impl Kind {
    pub const ALL: [Kind; 14] = [
        Kind::Table,
        Kind::Chair,
        Kind::Sofa,
        Kind::Bed,
        Kind::Shelf,
        Kind::Cabinet,
        Kind::Boxes,
        Kind::Bin,
        Kind::Lamp,
        Kind::Pillar,
        Kind::Ball,
        Kind::Plant,
        Kind::Radiator,
        Kind::Desk,
    ];
    /// Relative frequency of each kind.
    pub const WEIGHTS: [f32; 14] = [
        1.2, 1.5, 0.6, 0.4, 1.2, 1.0, 1.2, 0.8, 0.5, 0.25, 0.4, 0.6, 0.5, 0.8,
    ];

    pub fn against_wall(self) -> bool {
        matches!(
            self,
            Kind::Sofa | Kind::Bed | Kind::Shelf | Kind::Cabinet | Kind::Radiator | Kind::Desk
        )
    }
}

fn mat(rng: &mut ChaCha8Rng) -> Material {
    // Mostly mid-grey; a few dark (absorbing) surfaces drop depth returns.
    let r = if rng.random_bool(0.08) {
        rng.random_range(0.05f32..0.2)
    } else {
        rng.random_range(0.3f32..0.9)
    };
    Material::new(r, 0.0)
}

fn bx(c: [f32; 3], h: [f32; 3], m: Material) -> Primitive {
    Primitive::cuboid(c, h, 0.0).with_material(m)
}

fn legs(out: &mut Vec<Primitive>, hx: f32, hy: f32, height: f32, r: f32, round: bool, m: Material) {
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let c = [sx * (hx - r), sy * (hy - r), 0.5 * height];
        out.push(if round {
            Primitive::cylinder(c, r, 0.5 * height).with_material(m)
        } else {
            bx(c, [r, r, 0.5 * height], m)
        });
    }
}

/// Fewer than `max_n` small objects (books, cups, bowls, boxes) on a surface at height `z` within `hx` x `hy`.
fn objects_on(
    rng: &mut ChaCha8Rng,
    out: &mut Vec<Primitive>,
    z: f32,
    hx: f32,
    hy: f32,
    max_n: usize,
) {
    for _ in 0..rng.random_range(0..max_n) {
        let (x, y) = (
            rng.random_range(-0.8 * hx..0.8 * hx),
            rng.random_range(-0.8 * hy..0.8 * hy),
        );
        let m = mat(rng);
        let p = match rng.random_range(0..4) {
            0 => {
                let h = [
                    rng.random_range(0.04f32..0.15),
                    rng.random_range(0.04f32..0.12),
                    rng.random_range(0.02f32..0.15),
                ];
                Primitive::cuboid([x, y, z + h[2]], h, rng.random_range(0.0f32..3.14))
            }
            1 => {
                let (r, hh) = (
                    rng.random_range(0.03f32..0.08),
                    rng.random_range(0.04f32..0.12),
                );
                Primitive::cylinder([x, y, z + hh], r, hh)
            }
            2 => {
                let r = rng.random_range(0.06f32..0.15);
                Primitive::ellipsoid([x, y, z], [r, r, 0.5 * r], 0.0)
            }
            _ => Primitive::sphere([x, y, z + 0.06], rng.random_range(0.04f32..0.09)),
        };
        out.push(p.with_material(m));
    }
}

/// Builds one item of `kind` for a room with ceiling height `ceiling_m`.
pub fn build(kind: Kind, rng: &mut ChaCha8Rng, ceiling_m: f32) -> Item {
    let mut p = Vec::new();
    let m = mat(rng);
    let (hx, hy, tall) = match kind {
        Kind::Table => {
            let h = rng.random_range(0.7f32..0.78);
            let t = rng.random_range(0.025f32..0.05);
            if rng.random_bool(0.3) {
                let r = rng.random_range(0.35f32..0.6);
                p.push(Primitive::cylinder([0.0, 0.0, h - 0.5 * t], r, 0.5 * t).with_material(m));
                p.push(
                    Primitive::cylinder([0.0, 0.0, 0.5 * (h - t)], 0.04, 0.5 * (h - t))
                        .with_material(m),
                );
                p.push(Primitive::cylinder([0.0, 0.0, 0.015], 0.25, 0.015).with_material(m));
                objects_on(rng, &mut p, h, 0.6 * r, 0.6 * r, 4);
                (r, r, false)
            } else {
                let (hx, hy) = (rng.random_range(0.4f32..1.0), rng.random_range(0.3f32..0.5));
                p.push(bx([0.0, 0.0, h - 0.5 * t], [hx, hy, 0.5 * t], m));
                legs(
                    &mut p,
                    hx - 0.03,
                    hy - 0.03,
                    h - t,
                    rng.random_range(0.02f32..0.035),
                    rng.random_bool(0.5),
                    m,
                );
                objects_on(rng, &mut p, h, hx, hy, 5);
                (hx, hy, false)
            }
        }
        Kind::Chair => {
            let (hw, sh) = (
                rng.random_range(0.2f32..0.26),
                rng.random_range(0.42f32..0.48),
            );
            p.push(bx([0.0, 0.0, sh], [hw, hw, 0.025], m));
            legs(&mut p, hw, hw, sh - 0.025, 0.015, rng.random_bool(0.5), m);
            let bh = rng.random_range(0.3f32..0.5);
            p.push(bx([0.0, hw - 0.02, sh + 0.5 * bh], [hw, 0.02, 0.5 * bh], m));
            (hw, hw, false)
        }
        Kind::Sofa => {
            let (hx, hy) = (
                rng.random_range(0.8f32..1.2),
                rng.random_range(0.4f32..0.48),
            );
            p.push(bx([0.0, 0.0, 0.22], [hx, hy, 0.2], m));
            p.push(bx([0.0, hy - 0.1, 0.55], [hx, 0.1, 0.3], m));
            p.push(bx([-hx + 0.1, 0.0, 0.5], [0.1, hy, 0.12], m));
            p.push(bx([hx - 0.1, 0.0, 0.5], [0.1, hy, 0.12], m));
            for k in 0..rng.random_range(0..3) {
                let x = -0.5 * hx + k as f32 * 0.5 * hx;
                p.push(
                    Primitive::ellipsoid([x, hy - 0.25, 0.6], [0.2, 0.08, 0.18], 0.0)
                        .with_material(mat(rng)),
                );
            }
            (hx, hy, false)
        }
        Kind::Bed => {
            let (hx, hy) = (
                rng.random_range(0.45f32..0.9),
                rng.random_range(0.95f32..1.05),
            );
            p.push(bx([0.0, 0.0, 0.15], [hx, hy, 0.15], m));
            p.push(bx([0.0, -0.02, 0.4], [hx - 0.03, hy - 0.05, 0.1], mat(rng)));
            p.push(bx([0.0, hy - 0.03, 0.5], [hx, 0.03, 0.5], m));
            p.push(
                Primitive::ellipsoid([0.0, hy - 0.3, 0.55], [0.7 * hx, 0.15, 0.07], 0.0)
                    .with_material(mat(rng)),
            );
            (hx, hy, false)
        }
        Kind::Shelf => {
            let (hx, hy) = (
                rng.random_range(0.4f32..1.0),
                rng.random_range(0.15f32..0.22),
            );
            let h = rng.random_range(1.0f32..2.2).min(ceiling_m - 0.1);
            let t = 0.015;
            p.push(bx([-hx + t, 0.0, 0.5 * h], [t, hy, 0.5 * h], m));
            p.push(bx([hx - t, 0.0, 0.5 * h], [t, hy, 0.5 * h], m));
            if rng.random_bool(0.7) {
                p.push(bx([0.0, hy - 0.005, 0.5 * h], [hx, 0.005, 0.5 * h], m));
            }
            let n = (h / 0.35) as usize;
            for k in 0..=n {
                let z = (k as f32 * h / n as f32).clamp(t, h - t);
                p.push(bx([0.0, 0.0, z], [hx - t, hy, t], m));
                if k < n {
                    objects_on(rng, &mut p, z + t, hx - 0.05, hy * 0.8, 5);
                }
            }
            (hx, hy, h > 1.1)
        }
        Kind::Cabinet => {
            let (hx, hy) = (
                rng.random_range(0.3f32..1.5),
                rng.random_range(0.25f32..0.32),
            );
            let h = rng.random_range(0.8f32..0.95);
            p.push(bx(
                [0.0, 0.01, 0.5 * h - 0.02],
                [hx, hy - 0.01, 0.5 * h - 0.02],
                m,
            ));
            p.push(bx(
                [0.0, -0.01, h - 0.02],
                [hx + 0.01, hy + 0.02, 0.02],
                mat(rng),
            ));
            let doors = (hx / 0.3).ceil() as usize;
            for k in 0..doors {
                let x = -hx + (k as f32 + 0.5) * 2.0 * hx / doors as f32;
                p.push(bx(
                    [x, -hy - 0.01, h - 0.15],
                    [0.05, 0.01, 0.01],
                    Material::new(0.8, 0.0),
                ));
            }
            objects_on(rng, &mut p, h, hx, hy, 4);
            if rng.random_bool(0.4) {
                // Wall cabinets above.
                let z0 = rng.random_range(1.45f32..1.6);
                let z1 = (z0 + rng.random_range(0.5f32..0.8)).min(ceiling_m - 0.05);
                p.push(bx(
                    [0.0, 0.12, 0.5 * (z0 + z1)],
                    [hx, 0.17, 0.5 * (z1 - z0)],
                    m,
                ));
            }
            (hx, hy, false)
        }
        Kind::Boxes => {
            let mut z = 0.0;
            let (mut hx, mut hy) = (0.0f32, 0.0f32);
            for _ in 0..rng.random_range(1..=3) {
                let h = [
                    rng.random_range(0.12f32..0.35),
                    rng.random_range(0.12f32..0.3),
                    rng.random_range(0.1f32..0.3),
                ];
                let yaw = rng.random_range(-0.3f32..0.3);
                p.push(Primitive::cuboid([0.0, 0.0, z + h[2]], h, yaw).with_material(mat(rng)));
                z += 2.0 * h[2];
                hx = hx.max(h[0] * 1.2);
                hy = hy.max(h[1] * 1.2);
            }
            (hx, hy, z > 1.0)
        }
        Kind::Bin => {
            let (r, hh) = (
                rng.random_range(0.12f32..0.25),
                rng.random_range(0.15f32..0.35),
            );
            p.push(Primitive::cylinder([0.0, 0.0, hh], r, hh).with_material(m));
            (r, r, false)
        }
        Kind::Lamp => {
            let h = rng.random_range(1.3f32..1.8);
            p.push(Primitive::cylinder([0.0, 0.0, 0.015], 0.15, 0.015).with_material(m));
            p.push(Primitive::cylinder([0.0, 0.0, 0.5 * h], 0.012, 0.5 * h).with_material(m));
            p.push(
                Primitive::cylinder([0.0, 0.0, h], rng.random_range(0.12f32..0.22), 0.12)
                    .with_material(mat(rng)),
            );
            (0.22, 0.22, true)
        }
        Kind::Pillar => {
            let r = rng.random_range(0.12f32..0.3);
            if rng.random_bool(0.5) {
                p.push(
                    Primitive::cylinder([0.0, 0.0, 0.5 * ceiling_m], r, 0.5 * ceiling_m)
                        .with_material(m),
                );
            } else {
                p.push(bx([0.0, 0.0, 0.5 * ceiling_m], [r, r, 0.5 * ceiling_m], m));
            }
            (r, r, true)
        }
        Kind::Ball => {
            let r = rng.random_range(0.1f32..0.3);
            p.push(Primitive::sphere([0.0, 0.0, r], r).with_material(m));
            (r, r, false)
        }
        Kind::Plant => {
            let (r, hh) = (
                rng.random_range(0.12f32..0.22),
                rng.random_range(0.12f32..0.25),
            );
            p.push(Primitive::cylinder([0.0, 0.0, hh], r, hh).with_material(m));
            let top = 2.0 * hh;
            let green = Material::new(0.35, 0.0);
            for _ in 0..rng.random_range(3..7) {
                let c = [
                    rng.random_range(-r..r),
                    rng.random_range(-r..r),
                    top + rng.random_range(0.1f32..0.8),
                ];
                let rr = rng.random_range(0.08f32..0.22);
                p.push(
                    Primitive::ellipsoid(
                        c,
                        [rr, rr * 0.8, rr * 1.2],
                        rng.random_range(0.0f32..3.0),
                    )
                    .with_material(green),
                );
            }
            (r + 0.2, r + 0.2, true)
        }
        Kind::Radiator => {
            let hx = rng.random_range(0.3f32..0.8);
            let n = (hx / 0.04) as usize;
            for k in 0..n {
                let x = -hx + (k as f32 + 0.5) * 2.0 * hx / n as f32;
                p.push(bx([x, 0.0, 0.4], [0.008, 0.04, 0.25], m));
            }
            p.push(
                Primitive::cylinder_rot(
                    [0.0, 0.0, 0.68],
                    0.012,
                    hx,
                    *Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), 1.5708).matrix(),
                )
                .with_material(m),
            );
            (hx, 0.05, false)
        }
        Kind::Desk => {
            let (hx, hy) = (rng.random_range(0.5f32..0.9), rng.random_range(0.3f32..0.4));
            let h = 0.74;
            p.push(bx([0.0, 0.0, h - 0.015], [hx, hy, 0.015], m));
            p.push(bx(
                [-hx + 0.02, 0.0, 0.5 * h],
                [0.02, hy, 0.5 * h - 0.01],
                m,
            ));
            p.push(bx([hx - 0.02, 0.0, 0.5 * h], [0.02, hy, 0.5 * h - 0.01], m));
            // Monitor on a stand, a computer tower under the desk.
            let (mw, mh) = (
                rng.random_range(0.22f32..0.35),
                rng.random_range(0.15f32..0.22),
            );
            p.push(bx(
                [0.0, 0.5 * hy, h + 0.12 + mh],
                [mw, 0.015, mh],
                Material::new(0.1, 0.0),
            ));
            p.push(bx([0.0, 0.5 * hy + 0.03, h + 0.06], [0.03, 0.02, 0.06], m));
            p.push(bx([0.0, 0.5 * hy, h + 0.005], [0.1, 0.08, 0.005], m));
            p.push(bx([hx - 0.25, 0.0, 0.22], [0.09, 0.22, 0.22], mat(rng)));
            objects_on(rng, &mut p, h, hx, 0.5 * hy, 3);
            (hx, hy, false)
        }
    };
    Item {
        prims: p,
        half: [hx, hy],
        tall,
    }
}

/// Thin frames on walls (pictures, boards, screens): a box of depth 1-4 cm.
pub fn wall_panel(rng: &mut ChaCha8Rng, ceiling_m: f32) -> Item {
    let (hx, hz) = (
        rng.random_range(0.15f32..0.9),
        rng.random_range(0.15f32..0.6),
    );
    let zc = rng.random_range((0.9 + hz)..(ceiling_m - 0.2 - hz).max(0.95 + hz));
    let hy = rng.random_range(0.005f32..0.02);
    let p = vec![bx([0.0, 0.05 - hy, zc], [hx, hy, hz], mat(rng))];
    Item {
        prims: p,
        half: [hx, 0.05],
        tall: false,
    }
}
