//! Top-view PNG pictures of a scan pair: one panel per cloud, both in the same
//! world frame and scale, points coloured by height (viridis, 2nd-98th
//! percentile), drawn with plotters' bitmap backend.

use crate::error::{Result, SynthError};
use d3former_common::cloud::transform_point;
use d3former_common::{PointCloud, Transform};
use plotters::prelude::*;
use std::path::Path;

/// Panel size in pixels.
const PANEL_PX: u32 = 600;

/// Writes `path`: panels of `clouds`, each mapped to the world by its
/// transform; world z is up (the height that sets the colour).
///
/// # Shapes
/// Any number of clouds of any size; the picture is `PANEL_PX * n` x `PANEL_PX`.
pub fn top_view_png(path: &Path, clouds: &[(&PointCloud, Transform)]) -> Result<()> {
    let world: Vec<Vec<[f32; 3]>> = clouds
        .iter()
        .map(|(c, t)| c.points.iter().map(|p| transform_point(t, p)).collect())
        .collect();
    let all: Vec<&[f32; 3]> = world.iter().flatten().collect();
    if all.is_empty() {
        return Err(SynthError::Config(
            "nothing to draw: the clouds are empty".into(),
        ));
    }
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in &all {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mut zs: Vec<f32> = all.iter().map(|p| p[2]).collect();
    zs.sort_by(|a, b| a.total_cmp(b));
    let (z0, z1) = (
        zs[zs.len() / 50],
        zs[zs.len() * 49 / 50].max(zs[zs.len() / 50] + 1e-3),
    );
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-3) * 1.05;
    let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
    let n = clouds.len() as u32;
    let root = BitMapBackend::new(path, (PANEL_PX * n, PANEL_PX)).into_drawing_area();
    let err = |e: String| SynthError::Config(format!("{}: {e}", path.display()));
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((1, n as usize));
    for (panel, pts) in panels.iter().zip(&world) {
        // Draw low points first so that tops (table tops, roofs) stay visible.
        let mut order: Vec<&[f32; 3]> = pts.iter().collect();
        order.sort_by(|a, b| a[2].total_cmp(&b[2]));
        for p in order {
            let px = ((p[0] - centre[0]) / span + 0.5) * PANEL_PX as f32;
            let py = (0.5 - (p[1] - centre[1]) / span) * PANEL_PX as f32;
            let c = ViridisRGB::get_color_normalized(p[2], z0, z1);
            panel
                .draw_pixel((px as i32, py as i32), &c)
                .map_err(|e| err(e.to_string()))?;
        }
        let (w, h) = panel.dim_in_pixel();
        panel
            .draw(&Rectangle::new(
                [(0, 0), (w as i32 - 1, h as i32 - 1)],
                BLACK.stroke_width(1),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_of_two_panels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.png");
        let a = PointCloud::new(
            (0..100)
                .map(|i| [i as f32 * 0.01, 0.0, i as f32 * 0.02])
                .collect(),
        );
        let mut t = Transform::identity();
        t[(1, 3)] = 0.5;
        top_view_png(&path, &[(&a, Transform::identity()), (&a, t)]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(top_view_png(&path, &[(&PointCloud::default(), t)]).is_err());
    }
}
