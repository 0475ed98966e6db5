//! `d3former weights`.

#[derive(clap::Args, Debug)]
pub struct WeightsArgs {}

pub fn run(_args: WeightsArgs) -> anyhow::Result<()> {
    anyhow::bail!("`d3former weights` is not implemented yet")
}
