//! The `d3former` command: its arguments ([`cli`]), the closed value sets
//! ([`choices`]) and one module per subcommand ([`cmd`]). The work itself lives in the
//! crates beside this one: `d3former-model` (model and in-process registration),
//! `d3former-pipeline` (the multi-process pipeline), `d3former-train` (training).

pub mod choices;
pub mod cli;
pub mod cmd;
