//! The `dfc` command-line tool. See `dfc --help`.

mod cli;
mod commands;
mod output;
mod picture;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = match cli::Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match commands::run(&cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("dfc: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
