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
        }
    }
}
