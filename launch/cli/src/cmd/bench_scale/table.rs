//! The `bench scale` table: one row per size, per-stage times, and the fitted exponents.

use std::fmt::Write;

use super::{growth_exponent, ScaleSample};

/// # Shapes
/// `rows`: `[(size, sample)]` in the order run; every sample has the same stages.
pub fn format(method: &str, rows: &[(usize, ScaleSample)]) -> String {
    let mut s = String::new();
    let Some((_, first)) = rows.first() else {
        return s;
    };
    let stages: Vec<&str> = first.stages.iter().map(|(n, _)| n.as_str()).collect();
    let _ = writeln!(s, "\n{method}: time per stage (ms), peak RSS, pose error");
    let mut head = String::from("| points (source + target) | work size |");
    for st in &stages {
        let _ = write!(head, " {st} |");
    }
    head.push_str(" total | peak RSS | corr | RRE / RTE |");
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}", "---|".repeat(stages.len() + 6));
    for (_, r) in rows {
        let mut line = format!(
            "| {} + {} | {} + {} |",
            r.source_points, r.target_points, r.work_size.0, r.work_size.1
        );
        for st in &stages {
            let ms = r
                .stages
                .iter()
                .find(|(n, _)| n == st)
                .map_or(f64::NAN, |x| x.1);
            let _ = write!(line, " {ms:.0} |");
        }
        let err = match (r.rre_deg, r.rte_m) {
            (Some(a), Some(b)) => format!("{a:.2}° / {b:.3} m"),
            _ => "-".into(),
        };
        let _ = writeln!(
            line,
            " {:.0} | {:.0} MB | {} | {err} |",
            r.total_ms, r.peak_rss_mb, r.correspondences
        );
        s.push_str(&line);
    }
    let n: Vec<f64> = rows
        .iter()
        .map(|(_, r)| (r.source_points + r.target_points) as f64)
        .collect();
    let ratio_of = |v: &[f64]| match (v.first(), v.last()) {
        (Some(a), Some(b)) if *a > 0.0 => format!("{:.1}x", b / a),
        _ => "-".into(),
    };
    let mut exp = String::from("| exponent a (time ~ n^a) | |");
    let mut ratio = String::from("| last / first | |");
    let col =
        |f: &dyn Fn(&ScaleSample) -> f64| rows.iter().map(|(_, r)| f(r)).collect::<Vec<f64>>();
    let fmt_a = |v: &[f64]| growth_exponent(&n, v).map_or("-".into(), |a| format!("{a:.2}"));
    for st in &stages {
        let v = col(&|r: &ScaleSample| r.stages.iter().find(|(x, _)| x == st).map_or(0.0, |x| x.1));
        let _ = write!(exp, " {} |", fmt_a(&v));
        let _ = write!(ratio, " {} |", ratio_of(&v));
    }
    let (tot, rss) = (col(&|r| r.total_ms), col(&|r| r.peak_rss_mb));
    let _ = writeln!(exp, " {} | {} | | |", fmt_a(&tot), fmt_a(&rss));
    let _ = writeln!(ratio, " {} | {} | | |", ratio_of(&tot), ratio_of(&rss));
    s.push_str(&exp);
    s.push_str(&ratio);
    s
}
