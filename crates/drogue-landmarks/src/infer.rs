//! The batch-1 inference path: the same network and weights as [`Network::forward`], without
//! the training caches, on the direct AVX-512 or AVX2 kernels of [`drogue_landmarks::kernels`]
//! chosen at run time (the training path elsewhere).
//!
//! Every activation is stored channel-major (`[C][H][W]`), as on the training path, so that
//! the features the heads read are the training path's own feature row and `fc1` reads the
//! network's weights as they are. conv1 and conv2 (wide maps) run on spatial blocks, conv3
//! and conv4 (small maps) on channel blocks; the heads are matrix–vector products over rows
//! of eight (`fc1` streams its weights once per crop).

use std::fmt;
use std::sync::Arc;

use drogue_nn::{Kernels, NnError, Result};

use crate::net::{Network, Workspace};
use crate::packed::{Buffers, Packed, run_packed};

/// A network's batch-1 inference path: its packed weights (when this CPU has the kernels)
/// and the buffers of one image, reused between calls.
///
/// ```
/// use drogue_landmarks::{Arch, Inference, NetConfig, Network, Workspace};
/// let net = Network::new(NetConfig::preset(Arch::Mpdcnn)).unwrap();
/// let image = vec![0.5f32; 64 * 64];
/// let mut fast = Inference::new(&net);
/// let out = fast.run(&image).unwrap();
/// let reference = net.forward(&image, 1, &mut Workspace::default()).unwrap();
/// assert!(out.iter().zip(&reference.values).all(|(a, b)| (a - b).abs() < 1e-5));
/// ```
pub struct Inference<'a> {
    network: &'a Network,
    packed: Option<Arc<Packed>>,
    buffers: Buffers,
    workspace: Workspace,
    output: Vec<f32>,
}

impl fmt::Debug for Inference<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Inference")
            .field("arch", &self.network.config().arch)
            .field("kernels", &self.kernels())
            .finish()
    }
}

impl<'a> Inference<'a> {
    /// An inference path for `network` on the fastest kernels this CPU runs.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc2)).unwrap();
    /// let fast = drogue_landmarks::Inference::new(&net);
    /// assert_eq!(fast.kernels(), drogue_nn::Kernels::detect());
    /// ```
    pub fn new(network: &'a Network) -> Self {
        let packed = network.packed(Kernels::detect()).cloned();
        Self::build(network, packed)
    }

