//! Replays the committed fuzz corpus (`fuzz/corpus/<target>`) and the inputs that once
//! crashed a reader (`fuzz/regressions/<target>`) through the targets: every one returns.

use std::path::{Path, PathBuf};

fn inputs(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn every_corpus_and_regression_input_returns() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    for target in d3former_fuzz::TARGETS {
        let corpus = inputs(&root.join("corpus").join(target));
        assert!(
            corpus.iter().any(|p| p
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("seed-"))),
            "no seed input for {target}"
        );
        for input in corpus
            .iter()
            .chain(&inputs(&root.join("regressions").join(target)))
        {
            let data = match std::fs::read(input) {
                Ok(data) => data,
                // A fuzzer running beside the test replaces corpus files as it goes.
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
                Err(e) => panic!("{}: {e}", input.display()),
            };
            let done = std::panic::catch_unwind(|| d3former_fuzz::run(target, &data));
            assert!(
                matches!(done, Ok(true)),
                "{target}: {} panicked",
                input.display()
            );
        }
    }
}

#[test]
fn an_unknown_target_is_refused() {
    assert!(!d3former_fuzz::run("no-such-target", b""));
}

/// The inputs that crashed a target, each with the typed error it gives now (the replay
/// above only shows that they return; release builds would not even have panicked on the
/// LAS overflows, which wrap there).
#[test]
fn the_fixed_crashes_give_typed_errors() {
    use d3former_common::io::{parse_cloud, CloudReadOptions, ScanError};
    use d3former_pipeline::mcap_io::index_mcap;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions");
    let cloud = |file: &str, name: &str| {
        let data = std::fs::read(root.join(file)).unwrap();
        let err = parse_cloud(Path::new(name), &data, CloudReadOptions::default()).unwrap_err();
        assert!(err.to_string().contains(name), "{err}");
        err
    };
    // (input, the name it is read under, the error kind, a phrase of its message).
    use ScanError as E;
    let kind = |e: &ScanError| match e {
        E::AbsurdCount { .. } => "count",
        E::BadHeader { .. } => "header",
        E::BadData { .. } => "data",
        _ => "other",
    };
    let cases = [
        // The crate multiplied a lying count by the record length unchecked.
        (
            "lying-point-count-overflows-the-crate",
            "x.las",
            "count",
            "",
        ),
        (
            "header-size-2-hides-a-lying-1.4-count",
            "x.las",
            "header",
            "",
        ),
        // A lying chunk count made the laz crate allocate 45 GB.
        ("laz-chunk-table-count-45-gb", "x.laz", "count", "byte 621"),
        // LAS 1.4 layered LAZ: chunk layer tables claiming 2.1 / 2.7 GB in 682 / 630 bytes,
        // and one found by a Point14 item stated as 126 bytes (the decompressor reads 30).
        ("laz-layer-sizes-2-gb", "x.laz", "data", "layers claim"),
        // Extra-bytes layers read past the chunk table, up to the end of the file (2.5 GB).
        (
            "laz-extra-bytes-layer-past-the-chunk-table-2.5-gb",
            "x.laz",
            "data",
            "layers claim",
        ),
        ("laz-layer-sizes-2.7-gb", "x.laz", "data", "layers claim"),
        // A point-wise stream (compressor 1) has no chunk-table offset: its layer sizes
        // were looked for 8 bytes too far on and a 630-byte file took 1.8 GB.
        (
            "laz-point-wise-layers-1.8-gb",
            "x.laz",
            "data",
            "byte 503: LAZ chunk 0: its layers claim",
        ),
        (
            "laz-point14-stated-126-bytes-2-gb",
            "x.laz",
            "data",
            "layers claim",
        ),
        // An extended VLR of 169 TB: allocation failure.
        (
            "evlr-length-beyond-the-file-fails-allocation",
            "x.las",
            "header",
            "extended VLR",
        ),
        // 65,535 stated records of 65,310 bytes: batches are bounded in bytes (4.1 GB).
        (
            "laz-65535-records-of-65310-bytes-4-gb",
            "x.laz",
            "data",
            "point 0",
        ),
        // The laz crate panicked on a laszip VLR without items.
        (
            "laz-vlr-with-no-items-panics-the-crate",
            "x.laz",
            "header",
            "laszip VLR",
        ),
        // Damaged compressed bytes: the arithmetic decoder panicked (index out of bounds).
        (
            "laz-damaged-stream-panics-the-decoder",
            "x.laz",
            "data",
            "decoder failed",
        ),
        // ... and on a damaged chunk table, while the reader opened: a debug assertion, so
        // only builds with debug assertions (the fuzzer's) panic; release reads on and
        // fails at point 0. Either way a typed error.
        ("laz-chunk-table-panics-the-decoder", "x.laz", "data", ""),
    ];
    for (file, name, want, phrase) in cases {
        let err = cloud(&format!("las/{file}"), name);
        assert!(
            kind(&err) == want && err.to_string().contains(phrase),
            "{file}: {err}"
        );
    }

    let mcap = |file: &str| index_mcap(&root.join(file), &[]).map(|m| m.len());
    let err = mcap("mcap/chunk-states-2-61-uncompressed-bytes").unwrap_err();
    assert!(err.to_string().contains("byte 42: chunk"), "{err}");
    let err = mcap("mcap/inner-record-states-2-59-bytes").unwrap_err();
    assert!(err.to_string().contains("chunk"), "{err}");
    // A damaged attachment is skipped by its length, not parsed: no panic, whatever the
    // rest of the file gives.
    let _ = mcap("mcap/attachment-body-shorter-than-its-crc");

    let cfg =
        std::fs::read_to_string(root.join("configs/invalid-model-config-error-names-no-file"));
    let err = d3former_model::ModelConfig::from_toml(&cfg.unwrap(), "cfg.toml").unwrap_err();
    assert!(err.to_string().starts_with("cfg.toml: "), "{err}");
}
