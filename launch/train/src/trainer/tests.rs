use super::*;
use crate::testdata::write_layout;

/// A tiny model: 3 stages at 0.1 m, 8 -> 64 widths, a 2-head 16-wide FEDL.
fn tiny_preset() -> ModelConfig {
    let mut c = ModelConfig::preset("indoor-small").unwrap();
    c.point_limit = Some(1500);
    c.backbone.init_dim = 8;
    c.backbone.output_dim = 16;
    c.backbone.group_norm = 4;
    c.backbone.pyramid.init_voxel_size = 0.1;
    c.backbone.pyramid.init_radius = 0.25;
    c.backbone.pyramid.init_sigma = 0.2;
    c.backbone.pyramid.neighbor_limits = vec![12, 12, 12];
    c.fedl.input_dim = c.backbone.superpoint_dim();
    c.fedl.hidden_dim = 16;
    c.fedl.output_dim = 16;
    c.fedl.num_heads = 2;
    c.fedl.blocks = d3former_fedl::FedlConfig::default_blocks()[..3].to_vec();
    c.rkdl.num_points_in_patch = 8;
    c.rkdl.num_sinkhorn_iterations = 5;
    c.validate().unwrap();
    c
}

fn tiny_cfg(phase: Phase, steps: u64) -> TrainConfig {
    let mut cfg = TrainConfig {
        phase,
        steps,
        log_every: 1,
        val_every: 0,
        val_pairs: 1,
        checkpoint_every_s: 1e9,
        snapshot_every: 2,
        ..TrainConfig::defaults(crate::Layout::ThreeDMatch).unwrap()
    };
    cfg.loss.matching_radius_m = 0.1;
    cfg.loss.fine_max_pairs = 4;
    cfg.data.point_limit = 4000;
    cfg.optim.lr = 1e-3;
    cfg
}

fn weights(dir: &Path) -> Vec<(String, Vec<f32>)> {
    weights_of(&dir.join("model.safetensors"))
}

fn weights_of(file: &Path) -> Vec<(String, Vec<f32>)> {
    let mut w: Vec<(String, Vec<f32>)> = candle_core::safetensors::load(file, &Device::Cpu)
        .unwrap()
        .into_iter()
        .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect();
    w.sort_by(|a, b| a.0.cmp(&b.0));
    w
}

