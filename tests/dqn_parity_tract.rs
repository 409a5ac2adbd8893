//! The shipped DQN on ort-tract matches the training-side network.

mod common;

const EMBEDDED: &[u8] = smagrip::dqn::inference::EMBEDDED_MODEL;

#[test]
fn tract_reproduces_the_training_network() {
    common::assert_parity(smagrip::dqn::inference::BackendRequest::Tract);
}
