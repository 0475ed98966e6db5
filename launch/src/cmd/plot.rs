//! PNG line plots (plotters, bitmap backend). Text needs a TrueType font: the first of
//! `$D3FORMER_FONT` and a few usual system paths that exists is registered as `sans-serif`.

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

/// Registers the font once per process; the error names the paths tried.
fn ensure_font() -> anyhow::Result<()> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let candidates: Vec<PathBuf> =
            std::env::var_os("D3FORMER_FONT").map(PathBuf::from).into_iter().chain(FONT_CANDIDATES.iter().map(PathBuf::from)).collect();
        let path = candidates.iter().find(|p| p.is_file()).ok_or_else(|| {
            format!("no TrueType font for the plot's text: set D3FORMER_FONT (tried {})", FONT_CANDIDATES.join(", "))
        })?;
        let bytes = std::fs::read(path).map_err(|e| format!("reading the font {}: {e}", path.display()))?;
        // plotters keeps the font for the process: leak the bytes once.
        register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
            .map_err(|_| format!("{}: not a usable TrueType font", path.display()))
    })
    .clone()
    .map_err(anyhow::Error::msg)
}

/// Keypoint repeatability (y, 0..1) against the keypoint count (x, log2 axis), one line
/// per `(label, values)` series; `counts` and each series have the same length.
pub fn repeatability_png(out: &Path, title: &str, counts: &[usize], series: &[(&str, Vec<f64>)]) -> anyhow::Result<()> {
    ensure_font()?;
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(out, (720, 480)).into_drawing_area();
        root.fill(&WHITE)?;
        let x_max = counts.len().saturating_sub(1).max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("Keypoint repeatability, {title}"), ("sans-serif", 20))
            .margin(16)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_max, 0.0..1.0)?;
        chart
            .configure_mesh()
            .x_desc("number of keypoints")
            .y_desc("repeatability")
            .x_labels(counts.len())
            .x_label_formatter(&|x| counts.get(x.round() as usize).map(|n| n.to_string()).unwrap_or_default())
            .draw()?;
        let colors = [RED, BLUE, GREEN, MAGENTA];
        for (i, (label, values)) in series.iter().enumerate() {
            let color = colors[i % colors.len()];
            let pts: Vec<(f64, f64)> = values.iter().enumerate().map(|(x, &y)| (x as f64, y)).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?
                .label(*label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, color.filled())))?;
        }
        chart.configure_series_labels().position(SeriesLabelPosition::UpperLeft).background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("{e}")).with_context(|| format!("writing the plot {}", out.display()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("kr.png");
        match super::repeatability_png(&out, "test", &[4, 8, 16], &[("a", vec![0.1, 0.5, 0.9]), ("b", vec![0.0, 0.1, 0.2])]) {
            Ok(()) => {
                let bytes = std::fs::read(&out).unwrap();
                assert_eq!(&bytes[1..4], b"PNG");
            }
            // A machine without any of the fonts: the error must say so.
            Err(e) => assert!(format!("{e:#}").contains("D3FORMER_FONT"), "{e:#}"),
        }
    }
}
