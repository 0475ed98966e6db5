//! Apartment layouts: a rectangular footprint split (BSP) into rooms of 3-10 m,
//! with floor, ceiling, walls with door and window openings, skirting boards
//! and window sills.

use crate::raycast::{Material, Primitive};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// An axis-aligned rectangle on the floor plane (x, y), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub lo: [f32; 2],
    pub hi: [f32; 2],
}

impl Rect {
    pub fn size(&self, axis: usize) -> f32 {
        self.hi[axis] - self.lo[axis]
    }

    pub fn contains(&self, p: [f32; 2], margin: f32) -> bool {
        (0..2).all(|a| p[a] >= self.lo[a] + margin && p[a] <= self.hi[a] - margin)
    }

    pub fn overlaps(&self, o: &Rect) -> bool {
        (0..2).all(|a| self.lo[a] < o.hi[a] && o.lo[a] < self.hi[a])
    }

    pub fn inflated(&self, m: f32) -> Rect {
        Rect {
            lo: [self.lo[0] - m, self.lo[1] - m],
            hi: [self.hi[0] + m, self.hi[1] + m],
        }
    }
}

/// An opening in a wall between two rooms, for routing the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Door {
    /// Centre of the opening on the floor plane.
    pub centre: [f32; 2],
    /// Axis the wall's normal points along (0: x, 1: y).
    pub normal_axis: usize,
    pub width: f32,
}

/// The building shell of one scene.
#[derive(Clone, Debug)]
pub struct Layout {
    pub rooms: Vec<Rect>,
    pub doors: Vec<Door>,
    pub ceiling_m: f32,
    pub wall_thickness_m: f32,
}

/// A straight wall piece: runs along `axis` at `fixed` on the other axis.
struct Wall {
    axis: usize,
    fixed: f32,
    from: f32,
    to: f32,
    /// (start, end, bottom, top) along the wall.
    openings: Vec<[f32; 4]>,
}

