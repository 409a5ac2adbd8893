//! The shipped DQN on the real ONNX Runtime matches the training-side network.
//!
//! Needs ONNX Runtime's library: `.ci/run` fetches it with
//! `deploy/fetch-onnxruntime.sh` and exports `SMAGRIP_ONNXRUNTIME_LIB`.

mod common;

const EMBEDDED: &[u8] = smagrip::dqn::inference::EMBEDDED_MODEL;

#[test]
fn onnxruntime_reproduces_the_training_network() {
    let lib = std::env::var_os("SMAGRIP_ONNXRUNTIME_LIB").map(std::path::PathBuf::from).unwrap_or_else(|| {
        panic!("SMAGRIP_ONNXRUNTIME_LIB is not set: run `export SMAGRIP_ONNXRUNTIME_LIB=$(deploy/fetch-onnxruntime.sh)` (as .ci/run does)")
    });
    common::assert_parity(smagrip::dqn::inference::BackendRequest::OnnxRuntime { lib: Some(lib) });
}
