//! The `inflink` command: argument parsing and one call per subcommand.

mod cli;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Vision-based proprioception for inflatable robot links.
///
/// A stereo infrared camera at the base of the link sees twelve dark rings and two cap
/// markers; inflink turns its frames into the link's bending curve, tip and contact.
/// Units are metres, radians and nanoseconds throughout.
#[derive(Debug, Parser)]
#[command(
    name = "inflink",
    version,
    propagate_version = true,
    max_term_width = 100
)]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    Sim(cli::sim::SimArgs),
    Info(cli::info::InfoArgs),
    Convert(cli::convert::ConvertArgs),
    Features(cli::features::FeaturesArgs),
    Train(cli::train::TrainArgs),
    Eval(cli::eval::EvalArgs),
    Replay(cli::replay::ReplayArgs),
    Serve(cli::serve::ServeArgs),
    Query(cli::query::QueryArgs),
    Record(cli::record::RecordArgs),
    Bench(cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    let args = Args::parse();
    // The daemon logs at its configuration's `log.level`, known once it has read the file.
    if !matches!(args.command, Command::Serve(_)) {
        cli::init_logging("warn");
    }
    let result = match args.command {
        Command::Sim(a) => cli::sim::run(a),
        Command::Info(a) => cli::info::run(a),
        Command::Convert(a) => cli::convert::run(a),
        Command::Features(a) => cli::features::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Eval(a) => cli::eval::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Serve(a) => cli::serve::run(a),
        Command::Query(a) => cli::query::run(a),
        Command::Record(a) => cli::record::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A closed pipe (`inflink info x | head`) is a normal end, not an error.
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("inflink: {e:#}");
            ExitCode::FAILURE
        }
    }
}
