//! The `latentact` command line.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = latentact::cli::Cli::parse();
    match latentact::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
