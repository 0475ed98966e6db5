//! Hand-held camera paths through an indoor scene: waypoints in free floor
//! space, routed through doors, smoothed with a Catmull-Rom spline and
//! resampled by arc length; the view direction sweeps around the heading.

use super::layout::Rect;
use super::scene::IndoorScene;
use crate::seed::{rng, Stream};
use crate::sensor::{camera_pose, Pose};
use rand::Rng;

/// A way out of a room: the room it leads to, and the path's points before, in and after the door.
type Exit = (usize, [f32; 2], [f32; 2], [f32; 2]);
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Camera-path parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrajectoryConfig {
    /// Lowest / highest camera height (1.2 / 1.7 m).
    pub height_min_m: f32,
    pub height_max_m: f32,
    /// Amplitude of the yaw sweep about the heading (20 deg).
    pub yaw_sweep_deg: f32,
    /// Mean pitch (-18 deg: looking slightly down) and its sweep (18 deg).
    pub pitch_mean_deg: f32,
    pub pitch_sweep_deg: f32,
    /// Roll wobble amplitude (8 deg).
    pub roll_deg: f32,
    /// Clearance kept from walls (0.6 m) and from tall furniture (0.35 m).
    pub wall_margin_m: f32,
    pub obstacle_margin_m: f32,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            height_min_m: 1.2,
            height_max_m: 1.7,
            yaw_sweep_deg: 20.0,
            pitch_mean_deg: -18.0,
            pitch_sweep_deg: 18.0,
            roll_deg: 8.0,
            wall_margin_m: 0.6,
            obstacle_margin_m: 0.35,
        }
    }
}

const STEP_M: f32 = 0.02;

/// A camera path, sampled every 2 cm of arc length.
#[derive(Clone, Debug)]
pub struct Trajectory {
    points: Vec<[f32; 2]>,
    height: f32,
    /// (amplitude rad, wavelength m, phase rad) of yaw, pitch, roll and height terms.
    yaw: [(f32, f32, f32); 2],
    pitch: (f32, f32, f32),
    pitch_mean: f32,
    roll: (f32, f32, f32),
    bob: (f32, f32, f32),
}

impl Trajectory {
    /// Length of the path (m).
    #[cfg(test)]
    pub fn length_m(&self) -> f32 {
        (self.points.len().saturating_sub(1)) as f32 * STEP_M
    }

    /// Camera pose (camera -> world) at arc length `s_m` (clamped to the path).
    pub fn pose_at(&self, s_m: f32) -> Pose {
        let n = self.points.len();
        let f = (s_m / STEP_M).clamp(0.0, (n - 1) as f32);
        let i = (f as usize).min(n.saturating_sub(2));
        let w = f - i as f32;
        let (a, b) = (self.points[i], self.points[(i + 1).min(n - 1)]);
        let p = [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])];
        // Heading from a +-0.3 m chord: smooth through the spline's turns.
        let k = (0.3 / STEP_M) as usize;
        let (ha, hb) = (
            self.points[i.saturating_sub(k)],
            self.points[(i + k).min(n - 1)],
        );
        let heading = (hb[1] - ha[1]).atan2(hb[0] - ha[0]);
        let wave = |(amp, lambda, phase): (f32, f32, f32)| {
            amp * (std::f32::consts::TAU * s_m / lambda + phase).sin()
        };
        let yaw = heading + wave(self.yaw[0]) + wave(self.yaw[1]);
        let pitch = self.pitch_mean + wave(self.pitch);
        let z = self.height + wave(self.bob);
        camera_pose(
            [p[0] as f64, p[1] as f64, z as f64],
            yaw as f64,
            pitch as f64,
            wave(self.roll) as f64,
        )
    }
}

/// Plans a path of at least `length_m` through `scene` (scene `index`).
pub fn plan(
    scene: &IndoorScene,
    seed: u64,
    index: u64,
    length_m: f32,
    cfg: &TrajectoryConfig,
) -> Trajectory {
    let mut r = rng(seed, Stream::IndoorTrajectory, &[index]);
    let rooms = &scene.layout.rooms;
    let margin = cfg.wall_margin_m + 0.5 * scene.layout.wall_thickness_m;
    let mut room = r.random_range(0..rooms.len());
    let mut way =
        vec![free_point(&mut r, scene, &rooms[room], margin, cfg, None)
            .unwrap_or(centre(&rooms[room]))];
    let mut total = 0.0f32;
    let mut guard = 0;
    while total < length_m + 2.0 && guard < 200 {
        guard += 1;
        for _ in 0..r.random_range(1..=3) {
            let last = *way.last().unwrap_or(&centre(&rooms[room]));
            if let Some(p) = free_point(&mut r, scene, &rooms[room], margin, cfg, Some(last)) {
                total += dist(last, p);
                way.push(p);
            }
        }
        // Leave through a door of this room, if it has one.
        let exits: Vec<Exit> = scene
            .layout
            .doors
            .iter()
            .filter_map(|d| {
                let mut a = d.centre;
                let mut b = d.centre;
                a[d.normal_axis] -= 0.7;
                b[d.normal_axis] += 0.7;
                let ra = rooms.iter().position(|q| q.contains(a, 0.0))?;
                let rb = rooms.iter().position(|q| q.contains(b, 0.0))?;
                if ra == room {
                    Some((rb, a, d.centre, b))
                } else if rb == room {
                    Some((ra, b, d.centre, a))
                } else {
                    None
                }
            })
            .collect();
        if !exits.is_empty() && r.random_bool(0.7) {
            let (next, a, c, b) = exits[r.random_range(0..exits.len())];
            for p in [a, c, b] {
                total += dist(*way.last().unwrap_or(&p), p);
                way.push(p);
            }
            room = next;
        }
    }
    let points = resample(&spline(&way));
    let deg = |d: f32| d.to_radians();
    let mut wave = |amp: f32, l0: f32, l1: f32| {
        (
            amp,
            r.random_range(l0..l1),
            r.random_range(0.0..std::f32::consts::TAU),
        )
    };
    Trajectory {
        points,
        height: 0.0,
        yaw: [
            wave(deg(cfg.yaw_sweep_deg), 3.0, 6.0),
            wave(deg(0.3 * cfg.yaw_sweep_deg), 1.2, 2.0),
        ],
        pitch: wave(deg(cfg.pitch_sweep_deg), 2.0, 4.0),
        pitch_mean: deg(cfg.pitch_mean_deg),
        roll: wave(deg(cfg.roll_deg), 1.5, 3.0),
        bob: wave(0.5 * (cfg.height_max_m - cfg.height_min_m), 3.0, 6.0),
    }
    .with_height(0.5 * (cfg.height_min_m + cfg.height_max_m))
}

