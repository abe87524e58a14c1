//! The `bidirnet` command line: synthetic data, training, evaluation and the thesis'
//! experiments. Errors are printed on one line and exit with status 1.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        // A run stopped on request (`--stop-after-checkpoints`): its message, and status 3.
        if let Some(bidirnet::Error::Interrupted(message)) = e.downcast_ref::<bidirnet::Error>() {
            eprintln!("{message}");
            std::process::exit(cli::STOPPED_STATUS);
        }
        let line = bidirnet::experiments::one_line(&e);
        eprintln!("error: {line}");
        std::process::exit(1);
    }
}
