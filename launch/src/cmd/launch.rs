//! `d3former launch`.

#[derive(clap::Args, Debug)]
pub struct LaunchArgs {}

pub fn run(_args: LaunchArgs) -> anyhow::Result<()> {
    anyhow::bail!("`d3former launch` is not implemented yet")
}
