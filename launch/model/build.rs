//! Embeds the shipped models: every `models/<preset>/model.safetensors` of the repository
//! (trained by `d3former train`) goes into `$OUT_DIR/embedded_models.rs` as
//! `(preset, include_bytes!(..), sha256)`, read by `config::Preset::embedded_weights`. The
//! folder name is the preset's name; no list of names lives here.

use std::fmt::Write as _;
use std::path::Path;

fn main() {
    let models = Path::new("../../models");
    println!("cargo:rerun-if-changed={}", models.display());
    let mut dirs: Vec<_> = std::fs::read_dir(models)
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    dirs.sort();
    let mut table = String::from("pub static MODELS: &[(&str, &[u8], &str)] = &[\n");
    for dir in dirs {
        let file = dir.join("model.safetensors");
        println!("cargo:rerun-if-changed={}", dir.display());
        if !file.is_file() {
            continue;
        }
        println!("cargo:rerun-if-changed={}", file.display());
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_else(|| panic!("{}: a model folder needs a UTF-8 name", dir.display()));
        // The weights' sha256 as the MODEL_CARD records it (`- Weights sha256: `HEX``); the
        // binary checks the embedded bytes against it, so a model file swapped or altered
        // without its card is refused at load, not used silently.
        let card = dir.join("MODEL_CARD.md");
        println!("cargo:rerun-if-changed={}", card.display());
        let text = std::fs::read_to_string(&card).unwrap_or_default();
        let hex = text
            .lines()
            .filter(|l| l.contains("Weights sha256"))
            .flat_map(|l| l.split(|c: char| !c.is_ascii_hexdigit()))
            .find(|t| t.len() == 64)
            .unwrap_or_else(|| {
                panic!(
                    "{} records no `Weights sha256` for {}",
                    card.display(),
                    file.display()
                )
            });
        let abs =
            std::fs::canonicalize(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        writeln!(
            table,
            "    ({name:?}, include_bytes!({:?}), {hex:?}),",
            abs.display().to_string()
        )
        .unwrap();
    }
    table.push_str("];\n");
    let out = Path::new(&std::env::var("OUT_DIR").unwrap()).join("embedded_models.rs");
    std::fs::write(&out, table).unwrap_or_else(|e| panic!("{}: {e}", out.display()));
}