    /// An inference path on the given kernels; an error when this CPU does not run them.
    ///
    /// ```
    /// use drogue_landmarks::Inference;
    /// use drogue_nn::Kernels;
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1)).unwrap();
    /// let portable = Inference::with_kernels(&net, Kernels::Portable).unwrap();
    /// assert_eq!(portable.kernels(), Kernels::Portable);
    /// ```
    pub fn with_kernels(network: &'a Network, kernels: Kernels) -> Result<Self> {
        let packed = match kernels {
            Kernels::Portable => None,
            k => Some(network.packed(k).cloned().ok_or_else(|| k.unavailable())?),
        };
        Ok(Self::build(network, packed))
    }

    fn build(network: &'a Network, packed: Option<Arc<Packed>>) -> Self {
        let mut buffers = Buffers::default();
        if let Some(p) = &packed {
            buffers.fit(p);
        }
        Self {
            network,
            packed,
            buffers,
            workspace: Workspace::default(),
            output: vec![f32::NAN; 96],
        }
    }

    /// The kernels this path runs.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc1)).unwrap();
    /// let fast = drogue_landmarks::Inference::new(&net);
    /// assert!(fast.kernels().is_available());
    /// ```
    pub fn kernels(&self) -> Kernels {
        self.packed
            .as_ref()
            .map_or(Kernels::Portable, |p| p.kernels)
    }

    /// The network's output for one grey `input × input` image (row-major, values in
    /// [0, 1]): 96 normalised values laid out as [`Network::forward`]'s, NaN for the parts
    /// the architecture does not predict.
    ///
    /// ```
    /// # let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc2)).unwrap();
    /// let mut fast = drogue_landmarks::Inference::new(&net);
    /// let out = fast.run(&vec![0.2; 64 * 64]).unwrap();
    /// assert!(out[0].is_nan() && out[32].is_finite()); // SC2 predicts only the rim
    /// assert!(fast.run(&[0.0; 10]).is_err());
    /// ```
    pub fn run(&mut self, image: &[f32]) -> Result<&[f32]> {
        let side = self.network.config().input;
        if image.len() != side * side {
            return Err(NnError::Shape(format!(
                "{} input values for one {side}×{side} image",
                image.len()
            )));
        }
        match &self.packed {
            Some(p) => {
                self.output.fill(f32::NAN);
                let net = self.network;
                run_packed(
                    (&net.heads, net.config().hidden),
                    p,
                    &mut self.buffers,
                    image,
                    &mut self.output,
                );
            }
            None => {
                let out = self.network.forward_gemm(image, 1, &mut self.workspace)?;
                self.output.copy_from_slice(&out.values);
            }
        }
        Ok(&self.output)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Arch, NetConfig};
    use drogue_nn::ParamSet;

    fn image(side: usize, seed: usize) -> Vec<f32> {
        (0..side * side)
            .map(|i| (((i + 31 * seed) * 7919) % 997) as f32 / 997.0)
            .collect()
    }

    use drogue_nn::ops::max_abs_difference as worst;

    fn check(net: &Network, kernels: Kernels) {
        let side = net.config().input;
        let mut fast = Inference::with_kernels(net, kernels).unwrap();
        for seed in 0..3 {
            let x = image(side, seed);
            let reference = net.forward_gemm(&x, 1, &mut Workspace::default()).unwrap();
            let out = fast.run(&x).unwrap().to_vec();
            let d = worst(&out, &reference.values);
            assert!(d < 1e-5, "{:?} {kernels:?}: {d}", net.config().arch);
            // Network::forward at batch 1 takes the fast path where it runs.
            let routed = net.forward(&x, 1, &mut Workspace::default()).unwrap();
            assert!(worst(&routed.values, &reference.values) < 1e-5);
        }
    }

    #[test]
    fn every_architecture_matches_the_training_path() {
        for arch in Arch::ALL {
            for seed in [3, 11] {
                let net = Network::new(NetConfig {
                    seed,
                    ..NetConfig::preset(arch)
                })
                .unwrap();
                for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
                    check(&net, k);
                }
            }
        }
    }

    #[test]
    fn other_sizes_match_the_training_path() {
        // Sun et al.'s F1 (39×39, 4×4 and 2×2 kernels) and a larger input with odd maps.
        let mut wide = NetConfig::preset(Arch::Mpdcnn);
        wide.input = 101;
        for config in [
            NetConfig::sun_f1(Arch::Mpdcnn),
            NetConfig::sun_f1(Arch::Smnet),
            wide,
        ] {
            let net = Network::new(config).unwrap();
            for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
                check(&net, k);
            }
        }
    }

    #[test]
    fn the_shipped_model_matches_the_training_path() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/mpdcnn");
        let net = crate::load_model(&dir).unwrap();
        for k in std::iter::once(Kernels::Portable).chain(Kernels::simd_available()) {
            check(&net, k);
        }
    }

    #[test]
    fn a_changed_weight_drops_the_packed_copy() {
        let mut net = Network::new(NetConfig::preset(Arch::Sc1)).unwrap();
        let x = image(64, 1);
        let before = net.forward(&x, 1, &mut Workspace::default()).unwrap();
        for p in net.tensors_mut() {
            p.iter_mut().for_each(|v| *v *= 0.5);
        }
        let after = net.forward(&x, 1, &mut Workspace::default()).unwrap();
        let reference = net.forward_gemm(&x, 1, &mut Workspace::default()).unwrap();
        assert!(worst(&after.values, &reference.values) < 1e-5);
        assert!(worst(&after.values, &before.values) > 1e-3);
    }

    #[test]
    fn simd_kernels_are_refused_where_absent_and_portable_always_runs() {
        let net = Network::new(NetConfig::preset(Arch::Sc2)).unwrap();
        for k in [Kernels::Avx512, Kernels::Avx2] {
            match Inference::with_kernels(&net, k) {
                Ok(fast) => {
                    assert!(k.is_available());
                    assert_eq!(fast.kernels(), k);
                }
                Err(e) => {
                    assert!(!k.is_available());
                    assert!(e.to_string().contains(k.requires()), "{e}");
                }
            }
        }
        assert!(Inference::with_kernels(&net, Kernels::Portable).is_ok());
        assert_eq!(Kernels::detect(), {
            let simd = Kernels::simd_available();
            simd.first().copied().unwrap_or(Kernels::Portable)
        });
    }
}
