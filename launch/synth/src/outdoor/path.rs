//! The street centreline: a gently curving, sloping curve parameterised by arc
//! length, and frames along it for placing things beside the road.

// The generator's ranges (0..3.14, 0..6.28) and angles (1.5708) are part of its versioned
// definition: writing them as consts::PI / TAU would change every generated dataset.
#![allow(clippy::approx_constant)]

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// `heading(s) = h0 + a sin(2 pi s / l + p)`, `z(s) = b sin(2 pi s / m + q)`.
#[derive(Clone, Debug)]
pub struct Centreline {
    h0: f32,
    curve: (f32, f32, f32),
    hill: (f32, f32, f32),
    /// Planar positions every `STEP_M`, starting at `s_min`.
    xy: Vec<[f32; 2]>,
    s_min: f32,
}

const STEP_M: f32 = 0.5;

impl Centreline {
    /// A random centreline covering arc lengths `[s_min, s_max]`.
    pub fn random(rng: &mut ChaCha8Rng, s_min: f32, s_max: f32) -> Self {
        let h0 = rng.random_range(0.0f32..std::f32::consts::TAU);
        let curve = (
            rng.random_range(0.0f32..0.35),
            rng.random_range(150.0f32..400.0),
            rng.random_range(0.0f32..6.28),
        );
        let hill = (
            rng.random_range(0.0f32..4.0),
            rng.random_range(250.0f32..500.0),
            rng.random_range(0.0f32..6.28),
        );
        let mut c = Centreline {
            h0,
            curve,
            hill,
            xy: Vec::new(),
            s_min,
        };
        let n = ((s_max - s_min) / STEP_M).ceil() as usize + 2;
        let mut p = [0.0f32, 0.0];
        for k in 0..n {
            c.xy.push(p);
            let h = c.heading(s_min + (k as f32 + 0.5) * STEP_M);
            p = [p[0] + STEP_M * h.cos(), p[1] + STEP_M * h.sin()];
        }
        c
    }

    pub fn heading(&self, s: f32) -> f32 {
        let (a, l, p) = self.curve;
        self.h0 + a * (std::f32::consts::TAU * s / l + p).sin()
    }

    pub fn height(&self, s: f32) -> f32 {
        let (b, m, q) = self.hill;
        b * (std::f32::consts::TAU * s / m + q).sin()
    }

    /// Road grade (rad, uphill positive).
    pub fn grade(&self, s: f32) -> f32 {
        let (b, m, q) = self.hill;
        (b * std::f32::consts::TAU / m * (std::f32::consts::TAU * s / m + q).cos()).atan()
    }

    /// World point at arc length `s`, `lateral` metres to the left, `up` above the road.
    pub fn point(&self, s: f32, lateral: f32, up: f32) -> [f32; 3] {
        let f = ((s - self.s_min) / STEP_M).clamp(0.0, (self.xy.len() - 1) as f32);
        let i = (f as usize).min(self.xy.len() - 2);
        let w = f - i as f32;
        let (a, b) = (self.xy[i], self.xy[i + 1]);
        let h = self.heading(s);
        let (x, y) = (
            a[0] + w * (b[0] - a[0]) - lateral * h.sin(),
            a[1] + w * (b[1] - a[1]) + lateral * h.cos(),
        );
        [x, y, self.height(s) + up]
    }

    /// Rotation of the road frame at `s` (x along the road, y left, z up; pitched by the grade).
    pub fn frame(&self, s: f32) -> Matrix3<f32> {
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading(s));
        let pitch = Rotation3::from_axis_angle(&Vector3::y_axis(), -self.grade(s));
        *(yaw * pitch).matrix()
    }

    /// Rotation with yaw only (upright objects).
    pub fn upright(&self, s: f32) -> Matrix3<f32> {
        *Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading(s)).matrix()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn centreline_is_arc_length_parameterised() {
        let mut r = ChaCha8Rng::seed_from_u64(3);
        let c = Centreline::random(&mut r, -50.0, 300.0);
        let (a, b) = (c.point(10.0, 0.0, 0.0), c.point(20.0, 0.0, 0.0));
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        assert!((d - 10.0).abs() < 0.05, "planar distance {d}");
        // Lateral offsets are perpendicular to the heading.
        let l = c.point(10.0, 3.0, 0.0);
        let off = ((l[0] - a[0]).powi(2) + (l[1] - a[1]).powi(2)).sqrt();
        assert!((off - 3.0).abs() < 1e-4);
        let f = c.frame(10.0) * Vector3::x();
        assert!((f.z - c.grade(10.0).sin()).abs() < 1e-5);
    }
}
