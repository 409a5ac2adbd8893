//! Shared by the DQN parity tests: each runs in its own test binary because
//! `ort` binds one inference backend per process.

use rand::{Rng, SeedableRng};
use smagrip::dqn::inference::{BackendRequest, DqnModel, init_runtime};
use smagrip::dqn::network::greedy;
use smagrip::dqn::onnx::read_weights;
use smagrip::dqn::train::CandleController;

/// Random network inputs across and beyond the operating range, `dim` values each.
fn random_states(n: usize, dim: usize) -> Vec<Vec<f32>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    (0..n)
        .map(|_| (0..dim).map(|_| rng.random_range(-5.0f32..5.0)).collect())
        .collect()
}

/// The ONNX model on `request`'s backend must reproduce the training-side
/// (candle) network: every Q-value within 1e-5 of the candle value, measured
/// normwise — relative to the state's largest |Q| once that exceeds 1, since
/// f32 carries 7 digits and two engines sum 128-term dot products in different
/// orders — and the same greedy action wherever the best two Q-values are
/// further apart than that tolerance.
pub fn assert_parity(request: BackendRequest) {
    let backend = init_runtime(&request).expect("inference backend");
    let model = DqnModel::embedded().expect("embedded model");
    let weights = read_weights(crate::EMBEDDED).expect("weights in the shipped model");
    let card = model.card();
    let candle = CandleController::new(&weights, card.observation, card.state_scaling)
        .expect("candle network");
    let mut session = model.session().expect("session");
    assert_eq!(session.backend(), backend);
    assert_eq!(session.dim(), card.observation.dim());

    let states = random_states(2000, session.dim());
    let flat: Vec<f32> = states.iter().flatten().copied().collect();
    let batch = session.q_values_batch(&flat).expect("batched inference");
    let mut worst: f32 = 0.0;
    for (state, onnx_q) in states.iter().zip(&batch) {
        let single = session.q_values(state).expect("single inference");
        let reference = candle.q_values(state).expect("candle forward");
        let scale = reference.iter().fold(1f32, |m, q| m.max(q.abs()));
        let tol = 1e-5 * scale;
        for i in 0..12 {
            let d = (onnx_q[i] - reference[i]).abs();
            worst = worst.max(d / scale);
            assert!(
                d <= tol,
                "state {state:?} action {i}: onnx {} vs candle {}",
                onnx_q[i],
                reference[i]
            );
            assert!(
                (single[i] - onnx_q[i]).abs() <= tol,
                "batch and single inference differ"
            );
        }
        let mut sorted = reference;
        sorted.sort_by(|a, b| b.total_cmp(a));
        if sorted[0] - sorted[1] > tol {
            assert_eq!(
                greedy(onnx_q),
                greedy(&reference),
                "greedy action differs at {state:?}"
            );
        }
    }
    eprintln!(
        "{backend}: worst relative Q difference {worst:e} over {} states",
        states.len()
    );
}
