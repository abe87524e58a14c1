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
        // One line: messages with line breaks of their own (a TOML parse error) are folded.
        let fold = |m: String| {
            m.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join(" ")
        };
        // A cause that its parent already prints (an `Io` error shows its source) once only.
        let mut line = String::new();
        for cause in e.chain().map(|c| fold(c.to_string())) {
            if line.is_empty() {
                line = cause;
            } else if !line.ends_with(&cause) {
                line = format!("{line}: {cause}");
            }
        }
        eprintln!("error: {line}");
        std::process::exit(1);
    }
}
