//! The `layup` command line: subcommand definitions and dispatch.

pub fn run() -> i32 {
    0
}
