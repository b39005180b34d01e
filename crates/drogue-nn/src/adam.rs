//! Adam with L2 weight decay (PyTorch's `Adam(weight_decay=…)`, Caffe's "Adam" solver).

use serde::{Deserialize, Serialize};

use crate::net::Network;

/// Optimiser settings (section VI-A: β1 = 0.9, weight decay 5e-4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamConfig {
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator guard.
    pub epsilon: f32,
    /// L2 weight decay added to the gradient.
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    /// β1 = 0.9 and weight decay 5e-4 as in the paper; β2 = 0.999 and ε = 1e-8 (Adam's).
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            weight_decay: 5e-4,
        }
    }
}

/// Adam's state: the step count and both moment estimates, shaped like the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    /// Settings.
    pub config: AdamConfig,
    /// Updates done.
    pub step: u64,
    /// First moments.
    pub m: Network,
    /// Second moments.
    pub v: Network,
}

impl Adam {
    /// Fresh state for `network`.
    ///
    /// ```
    /// use drogue_nn::{Adam, AdamConfig, Arch, NetConfig, Network};
    /// let net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
    /// assert_eq!(Adam::new(&net, AdamConfig::default()).step, 0);
    /// ```
    pub fn new(network: &Network, config: AdamConfig) -> Self {
        Self {
            config,
            step: 0,
            m: network.zeros_like(),
            v: network.zeros_like(),
        }
    }

    /// One update of `network` with `grads` at learning rate `lr`.
    ///
    /// ```
    /// use drogue_nn::{Adam, AdamConfig, Arch, NetConfig, Network};
    /// let mut net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
    /// let before = net.parameters()[0].1[0];
    /// let mut grads = net.zeros_like();
    /// grads.visit_mut(|_, p| p.fill(1.0));
    /// let mut adam = Adam::new(&net, AdamConfig { weight_decay: 0.0, ..Default::default() });
    /// adam.update(&mut net, &grads, 1e-3);
    /// // The first Adam step moves every weight by the learning rate against the gradient.
    /// assert!((net.parameters()[0].1[0] - (before - 1e-3)).abs() < 1e-6);
    /// ```
    pub fn update(&mut self, network: &mut Network, grads: &Network, lr: f32) {
        self.step += 1;
        let c = self.config;
        let t = self.step.min(i32::MAX as u64) as i32;
        let (bias1, bias2) = (1.0 - c.beta1.powi(t), 1.0 - c.beta2.powi(t));
        let gradients = grads.parameters();
        let tensors = network
            .tensors_mut()
            .into_iter()
            .zip(self.m.tensors_mut())
            .zip(self.v.tensors_mut())
            .zip(gradients.iter().map(|(_, g)| *g));
        for (((theta, m), v), g) in tensors {
            for i in 0..theta.len() {
                let grad = g[i] + c.weight_decay * theta[i];
                m[i] = c.beta1 * m[i] + (1.0 - c.beta1) * grad;
                v[i] = c.beta2 * v[i] + (1.0 - c.beta2) * grad * grad;
                theta[i] -= lr * (m[i] / bias1) / ((v[i] / bias2).sqrt() + c.epsilon);
            }
        }
    }
}
