//! Runs the `smagrip` binary as a user runs it.

use std::process::Command;

pub fn smagrip(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_smagrip"))
        .args(args)
        .env("SMAGRIP_LOG", "warn")
        .output()
        .expect("run smagrip")
}