/// Draws a layout and appends its shell primitives to `out`.
pub fn build_layout(rng: &mut ChaCha8Rng, out: &mut Vec<Primitive>) -> Layout {
    let w = rng.random_range(4.0f32..13.0);
    let d = rng.random_range(4.0f32..11.0);
    let ceiling_m = rng.random_range(2.4f32..3.1);
    let th = rng.random_range(0.08f32..0.2);
    let foot = Rect {
        lo: [0.0, 0.0],
        hi: [w, d],
    };
    let mut rooms = Vec::new();
    let mut splits = Vec::new();
    split(rng, foot, 0, &mut rooms, &mut splits);
    let mut walls = Vec::new();
    let mut doors = Vec::new();
    for (axis, fixed, from, to) in splits {
        // One door (sometimes a wide open passage) per splitting wall; the splits
        // of the children cross it, so keep the door inside one stretch of it.
        let wide = rng.random_bool(0.25);
        let width = if wide {
            rng.random_range(1.2f32..2.2)
        } else {
            rng.random_range(0.8f32..1.0)
        };
        let top = if wide {
            ceiling_m - rng.random_range(0.0f32..0.4)
        } else {
            rng.random_range(2.0f32..2.2).min(ceiling_m - 0.1)
        };
        let centre_along = pick_door(rng, axis, fixed, from, to, width, &rooms);
        let mut c = [0.0; 2];
        c[axis] = centre_along;
        c[1 - axis] = fixed;
        doors.push(Door {
            centre: c,
            normal_axis: 1 - axis,
            width,
        });
        walls.push(Wall {
            axis,
            fixed,
            from,
            to,
            openings: vec![[
                centre_along - 0.5 * width,
                centre_along + 0.5 * width,
                0.0,
                top,
            ]],
        });
    }
    // Exterior walls with windows.
    for (axis, fixed) in [(0usize, 0.0f32), (0, d), (1, 0.0), (1, w)] {
        let len = if axis == 0 { w } else { d };
        let mut openings = Vec::new();
        let n_win = rng.random_range(0..=((len / 2.5) as usize).min(3));
        for k in 0..n_win {
            let slot = len / n_win as f32;
            let ww = rng.random_range(0.6f32..(slot * 0.7).clamp(0.7, 2.0));
            let c = slot * (k as f32 + 0.5) + rng.random_range(-0.1f32..0.1) * slot;
            let bottom = rng.random_range(0.5f32..1.0);
            let top = (bottom + rng.random_range(0.9f32..1.6)).min(ceiling_m - 0.2);
            openings.push([c - 0.5 * ww, c + 0.5 * ww, bottom, top]);
        }
        let out_off = if fixed == 0.0 { -th } else { th };
        walls.push(Wall {
            axis,
            fixed: fixed + 0.5 * out_off,
            from: -th,
            to: len + th,
            openings,
        });
    }
    let shell = Material::new(rng.random_range(0.4f32..0.9), 0.0);
    for wall in &walls {
        emit_wall(wall, th, ceiling_m, shell, out);
    }
    // Floor and ceiling slabs.
    out.push(
        Primitive::aabox([-th, -th, -0.1], [w + th, d + th, 0.0])
            .with_material(Material::new(0.5, 0.0)),
    );
    out.push(
        Primitive::aabox([-th, -th, ceiling_m], [w + th, d + th, ceiling_m + 0.1])
            .with_material(shell),
    );
    if rng.random_bool(0.6) {
        emit_skirting(&rooms, th, out);
    }
    if rng.random_bool(0.3) {
        // A ceiling beam across the footprint.
        let along = rng.random_range(0..2usize);
        let pos = rng.random_range(1.0f32..(foot.size(1 - along) - 1.0).max(1.1));
        let depth = rng.random_range(0.15f32..0.4);
        let mut lo = [0.0, 0.0, ceiling_m - depth];
        let mut hi = [foot.hi[0], foot.hi[1], ceiling_m];
        lo[1 - along] = pos - 0.15;
        hi[1 - along] = pos + 0.15;
        out.push(Primitive::aabox(lo, hi).with_material(shell));
    }
    Layout {
        rooms,
        doors,
        ceiling_m,
        wall_thickness_m: th,
    }
}

/// Recursive split; `splits` gets (axis of the wall, fixed coordinate, from, to).
fn split(
    rng: &mut ChaCha8Rng,
    r: Rect,
    depth: u32,
    rooms: &mut Vec<Rect>,
    splits: &mut Vec<(usize, f32, f32, f32)>,
) {
    let long = if r.size(0) >= r.size(1) { 0 } else { 1 };
    let len = r.size(long);
    let want = len > 10.0 || (len >= 6.0 && depth < 3 && rng.random_bool(0.75));
    if !want {
        rooms.push(r);
        return;
    }
    let cut = r.lo[long]
        + if len > 6.2 {
            rng.random_range(3.0f32..len - 3.0)
        } else {
            0.5 * len
        };
    let (mut a, mut b) = (r, r);
    a.hi[long] = cut;
    b.lo[long] = cut;
    // The wall runs along the other axis at `cut`.
    splits.push((1 - long, cut, r.lo[1 - long], r.hi[1 - long]));
    split(rng, a, depth + 1, rooms, splits);
    split(rng, b, depth + 1, rooms, splits);
}

/// A door position along a split wall that lies inside a single room on each side.
fn pick_door(
    rng: &mut ChaCha8Rng,
    axis: usize,
    fixed: f32,
    from: f32,
    to: f32,
    width: f32,
    rooms: &[Rect],
) -> f32 {
    let half = 0.5 * width + 0.25;
    let mut best = 0.5 * (from + to);
    for _ in 0..30 {
        let c = rng.random_range((from + half).min(to - half)..(to - half).max(from + half + 1e-3));
        let mut p = [0.0; 2];
        p[axis] = c;
        let ok = [-0.3f32, 0.3].iter().all(|off| {
            p[1 - axis] = fixed + off;
            rooms
                .iter()
                .any(|r| r.lo[axis] <= c - half && r.hi[axis] >= c + half && r.contains(p, 0.0))
        });
        best = c;
        if ok {
            break;
        }
    }
    best
}

