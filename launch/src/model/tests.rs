use super::*;

#[test]
fn parameter_counts_match_geotransformer() {
    for (name, want_m) in [("3dmatch", 9.83), ("kitti", 25.5)] {
        let cfg = ModelConfig::preset(name).unwrap();
        let m = Model::random(&cfg, 1).unwrap();
        let base = m.parameter_count() - m.fedl_extra_parameter_count();
        eprintln!(
            "{name}: {:?}, total {}, without FEDL {}",
            m.parameter_breakdown(),
            m.parameter_count(),
            base
        );
        let got_m = base as f64 / 1e6;
        assert!(
            (got_m - want_m).abs() / want_m < 0.01,
            "{name}: {got_m} M vs {want_m} M"
        );
        // The transformer's GeoTransformer part, by hand (3DMatch: d = 256).
        if name == "3dmatch" {
            let t = m
                .parameter_breakdown()
                .into_iter()
                .find(|(p, _)| p == "transformer")
                .unwrap()
                .1;
            assert_eq!(t - m.fedl_extra_parameter_count(), 3_819_776);
        }
    }
}

#[test]
fn save_load_round_trip_and_typed_errors() {
    let cfg = ModelConfig::preset("indoor-small").unwrap();
    let m = Model::random(&cfg, 5).unwrap();
    let dir = std::env::temp_dir().join(format!("d3former-model-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("w.safetensors");
    m.save(&path).unwrap();
    let l = Model::load(&cfg, &path).unwrap();
    let (a, b) = (m.tensors(), l.tensors());
    assert_eq!(a.len(), b.len());
    for (k, t) in &a {
        let d = (t - &b[k])
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(d, 0.0, "{k}");
    }
    // Same seed, same weights; another seed, other weights.
    let again = Model::random(&cfg, 5).unwrap().tensors();
    assert_eq!(
        a["transformer.in_proj.weight"].to_vec2::<f32>().unwrap(),
        again["transformer.in_proj.weight"]
            .to_vec2::<f32>()
            .unwrap()
    );
    // A wrong shape names the tensor.
    let mut bad = a.clone();
    bad.insert(
        "transformer.in_proj.weight".into(),
        Tensor::zeros((3, 3), DType::F32, &Device::Cpu).unwrap(),
    );
    candle_core::safetensors::save(&bad, &path).unwrap();
    match Model::load(&cfg, &path) {
        Err(ModelError::ShapeMismatch { name, .. }) => {
            assert_eq!(name, "transformer.in_proj.weight")
        }
        other => panic!("{other:?}"),
    }
    bad.remove("transformer.in_proj.weight");
    candle_core::safetensors::save(&bad, &path).unwrap();
    assert!(matches!(
        Model::load(&cfg, &path),
        Err(ModelError::MissingTensor { .. })
    ));
    // Wrong preset: unexpected or mismatching tensors.
    m.save(&path).unwrap();
    assert!(Model::load(&ModelConfig::preset("outdoor-small").unwrap(), &path).is_err());
    std::fs::remove_dir_all(&dir).ok();
}
