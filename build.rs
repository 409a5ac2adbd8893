//! Compiles `proto/mcu.proto` into Rust with prost, parsing it with protox so no
//! `protoc` binary is needed on the machine.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto/mcu.proto");
    let descriptors = protox::compile(["proto/mcu.proto"], ["proto"])?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}
