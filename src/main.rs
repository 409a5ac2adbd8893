//! The `smagrip` binary: subcommands over the library, errors reported with anyhow.

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = cli::Cli::parse();
    if matches!(args.command, cli::Command::Train(_))
        && std::env::var_os("RAYON_NUM_THREADS").is_none()
    {
        // The Q-network's matrices are tiny: handing them to a thread pool
        // costs more than it saves (measured 1000 vs 670 gradient steps/s).
        // SAFETY: no other thread exists yet (logging, runtimes and rayon start later).
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    cli::init_logging(&args.log);
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", chain_text(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes, `: `-separated, skipping a cause whose text the
/// message before it already ends with (an error that prints its source in its
/// own message would otherwise say it twice).
fn chain_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.ends_with(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}
