//! `make-seeds CORPUS SHARED_DATA`: writes the seed inputs of every target (see
//! `d3former_fuzz::seeds`).

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [corpus, shared] = &args[..] else {
        anyhow::bail!("usage: make-seeds CORPUS SHARED_DATA");
    };
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures");
    let n = d3former_fuzz::seeds::write_seeds(corpus.as_ref(), shared.as_ref(), &fixtures)?;
    println!("{n} seeds written under {corpus}");
    Ok(())
}
