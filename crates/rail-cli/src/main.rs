//! `rail`: make learned robot policies safe to execute. See the README.
//!
//! clap -> one library call -> print: the options are in `rail_cli::cli`, the commands in
//! `rail_cli::commands`. Bad input exits 2 with one message naming the file or option.

use clap::{CommandFactory, FromArgMatches};
use rail_cli::cli::Cli;
use std::process::ExitCode;

fn main() -> ExitCode {
    rail_cli::output::quiet_on_closed_pipe();
    let matches = Cli::command().get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let given = rail_cli::train::Given::from_matches(&matches);
    match rail_cli::commands::run(cli.cmd, &given) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