impl Trajectory {
    fn with_height(mut self, h: f32) -> Self {
        self.height = h;
        self
    }
}

fn centre(r: &Rect) -> [f32; 2] {
    [0.5 * (r.lo[0] + r.hi[0]), 0.5 * (r.lo[1] + r.hi[1])]
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn blocked(scene: &IndoorScene, p: [f32; 2], m: f32) -> bool {
    scene
        .obstacles
        .iter()
        .any(|o| o.inflated(m).contains(p, 0.0))
}

/// A random floor point of `room` clear of walls and tall furniture, reachable
/// from `from` along a clear straight line.
fn free_point(
    r: &mut ChaCha8Rng,
    scene: &IndoorScene,
    room: &Rect,
    margin: f32,
    cfg: &TrajectoryConfig,
    from: Option<[f32; 2]>,
) -> Option<[f32; 2]> {
    let m = margin.min(0.45 * room.size(0)).min(0.45 * room.size(1));
    for _ in 0..30 {
        let p = [
            r.random_range(room.lo[0] + m..room.hi[0] - m),
            r.random_range(room.lo[1] + m..room.hi[1] - m),
        ];
        if blocked(scene, p, cfg.obstacle_margin_m) {
            continue;
        }
        let clear = from.is_none_or(|f| {
            let n = (dist(f, p) / 0.1).ceil() as usize;
            (0..=n).all(|k| {
                let t = k as f32 / n.max(1) as f32;
                !blocked(
                    scene,
                    [f[0] + t * (p[0] - f[0]), f[1] + t * (p[1] - f[1])],
                    cfg.obstacle_margin_m,
                )
            })
        });
        if clear && from.is_none_or(|f| dist(f, p) > 0.8) {
            return Some(p);
        }
    }
    None
}

/// Uniform Catmull-Rom through the waypoints, 20 samples per segment.
fn spline(way: &[[f32; 2]]) -> Vec<[f32; 2]> {
    if way.len() < 2 {
        return way.to_vec();
    }
    let get = |i: isize| way[i.clamp(0, way.len() as isize - 1) as usize];
    let mut out = Vec::new();
    for i in 0..way.len() as isize - 1 {
        let (p0, p1, p2, p3) = (get(i - 1), get(i), get(i + 1), get(i + 2));
        for k in 0..20 {
            let t = k as f32 / 20.0;
            let (t2, t3) = (t * t, t * t * t);
            let c = |a: usize| {
                0.5 * (2.0 * p1[a]
                    + (p2[a] - p0[a]) * t
                    + (2.0 * p0[a] - 5.0 * p1[a] + 4.0 * p2[a] - p3[a]) * t2
                    + (3.0 * p1[a] - p0[a] - 3.0 * p2[a] + p3[a]) * t3)
            };
            out.push([c(0), c(1)]);
        }
    }
    out.push(*way.last().unwrap_or(&[0.0, 0.0]));
    out
}

/// Resamples a polyline every `STEP_M` of arc length.
fn resample(line: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut out = vec![*line.first().unwrap_or(&[0.0, 0.0])];
    let mut carry = 0.0f32;
    for w in line.windows(2) {
        let seg = dist(w[0], w[1]);
        let mut s = STEP_M - carry;
        while s <= seg {
            let t = s / seg;
            out.push([
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
            ]);
            s += STEP_M;
        }
        carry = seg - (s - STEP_M);
    }
    if out.len() < 2 {
        let p = out[0];
        out.push([p[0] + STEP_M, p[1]]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::indoor::scene::{build_scene, IndoorSceneConfig};

    #[test]
    fn path_is_long_enough_smooth_and_indoors() {
        let cfg = TrajectoryConfig::default();
        for i in 0..5 {
            let scene = build_scene(11, i, &IndoorSceneConfig::default());
            let traj = plan(&scene, 11, i, 12.0, &cfg);
            assert!(traj.length_m() >= 12.0, "length {}", traj.length_m());
            for w in traj.points.windows(2) {
                assert!(dist(w[0], w[1]) < 0.021);
            }
            let foot = scene.layout.rooms.iter().fold(
                Rect {
                    lo: [1e9; 2],
                    hi: [-1e9; 2],
                },
                |a, r| Rect {
                    lo: [a.lo[0].min(r.lo[0]), a.lo[1].min(r.lo[1])],
                    hi: [a.hi[0].max(r.hi[0]), a.hi[1].max(r.hi[1])],
                },
            );
            assert!(
                traj.points.iter().all(|p| foot.contains(*p, 0.2)),
                "path leaves the footprint"
            );
            let z = traj.pose_at(3.0).translation.vector.z;
            assert!((1.1..=1.8).contains(&z));
        }
    }
}
