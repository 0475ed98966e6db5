//! `d3former stage`.

#[derive(clap::Args, Debug)]
pub struct StageArgs {}

pub fn run(_args: StageArgs) -> anyhow::Result<()> {
    anyhow::bail!("`d3former stage` is not implemented yet")
}
