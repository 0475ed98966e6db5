//! `d3former node`: runs, on one host, the stages a launcher elsewhere placed there.

use crate::pipeline::link::Endpoints;
use crate::pipeline::remote::run_node;

#[derive(clap::Args, Debug)]
pub struct NodeArgs {
    /// This host's name, as the pipeline TOML's `host = "NAME"` gives it.
    #[arg(long)]
    pub name: String,
    /// A Zenoh endpoint to accept sessions on (`tcp/ADDR:PORT`; repeat for several).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A Zenoh endpoint to connect to, e.g. the launcher's `[link] listen` (retried until it
    /// answers; repeat for several). With no endpoint at all, peers are found by multicast
    /// scouting.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
}

pub fn run(args: NodeArgs) -> anyhow::Result<()> {
    run_node(
        &args.name,
        &Endpoints {
            listen: args.listen,
            connect: args.connect,
        },
    )
}
