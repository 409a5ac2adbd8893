//! Build information for `smagrip_build_info` (the git revision). The MCU protocol's
//! messages are compiled by `firmware/core`'s build script, shared with the firmware.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // The git revision for `smagrip_build_info` (SMAGRIP_GIT_REVISION from the
    // environment wins: a container build has no .git; `unknown` without either).
    println!("cargo:rerun-if-env-changed=SMAGRIP_GIT_REVISION");
    for path in [".git/HEAD", ".git/refs/heads"] {
        if std::path::Path::new(path).exists() {
            println!("cargo:rerun-if-changed={path}");
        }
    }
    let revision = std::env::var("SMAGRIP_GIT_REVISION").ok().or_else(|| {
        let out = std::process::Command::new("git")
            .args(["rev-parse", "--short=12", "HEAD"])
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
    });
    println!(
        "cargo:rustc-env=SMAGRIP_GIT_REVISION={}",
        revision.unwrap_or_else(|| "unknown".into())
    );
    Ok(())
}