#[test]
fn straight_run_equals_half_resume_half_and_full_phase_starts_from_baseline() {
    let data = tempfile::tempdir().unwrap();
    write_layout(data.path(), 2);
    let bar = indicatif::ProgressBar::hidden();
    let go = AtomicBool::new(false);
    let preset = tiny_preset();
    let n = 4;

    let a = tempfile::tempdir().unwrap();
    let mut t = Trainer::create(
        a.path(),
        data.path(),
        tiny_cfg(Phase::Baseline, n),
        &preset,
        None,
    )
    .unwrap();
    let w0: Vec<(String, Vec<f32>)> = {
        let mut v: Vec<_> = t
            .model
            .tensors()
            .into_iter()
            .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
            .collect();
        v.sort_by(|x, y| x.0.cmp(&y.0));
        v
    };
    t.run(&go, &bar).unwrap();
    let straight = weights(a.path());
    assert_ne!(straight, w0, "training changed nothing");

    let b = tempfile::tempdir().unwrap();
    let mut t = Trainer::create(
        b.path(),
        data.path(),
        tiny_cfg(Phase::Baseline, n),
        &preset,
        None,
    )
    .unwrap();
    t.cfg.steps = n / 2;
    t.run(&go, &bar).unwrap();
    drop(t);
    // Snapshots (every 2nd step): the half run's model is the straight run's of step 2, and
    // the straight run's last snapshot is its final model.
    let snap = |dir: &Path, step: u64| dir.join(format!("snapshots/step-{step:06}.safetensors"));
    assert_eq!(weights_of(&snap(a.path(), 2)), weights(b.path()));
    assert_eq!(weights_of(&snap(a.path(), n)), straight);
    assert!(!snap(a.path(), 1).exists() && !snap(a.path(), 3).exists());
    let mut t = Trainer::resume(b.path(), data.path()).unwrap();
    assert_eq!(t.state.step, n / 2);
    t.run(&go, &bar).unwrap();
    assert_eq!(weights(b.path()), straight, "resume is not bit for bit");

    // The log: one line per step plus the final validation, steps 1..=n.
    let log = std::fs::read_to_string(b.path().join("train_log.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let steps: Vec<u64> = lines
        .iter()
        .filter(|l| l.get("loss").is_some() || l.get("skipped").is_some())
        .map(|l| l["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, (1..=n).collect::<Vec<_>>());
    assert!(lines.iter().any(|l| l.get("val").is_some()));
    assert!(lines.iter().all(|l| l.get("skipped").is_none()), "{log}");
    assert!(
        lines
            .iter()
            .any(|l| l["coarse"].is_number() && l["fine"].is_number()),
        "{log}"
    );
    let cfg_text = std::fs::read_to_string(b.path().join("config.toml")).unwrap();
    assert!(
        !ModelConfig::from_toml(&cfg_text, "t")
            .unwrap()
            .fedl
            .fedl_attention
    );

    // Phase full from the baseline: FEDL's saliency layers are added, the rest copied.
    let c = tempfile::tempdir().unwrap();
    assert!(Trainer::create(
        c.path(),
        data.path(),
        tiny_cfg(Phase::Full, 1),
        &preset,
        None
    )
    .is_err());
    let mut t = Trainer::create(
        c.path(),
        data.path(),
        tiny_cfg(Phase::Full, 1),
        &preset,
        Some(&a.path().join("model.safetensors")),
    )
    .unwrap();
    let before = t.model.tensors();
    assert!(before.keys().any(|k| k.contains("saliency_layers")));
    let base =
        candle_core::safetensors::load(a.path().join("model.safetensors"), &Device::Cpu).unwrap();
    let k = "backbone.encoder1_1.KPConv.weights";
    assert_eq!(
        before[k].flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        base[k].flatten_all().unwrap().to_vec1::<f32>().unwrap()
    );
    t.run(&go, &bar).unwrap();
    assert_eq!(t.state.step, 1);
}

#[test]
fn a_stop_request_checkpoints_before_the_end() {
    let data = tempfile::tempdir().unwrap();
    write_layout(data.path(), 1);
    let run = tempfile::tempdir().unwrap();
    let mut t = Trainer::create(
        run.path(),
        data.path(),
        tiny_cfg(Phase::Baseline, 50),
        &tiny_preset(),
        None,
    )
    .unwrap();
    let stop = AtomicBool::new(true);
    t.run(&stop, &indicatif::ProgressBar::hidden()).unwrap();
    assert_eq!(load_checkpoint(run.path()).unwrap().state.step, 0);
    assert!(Trainer::create(
        run.path(),
        data.path(),
        tiny_cfg(Phase::Baseline, 50),
        &tiny_preset(),
        None
    )
    .is_err());
}

#[test]
fn variables_come_in_one_order_whatever_the_varmap_s_hash_order() {
    // Every VarMap hashes with its own random keys, so two builds of one model iterate
    // their variables in different orders; the sums over variables must not.
    let preset = tiny_preset();
    let names = |m: &Model| -> Vec<String> { named_vars(m).into_iter().map(|(n, _)| n).collect() };
    let first = names(&Model::random(&preset, 1).unwrap());
    let mut sorted = first.clone();
    sorted.sort();
    assert_eq!(first, sorted);
    for seed in 2..6 {
        assert_eq!(names(&Model::random(&preset, seed).unwrap()), first);
    }
    let modules: Vec<String> = group_by_module(&named_vars(&Model::random(&preset, 7).unwrap()))
        .into_iter()
        .map(|(m, _)| m)
        .collect();
    assert_eq!(modules, ["backbone", "optimal_transport", "transformer"]);
}
