//! Thin binary: parse the command line, run, map errors to exit codes
//! (0 ok, 2 bad usage or bad input, 1 other failures; a closed pipe is not an error).

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = canekf::cli::Cli::parse();
    match canekf::commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.is_broken_pipe() => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("canekf: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
