//! What the CLI test files share.

use std::process::{Command, Output};

/// Runs the `ctcr` binary built for these tests with `args`, to completion.
pub fn ctcr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ctcr"))
        .args(args)
        .output()
        .expect("run ctcr")
}
