//! `d3former register`.

#[derive(clap::Args, Debug)]
pub struct RegisterArgs {}

pub fn run(_args: RegisterArgs) -> anyhow::Result<()> {
    anyhow::bail!("`d3former register` is not implemented yet")
}
