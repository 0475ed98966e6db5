//! Embeds the shipped models (`models/<preset>/model.safetensors`, trained by
//! `d3former train`) when they are present: sets `cfg(embed_indoor_small)` /
//! `cfg(embed_outdoor_small)` for `include_bytes!` in `src/model.rs`.

use std::path::Path;

fn main() {
    println!("cargo:rerun-if-changed=../models");
    for preset in ["indoor-small", "outdoor-small"] {
        let dir = format!("../models/{preset}");
        let file = format!("{dir}/model.safetensors");
        let flag = format!("embed_{}", preset.replace('-', "_"));
        println!("cargo::rustc-check-cfg=cfg({flag})");
        if Path::new(&dir).is_dir() {
            println!("cargo:rerun-if-changed={dir}");
            println!("cargo:rerun-if-changed={file}");
        }
        if Path::new(&file).is_file() {
            println!("cargo:rustc-cfg={flag}");
            // The weights' sha256 as the MODEL_CARD records it (`- Weights sha256: `HEX``);
            // the binary checks the embedded bytes against it, so a model file swapped or
            // altered without its card is refused at load, not used silently.
            let card = format!("{dir}/MODEL_CARD.md");
            println!("cargo:rerun-if-changed={card}");
            let text = std::fs::read_to_string(&card).unwrap_or_default();
            let hex = text
                .lines()
                .filter(|l| l.contains("Weights sha256"))
                .flat_map(|l| l.split(|c: char| !c.is_ascii_hexdigit()))
                .find(|t| t.len() == 64)
                .unwrap_or_else(|| panic!("{card} records no `Weights sha256` for {file}"));
            let var = format!(
                "D3FORMER_SHA256_{}",
                preset.replace('-', "_").to_uppercase()
            );
            println!("cargo:rustc-env={var}={hex}");
        }
    }
}
