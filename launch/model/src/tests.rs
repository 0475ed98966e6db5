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
    let values = |t: &Tensor| t.flatten_all().and_then(|f| f.to_vec1::<f32>()).unwrap();
    for (k, t) in &a {
        assert_eq!(values(t), values(&b[k]), "{k}");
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

#[test]
fn truncated_or_altered_weights_are_refused_with_a_typed_error() {
    let cfg = ModelConfig::preset("indoor-small").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w.safetensors");
    Model::random(&cfg, 6).unwrap().save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // Truncated, no sidecar: the safetensors reader's error, naming the file.
    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    match Model::load(&cfg, &path) {
        Err(ModelError::WeightsFile { path: p, .. }) => assert_eq!(p, path),
        other => panic!("{other:?}"),
    }
    // With the sidecar `d3former train` writes: the intact file loads ...
    std::fs::write(&path, &bytes).unwrap();
    weights::write_checksum(&path).unwrap();
    Model::load(&cfg, &path).unwrap();
    // ... one flipped bit in a tensor (the file still parses) and a truncation do not.
    let mut altered = bytes.clone();
    let at = altered.len() - 17;
    altered[at] ^= 0x10;
    for (what, b) in [
        ("altered", altered),
        ("truncated", bytes[..bytes.len() - 4].to_vec()),
    ] {
        std::fs::write(&path, &b).unwrap();
        match Model::load(&cfg, &path) {
            Err(ModelError::Checksum {
                path: p, record, ..
            }) => {
                assert_eq!(p, path, "{what}");
                assert!(record.ends_with("w.safetensors.sha256"), "{what}: {record}");
            }
            other => panic!("{what}: {other:?}"),
        }
    }
}

#[test]
fn the_embedded_models_match_the_sha256_of_their_model_cards() {
    for preset in ["indoor-small", "indoor-small-cyl", "outdoor-small"] {
        let card = std::fs::read_to_string(format!(
            "{}/../../models/{preset}/MODEL_CARD.md",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let file = format!(
            "{}/../../models/{preset}/model.safetensors",
            env!("CARGO_MANIFEST_DIR")
        );
        let hex = weights::sha256_hex(&std::fs::read(&file).unwrap());
        assert!(card.contains(&hex), "{preset}: MODEL_CARD lacks {hex}");
        // And the binary's check passes on the embedded bytes (a mismatch is an error).
        embedded(preset).unwrap();
    }
    let err = weights::verify_checksum(Path::new("x"), b"abc", &"0".repeat(64), "card")
        .unwrap_err()
        .to_string();
    assert!(err.contains("ba7816bf") && err.contains("card"), "{err}");
}