fn emit_wall(w: &Wall, th: f32, height: f32, mat: Material, out: &mut Vec<Primitive>) {
    let mut ops = w.openings.clone();
    ops.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let mut piece = |s0: f32, s1: f32, z0: f32, z1: f32| {
        if s1 - s0 > 1e-3 && z1 - z0 > 1e-3 {
            let mut lo = [0.0, 0.0, z0];
            let mut hi = [0.0, 0.0, z1];
            lo[w.axis] = s0;
            hi[w.axis] = s1;
            lo[1 - w.axis] = w.fixed - 0.5 * th;
            hi[1 - w.axis] = w.fixed + 0.5 * th;
            out.push(Primitive::aabox(lo, hi).with_material(mat));
        }
    };
    let mut s = w.from;
    for o in &ops {
        let (o0, o1) = (o[0].max(s), o[1].min(w.to));
        piece(s, o0, 0.0, height);
        piece(o0, o1, 0.0, o[2]);
        piece(o0, o1, o[3], height);
        s = o1.max(s);
    }
    piece(s, w.to, 0.0, height);
    // Window sills (openings not reaching the floor).
    for o in ops.iter().filter(|o| o[2] > 0.05) {
        let mut lo = [0.0, 0.0, o[2] - 0.03];
        let mut hi = [0.0, 0.0, o[2]];
        lo[w.axis] = o[0] - 0.05;
        hi[w.axis] = o[1] + 0.05;
        lo[1 - w.axis] = w.fixed - 0.5 * th - 0.06;
        hi[1 - w.axis] = w.fixed + 0.5 * th + 0.06;
        out.push(Primitive::aabox(lo, hi).with_material(Material::new(0.7, 0.0)));
    }
}

fn emit_skirting(rooms: &[Rect], th: f32, out: &mut Vec<Primitive>) {
    let (h, t) = (0.08f32, 0.015f32);
    let m = Material::new(0.8, 0.0);
    for r in rooms {
        let (x0, y0, x1, y1) = (
            r.lo[0] + 0.5 * th,
            r.lo[1] + 0.5 * th,
            r.hi[0] - 0.5 * th,
            r.hi[1] - 0.5 * th,
        );
        out.push(Primitive::aabox([x0, y0, 0.0], [x1, y0 + t, h]).with_material(m));
        out.push(Primitive::aabox([x0, y1 - t, 0.0], [x1, y1, h]).with_material(m));
        out.push(Primitive::aabox([x0, y0, 0.0], [x0 + t, y1, h]).with_material(m));
        out.push(Primitive::aabox([x1 - t, y0, 0.0], [x1, y1, h]).with_material(m));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seed::{rng, Stream};

    #[test]
    fn rooms_tile_the_footprint_and_have_sane_sizes() {
        for s in 0..20 {
            let mut r = rng(s, Stream::IndoorScene, &[0]);
            let mut prims = Vec::new();
            let lay = build_layout(&mut r, &mut prims);
            let area: f32 = lay.rooms.iter().map(|r| r.size(0) * r.size(1)).sum();
            let (w, d) = lay.rooms.iter().fold((0.0f32, 0.0f32), |acc, r| {
                (acc.0.max(r.hi[0]), acc.1.max(r.hi[1]))
            });
            assert!((area - w * d).abs() < 1e-2, "rooms do not tile");
            for room in &lay.rooms {
                assert!(
                    room.size(0) >= 2.95
                        && room.size(1) >= 2.95
                        && room.size(0) <= 10.0
                        && room.size(1) <= 10.0,
                    "{room:?}"
                );
            }
            assert_eq!(lay.doors.len(), lay.rooms.len() - 1);
            assert!(prims.len() >= 6);
        }
    }
}
