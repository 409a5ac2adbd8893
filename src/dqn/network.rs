//! The Q-network: input → 128 → 128 → 12, ReLU, as in the paper's Fig. 3
//! (candle). The input width is the observation's (2 for the paper's `[e, ė]`).
//!
//! Weights are initialised from a ChaCha8 stream (PyTorch's default `Linear`
//! init, U(−1/√fan_in, 1/√fan_in)) rather than candle's unseeded CPU RNG, so
//! training is reproducible bit for bit.

use crate::actions::ACTION_COUNT;
use candle_core::{DType, Device, Result, Tensor, Var};
use candle_nn::{Linear, Module};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub const HIDDEN: usize = 128;

/// Layer shapes as (out, in), input to output, for an input of `input_dim`.
pub fn layers(input_dim: usize) -> [(usize, usize); 3] {
    [
        (HIDDEN, input_dim),
        (HIDDEN, HIDDEN),
        (ACTION_COUNT, HIDDEN),
    ]
}

/// Plain weights: `(weight [out × in] row-major, bias [out])` per layer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QWeights {
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
}

impl QWeights {
    /// PyTorch-style uniform init from a seed.
    pub fn seeded(seed: u64, input_dim: usize) -> QWeights {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = layers(input_dim)
            .iter()
            .map(|&(out, inp)| {
                let bound = 1.0 / (inp as f32).sqrt();
                let mut draw = |n: usize| {
                    (0..n)
                        .map(|_| rng.random_range(-bound..bound))
                        .collect::<Vec<f32>>()
                };
                let w = draw(out * inp);
                let b = draw(out);
                (w, b)
            })
            .collect();
        QWeights { layers }
    }

    /// The network's input width.
    pub fn input_dim(&self) -> usize {
        self.layers.first().map_or(0, |(w, _)| w.len() / HIDDEN)
    }

    /// Layer shapes as (out, in).
    pub fn shapes(&self) -> [(usize, usize); 3] {
        layers(self.input_dim())
    }
}

/// The network as candle tensors; trainable when built with [`QNetwork::trainable`].
pub struct QNetwork {
    layers: Vec<Linear>,
    vars: Vec<Var>,
    input_dim: usize,
}

impl QNetwork {
    /// A network whose parameters are `Var`s (gradients flow).
    pub fn trainable(weights: &QWeights, device: &Device) -> Result<QNetwork> {
        let mut vars = Vec::new();
        let mut layers = Vec::new();
        for ((w, b), &(out, inp)) in weights.layers.iter().zip(weights.shapes().iter()) {
            let wv = Var::from_tensor(&Tensor::from_slice(w, (out, inp), device)?)?;
            let bv = Var::from_tensor(&Tensor::from_slice(b, out, device)?)?;
            layers.push(Linear::new(
                wv.as_tensor().clone(),
                Some(bv.as_tensor().clone()),
            ));
            vars.push(wv);
            vars.push(bv);
        }
        Ok(QNetwork {
            layers,
            vars,
            input_dim: weights.input_dim(),
        })
    }

    /// A frozen network (the target network, inference).
    pub fn frozen(weights: &QWeights, device: &Device) -> Result<QNetwork> {
        let mut layers = Vec::new();
        for ((w, b), &(out, inp)) in weights.layers.iter().zip(weights.shapes().iter()) {
            layers.push(Linear::new(
                Tensor::from_slice(w, (out, inp), device)?,
                Some(Tensor::from_slice(b, out, device)?),
            ));
        }
        Ok(QNetwork {
            layers,
            vars: Vec::new(),
            input_dim: weights.input_dim(),
        })
    }

    pub fn vars(&self) -> Vec<Var> {
        self.vars.clone()
    }

    /// Q-values for a batch of states `[batch, input]` → `[batch, 12]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.layers[0].forward(x)?.relu()?;
        let h = self.layers[1].forward(&h)?.relu()?;
        self.layers[2].forward(&h)
    }

    /// Q-values of one state.
    pub fn q_values(&self, state: &[f32], device: &Device) -> Result<[f32; ACTION_COUNT]> {
        let x = Tensor::from_slice(state, (1, self.input_dim), device)?;
        let q: Vec<f32> = self.forward(&x)?.squeeze(0)?.to_vec1()?;
        let mut out = [0f32; ACTION_COUNT];
        out.copy_from_slice(&q);
        Ok(out)
    }

    /// Current parameters as plain arrays.
    pub fn weights(&self) -> Result<QWeights> {
        let layers = self
            .layers
            .iter()
            .map(|l| {
                let w = l
                    .weight()
                    .to_dtype(DType::F32)?
                    .flatten_all()?
                    .to_vec1::<f32>()?;
                let b = l
                    .bias()
                    .map(|b| b.to_vec1::<f32>())
                    .transpose()?
                    .unwrap_or_default();
                Ok((w, b))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(QWeights { layers })
    }
}

/// Index of the largest Q-value (ties: the lowest index).
pub fn greedy(q: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in q.iter().enumerate() {
        if v > q[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_init_is_reproducible_and_bounded() {
        let a = QWeights::seeded(3, 2);
        assert_eq!(a, QWeights::seeded(3, 2));
        assert_ne!(a, QWeights::seeded(4, 2));
        assert_eq!(a.input_dim(), 2);
        assert_eq!(QWeights::seeded(3, 13).input_dim(), 13);
        let bound = 1.0 / (2f32).sqrt();
        assert!(a.layers[0].0.iter().all(|w| w.abs() <= bound));
        assert_eq!(a.layers[2].0.len(), ACTION_COUNT * HIDDEN);
    }

    #[test]
    fn forward_matches_a_hand_computed_mlp() {
        let w = QWeights::seeded(9, 3);
        let net = QNetwork::frozen(&w, &Device::Cpu).unwrap();
        let state = [0.3f32, -1.2, 0.7];
        let q = net.q_values(&state, &Device::Cpu).unwrap();
        let dense = |x: &[f32], (wt, b): &(Vec<f32>, Vec<f32>), relu: bool| -> Vec<f32> {
            let inp = x.len();
            b.iter()
                .enumerate()
                .map(|(o, bias)| {
                    let s: f32 = (0..inp).map(|i| wt[o * inp + i] * x[i]).sum::<f32>() + bias;
                    if relu { s.max(0.0) } else { s }
                })
                .collect()
        };
        let h1 = dense(&state, &w.layers[0], true);
        let h2 = dense(&h1, &w.layers[1], true);
        let out = dense(&h2, &w.layers[2], false);
        for (a, b) in q.iter().zip(&out) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
        assert_eq!(greedy(&q), greedy(&out));
    }
}
