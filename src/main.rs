//! The `avrecon` binary: parse the command line and hand over to the library.

use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;

use avrecon::cli::{Cli, Command, reconstruct};
use avrecon::config::{Config, Limits, WorkerConfig};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,tower_http=warn,sqlx=warn"));
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colour)
        .with_writer(std::io::stderr)
        .init();
    let outcome = match cli.command {
        None => serve(cli.serve),
        Some(Command::Serve(args)) => serve(args),
        Some(Command::Worker(args)) => work(args),
        Some(Command::Reconstruct(args)) => {
            reconstruct::run(&args, &avrecon::kinds::shipped(), &Limits::default())
                .map(|written| {
                    println!("wrote {} files to {}", written.len(), args.out.display());
                })
                .map_err(anyhow::Error::from)
        }
        Some(Command::Synth(args)) => avrecon::cli::synth::run(&args)
            .map(|written| println!("wrote {}", written.join(", ")))
            .map_err(anyhow::Error::msg),
        Some(Command::Check(args)) => check(&args),
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("avrecon: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn check(args: &avrecon::cli::check::CheckArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let report = runtime.block_on(avrecon::cli::check::check(args))?;
    println!("{report}");
    anyhow::ensure!(report.is_sound(), "the data folder is not sound");
    Ok(())
}

fn serve(args: avrecon::config::ServeArgs) -> anyhow::Result<()> {
    let config = Config::try_from(args)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(async {
        let app = avrecon::app::build(config.clone(), avrecon::kinds::shipped()).await?;
        tracing::info!(addr = %app.local_addr(), data_dir = %config.data_dir.display(), database = %config.database, workers = config.workers, "avrecon listening");
        app.run_until_stopped(avrecon::app::shutdown_signal()).await
    })
}

fn work(args: avrecon::config::WorkerArgs) -> anyhow::Result<()> {
    let config = WorkerConfig::try_from(args)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    runtime.block_on(avrecon::app::run_worker(
        config,
        avrecon::kinds::shipped(),
        avrecon::app::shutdown_signal(),
    ))
}
