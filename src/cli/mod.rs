//! The command line: `avrecon [serve]` runs the service, `avrecon worker` runs jobs of a shared
//! database without HTTP, `avrecon reconstruct` runs a pipeline offline on local files,
//! `avrecon synth` renders synthetic captures, `avrecon check` checks a database.

pub mod check;
pub mod reconstruct;
pub mod synth;

use crate::config::{ServeArgs, WorkerArgs};

#[derive(Debug, clap::Parser)]
#[command(
    name = "avrecon",
    version,
    about = "3D reconstruction service for 360° stereo, microphone-array and sonar captures"
)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no command, `avrecon` serves with these flags.
    #[command(flatten)]
    pub serve: ServeArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Run the HTTP service (the default).
    Serve(ServeArgs),
    /// Run jobs of a shared (PostgreSQL) database: worker threads, no HTTP. Any number of these
    /// beside `avrecon serve --workers 0` API nodes, on any machines.
    Worker(WorkerArgs),
    /// Run a reconstruction offline: the same validation and pipeline as the service.
    Reconstruct(reconstruct::ReconstructArgs),
    /// Render a synthetic capture with known truth (SPEC §5).
    Synth(synth::SynthArgs),
    /// Check a database: its integrity, every input's and artifact's SHA-256, jobs by status.
    Check(check::CheckArgs),
}
