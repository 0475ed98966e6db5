//! PNG line plots (plotters, bitmap backend). Text needs a TrueType font: the first of
//! `$D3FORMER_FONT` and a few usual system paths that exists is registered as `sans-serif`
//! (`D3FORMER_FONT=none`: no text).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::Context;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

const FONT_CANDIDATES: [&str; 5] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
];

/// Registers the font once per process; `Err` names the paths tried.
fn ensure_font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        if std::env::var_os("D3FORMER_FONT").is_some_and(|v| v == "none") {
            return Err("D3FORMER_FONT=none".into());
        }
        let candidates: Vec<PathBuf> = std::env::var_os("D3FORMER_FONT")
            .map(PathBuf::from)
            .into_iter()
            .chain(FONT_CANDIDATES.iter().map(PathBuf::from))
            .collect();
        let path = candidates.iter().find(|p| p.is_file()).ok_or_else(|| {
            format!(
                "no TrueType font found (set D3FORMER_FONT; tried {})",
                FONT_CANDIDATES.join(", ")
            )
        })?;
        let bytes =
            std::fs::read(path).map_err(|e| format!("reading the font {}: {e}", path.display()))?;
        // plotters keeps the font for the process: leak the bytes once.
        register_font(
            "sans-serif",
            FontStyle::Normal,
            Box::leak(bytes.into_boxed_slice()),
        )
        .map_err(|_| format!("{}: not a usable TrueType font", path.display()))
    })
    .clone()
}

/// Keypoint repeatability (y, 0..1) against the keypoint count (x, log2 axis), one line
/// per `(label, values)` series (red, blue, green, magenta); `counts` and each series have
/// the same length. Without a font the plot is drawn without text and a warning says so.
pub fn repeatability_png(
    out: &Path,
    title: &str,
    counts: &[usize],
    series: &[(&str, Vec<f64>)],
) -> anyhow::Result<()> {
    let text = match ensure_font() {
        Ok(()) => true,
        Err(why) => {
            tracing::warn!("{}: drawn without text: {why}", out.display());
            false
        }
    };
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(out, (720, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let x_max = counts.len().saturating_sub(1).max(1) as f64;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(16);
        if text {
            builder
                .caption(
                    format!("Keypoint repeatability, {title}"),
                    ("sans-serif", 20),
                )
                .x_label_area_size(40)
                .y_label_area_size(50);
        }
        let mut chart = builder.build_cartesian_2d(0.0..x_max, 0.0..1.0)?;
        let label_of = |x: &f64| {
            counts
                .get(x.round() as usize)
                .map(|n| n.to_string())
                .unwrap_or_default()
        };
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("number of keypoints")
                .y_desc("repeatability")
                .x_labels(counts.len())
                .x_label_formatter(&label_of);
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        let colors = [RED, BLUE, GREEN, MAGENTA];
        for (i, (label, values)) in series.iter().enumerate() {
            let color = colors[i % colors.len()];
            let pts: Vec<(f64, f64)> = values
                .iter()
                .enumerate()
                .map(|(x, &y)| (x as f64, y))
                .collect();
            let line = chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?;
            if text {
                line.label(*label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, color.filled())))?;
        }
        if text {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("writing the plot {}", out.display()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("kr.png");
        super::repeatability_png(
            &out,
            "test",
            &[4, 8, 16],
            &[("a", vec![0.1, 0.5, 0.9]), ("b", vec![0.0, 0.1, 0.2])],
        )
        .unwrap();
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
    }
}
