//! `bgn`: the command-line front end of bgn-ensemble. See README.md and docs/.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
