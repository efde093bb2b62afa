//! The `layup` binary: parses arguments, runs a subcommand, maps errors to exit codes
//! (0 success, 2 bad input, 1 anything else).

fn main() {
    std::process::exit(layup::cli::run());
}
