//! The `bidirnet` command line: synthetic data, training, evaluation and the thesis'
//! experiments. Errors are printed on one line and exit with status 1.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::run(args) {
        // One line: messages with line breaks of their own (a TOML parse error) are folded.
        let fold = |m: String| {
            m.lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join(" ")
        };
        let chain: Vec<String> = e.chain().map(|c| fold(c.to_string())).collect();
        eprintln!("error: {}", chain.join(": "));
        std::process::exit(1);
    }
}
