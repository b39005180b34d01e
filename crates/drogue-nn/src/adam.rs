//! Adam with L2 weight decay (PyTorch's `Adam(weight_decay=…)`, Caffe's "Adam" solver),
//! over any [`ParamSet`]: one optimiser for the landmark networks and the detector.

use serde::{Deserialize, Serialize};

use crate::params::ParamSet;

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

/// Adam's state: the step count and both moment estimates, shaped like the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam<P> {
    /// Settings.
    pub config: AdamConfig,
    /// Updates done.
    pub step: u64,
    /// First moments.
    pub m: P,
    /// Second moments.
    pub v: P,
}

impl<P: ParamSet + Clone> Adam<P> {
    /// Fresh state for `params`.
    ///
    /// ```
    /// use drogue_nn::{Adam, AdamConfig, ParamSet, Tensor};
    /// # #[derive(Clone)] struct W(Vec<f32>);
    /// # impl ParamSet for W {
    /// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
    /// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
    /// # }
    /// let adam = Adam::new(&W(vec![1.0; 4]), AdamConfig::default());
    /// assert_eq!(adam.step, 0);
    /// assert_eq!(adam.m.0, vec![0.0; 4]);
    /// ```
    pub fn new(params: &P, config: AdamConfig) -> Self {
        Self {
            config,
            step: 0,
            m: params.zeros_like(),
            v: params.zeros_like(),
        }
    }

    /// One update of `params` with `grads` (the same shapes) at learning rate `lr`.
    ///
    /// ```
    /// use drogue_nn::{Adam, AdamConfig, ParamSet, Tensor};
    /// # #[derive(Clone)] struct W(Vec<f32>);
    /// # impl ParamSet for W {
    /// #     fn tensors(&self) -> Vec<Tensor<'_>> { vec![Tensor { name: "w".into(), shape: vec![self.0.len()], values: &self.0 }] }
    /// #     fn tensors_mut(&mut self) -> Vec<&mut [f32]> { vec![&mut self.0] }
    /// # }
    /// let mut w = W(vec![1.0; 3]);
    /// let grads = W(vec![1.0; 3]);
    /// let mut adam = Adam::new(&w, AdamConfig { weight_decay: 0.0, ..Default::default() });
    /// adam.update(&mut w, &grads, 1e-3);
    /// // The first Adam step moves every weight by the learning rate against the gradient.
    /// assert!((w.0[0] - (1.0 - 1e-3)).abs() < 1e-6);
    /// ```
    pub fn update(&mut self, params: &mut P, grads: &P, lr: f32) {
        self.step += 1;
        let c = self.config;
        let t = self.step.min(i32::MAX as u64) as i32;
        let (bias1, bias2) = (1.0 - c.beta1.powi(t), 1.0 - c.beta2.powi(t));
        let gradients = grads.parameters();
        let tensors = params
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
