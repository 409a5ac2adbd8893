//! Puts memory.x, and an empty device.x (the interrupt vectors are all DefaultHandler, defined in
//! main.rs: QEMU's F100 model raises only SysTick, an exception), where cortex-m-rt's link.x
//! finds them (thumbv7m builds only).

fn main() {
    let out = std::path::PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("copy memory.x");
    std::fs::write(
        out.join("device.x"),
        "/* every interrupt: DefaultHandler (main.rs) */\n",
    )
    .expect("write device.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("none") {
        println!("cargo:rustc-link-arg=-Tlink.x");
    }
}
