//! Quick statistics of a small indoor dataset against the real 3DMatch pair:
//! `cargo run --release -p d3former-synth --example indoor_stats -- SCENES FRAGMENTS`.

use d3former_synth::{generate_indoor, IndoorConfig};
use std::time::Instant;

fn pct(v: &mut [f32], q: f32) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f32 * q) as usize]
}

fn describe(name: &str, pts: &[[f32; 3]]) {
    let mut s = format!("{name}: {} points;", pts.len());
    for a in 0..3 {
        let mut v: Vec<f32> = pts.iter().map(|p| p[a]).collect();
        s += &format!(
            " axis{a} p5 {:.2} p50 {:.2} p95 {:.2};",
            pct(&mut v, 0.05),
            pct(&mut v, 0.5),
            pct(&mut v, 0.95)
        );
    }
    // Mean nearest-neighbour spacing proxy: points per occupied 10 cm cell.
    let mut cells = std::collections::HashMap::new();
    for p in pts {
        *cells
            .entry([
                (p[0] / 0.1).floor() as i32,
                (p[1] / 0.1).floor() as i32,
                (p[2] / 0.1).floor() as i32,
            ])
            .or_insert(0u32) += 1;
    }
    s += &format!(
        " pts/occupied 10cm cell {:.1}",
        pts.len() as f32 / cells.len() as f32
    );
    println!("{s}");
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let cfg = IndoorConfig {
        scenes: *args.first().unwrap_or(&2),
        fragments_per_scene: *args.get(1).unwrap_or(&8),
        ..Default::default()
    };
    let dir = std::env::temp_dir().join("d3former-synth-stats");
    let _ = std::fs::remove_dir_all(&dir);
    let t0 = Instant::now();
    let sum = generate_indoor(&dir, &cfg, &|_| {}).expect("generate");
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{} fragments in {dt:.1} s: {:.2} fragments/s; 3dmatch pairs {}, 3dlomatch pairs {}",
        sum.fragments,
        sum.fragments as f64 / dt,
        sum.pairs_3dmatch,
        sum.pairs_3dlomatch
    );
    let mut p: Vec<f32> = sum.points_per_fragment.iter().map(|&x| x as f32).collect();
    println!(
        "points per fragment: min {} p50 {} max {}",
        pct(&mut p, 0.0),
        pct(&mut p, 0.5),
        pct(&mut p, 1.0)
    );
    let mut hist = [0usize; 10];
    for o in &sum.overlaps {
        hist[((o * 10.0) as usize).min(9)] += 1;
    }
    println!("overlap histogram (0.1 bins): {hist:?}");
    let real = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/real/3dmatch-redkitchen-0-6/"
    );
    for f in ["target_cloud_bin_0.npy", "source_cloud_bin_6.npy"] {
        if let Ok(c) =
            d3former_common::io::read_npy_cloud(std::path::Path::new(&format!("{real}{f}")))
        {
            describe(&format!("real {f}"), &c.points);
        }
    }
    for i in 0..cfg.fragments_per_scene.min(3) {
        let path = dir.join(format!("fragments/synth-indoor-0000/cloud_bin_{i}.ply"));
        let c = d3former_common::io::read_ply(&path).expect("read");
        describe(&format!("synth {i}"), &c.points);
    }
}
