//! A model's parameters as one set of named, shaped tensors: what the optimiser updates,
//! the checkpoint store saves and loads, and fine-tuning copies (candle's `VarBuilder`,
//! burn's `Module`, in the few lines this project needs).

use crate::error::{NnError, Result};

/// One tensor of a model: its checkpoint key, shape and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor<'a> {
    /// The checkpoint key (`conv1.weight`, `inner.conv2.bias`, …).
    pub name: String,
    /// The shape, outermost first (`[O, C, k, k]` for a convolution's weight).
    pub shape: Vec<usize>,
    /// The values, row-major.
    pub values: &'a [f32],
}

/// A model's tensors, named and shaped, always visited in the same order.
///
/// ```
/// use drogue_nn::{ParamSet, Tensor};
/// #[derive(Clone)]
/// struct Line { w: Vec<f32>, b: Vec<f32> }
/// impl ParamSet for Line {
///     fn tensors(&self) -> Vec<Tensor<'_>> {
///         vec![
///             Tensor { name: "w".into(), shape: vec![2], values: &self.w },
///             Tensor { name: "b".into(), shape: vec![1], values: &self.b },
///         ]
///     }
///     fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
///         vec![&mut self.w, &mut self.b]
///     }
/// }
/// let line = Line { w: vec![1.0, 2.0], b: vec![3.0] };
/// assert_eq!(line.parameter_count(), 3);
/// assert_eq!(line.zeros_like().parameters()[0].1, &[0.0, 0.0]);
/// ```
pub trait ParamSet {
    /// Every tensor with its checkpoint key and shape, in a fixed order.
    fn tensors(&self) -> Vec<Tensor<'_>>;

    /// The same tensors' values, mutable, in the same order. Implementations drop any
    /// packed copy of the weights here: the caller may change every value.
    fn tensors_mut(&mut self) -> Vec<&mut [f32]>;

    /// Every tensor's key and values, in order.
    fn parameters(&self) -> Vec<(String, &[f32])> {
        self.tensors()
            .into_iter()
            .map(|t| (t.name, t.values))
            .collect()
    }

    /// Every tensor's shape, in order.
    fn parameter_shapes(&self) -> Vec<Vec<usize>> {
        self.tensors().into_iter().map(|t| t.shape).collect()
    }

    /// Number of weights and biases.
    fn parameter_count(&self) -> usize {
        self.tensors().iter().map(|t| t.values.len()).sum()
    }

    /// A model of the same shapes with every value zero (gradients, Adam's moments).
    fn zeros_like(&self) -> Self
    where
        Self: Clone,
    {
        let mut zeros = self.clone();
        for t in zeros.tensors_mut() {
            t.fill(0.0);
        }
        zeros
    }

    /// Take every value of `other`, a model whose tensors have the same keys and shapes.
    ///
    /// # Errors
    ///
    /// [`NnError::Shape`] naming the first tensor whose key or shape differs.
    fn copy_values_from<P: ParamSet + ?Sized>(&mut self, other: &P) -> Result<()> {
        let theirs = other.tensors();
        let mine = self.tensors();
        if mine.len() != theirs.len() {
            return Err(NnError::Shape(format!(
                "{} tensors, the source has {}",
                mine.len(),
                theirs.len()
            )));
        }
        for (a, b) in mine.iter().zip(&theirs) {
            if a.name != b.name || a.shape != b.shape {
                return Err(NnError::Shape(format!(
                    "tensor `{}` {:?}, the source's is `{}` {:?}",
                    a.name, a.shape, b.name, b.shape
                )));
            }
        }
        drop(mine);
        for (dst, src) in self.tensors_mut().into_iter().zip(&theirs) {
            dst.copy_from_slice(src.values);
        }
        Ok(())
    }
}
