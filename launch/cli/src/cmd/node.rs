//! `d3former node`: runs, on one host, the stages a launcher elsewhere placed there.

use d3former_pipeline::{run_node, Endpoints};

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
    /// Also run a stage's `command` from the pipeline TOML (any program the launcher names);
    /// without it such a request is refused. A node starts what whoever reaches its endpoint
    /// asks for: keep it on a private network.
    #[arg(long)]
    pub allow_commands: bool,
}

pub fn run(args: NodeArgs) -> anyhow::Result<()> {
    run_node(
        &args.name,
        &Endpoints {
            listen: args.listen,
            connect: args.connect,
        },
        args.allow_commands,
    )
}
