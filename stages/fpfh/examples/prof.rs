use d3former_fpfh::*;
fn main() {
    let dir = "/work/shared/data/real/3dmatch-redkitchen-0-6";
    let src = d3former_common::io::read_cloud(format!("{dir}/source_cloud_bin_6.npy")).unwrap();
    let tgt = d3former_common::io::read_cloud(format!("{dir}/target_cloud_bin_0.npy")).unwrap();
    let v: f32 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.05);
    let f = Fpfh::new(FpfhConfig::indoor(v)).unwrap();
    let (mut bd, mut bm) = (f64::MAX, f64::MAX);
    for _ in 0..15 {
        let t = std::time::Instant::now();
        let b = f.describe(&tgt).unwrap();
        bd = bd.min(t.elapsed().as_secs_f64());
        let a = f.describe(&src).unwrap();
        let t = std::time::Instant::now();
        let c = f.match_descriptors(&a, &b);
        bm = bm.min(t.elapsed().as_secs_f64());
        std::hint::black_box(c);
    }
    println!(
        "v {v}: describe target min {:.2} ms, match min {:.2} ms",
        bd * 1e3,
        bm * 1e3
    );
}
