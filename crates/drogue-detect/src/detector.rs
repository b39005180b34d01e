//! The drogue detector (issue 7): a small fully convolutional network that finds the
//! drogue's rim box in a whole camera frame, CenterNet-style.
//!
//! The frame is area-averaged by an integer factor (4 for 1280 × 960 → 320 × 240), folded
//! 2 × 2 into four channels (space to depth: a stride-2 first layer without its cost), and
//! run through four valid 3 × 3 convolutions with the landmark networks' tanh → |·| → 2 × 2
//! max-pool stage after the first three. A 1 × 1 head gives, per output cell (16 downscaled
//! pixels), a drogue logit, the centre's offset within the cell, and the box's log size.
//! The best cell above a threshold is the drogue; none above it is "no drogue". The box is
//! coarse (a cell is 64 full-resolution pixels); the pipeline refines it with the landmark
//! network (`drogue-pipeline`).
//!
//! Layer names are the checkpoint keys (`conv1.weight`, …, `head.bias`); a detector folder
//! holds `detector.json` (the [`DetectorConfig`]) and `model.safetensors`.

use std::path::Path;
use std::sync::Arc;

use image::GrayImage;
use rand::{RngExt, SeedableRng};

use drogue_geometry::BoundingBox;
use drogue_nn::matmul::{View, matmul};
use drogue_nn::{
    FastCache, Kernels, NnError, ParamSet, Result, Tensor, load_weights, ops, read_config,
    save_weights,
};

use crate::config::{
    CELL, CELL_ORIGIN, DETECTOR_FILE, DetectorConfig, HEAD_OUTPUTS, MIN_INPUT, Shape,
};
use crate::input::{DetectorInput, downscale_region, to_frame};
use crate::loss::{focal, heat_target, logit, sigmoid, smooth_l1};
use crate::packed::{ConvWeights, DetectorBuffers, DetectorPacked, run_detector};
use crate::peaks::peak_cells;

/// A detection, in the frame's pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// The drogue's rim box (coarse: see the module notes).
    pub bbox: BoundingBox,
    /// The drogue probability of the best cell, 0–1.
    pub score: f32,
}

/// A convolution layer: `weight[O][C·k·k]`, `bias[O]`.
#[derive(Debug, Clone, PartialEq)]
struct Layer {
    weight: Vec<f32>,
    bias: Vec<f32>,
    inputs: usize,
    outputs: usize,
    kernel: usize,
}

impl Layer {
    fn new(
        rng: &mut rand_chacha::ChaCha8Rng,
        inputs: usize,
        outputs: usize,
        kernel: usize,
    ) -> Self {
        let fan_in = inputs * kernel * kernel;
        let bound = (3.0 / fan_in as f32).sqrt();
        Self {
            weight: (0..outputs * fan_in)
                .map(|_| rng.random_range(-bound..bound))
                .collect(),
            bias: vec![0.0; outputs],
            inputs,
            outputs,
            kernel,
        }
    }
}

/// The detector network. See the module documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct Detector {
    config: DetectorConfig,
    /// `conv1` … `conv4`, then `head`.
    layers: Vec<Layer>,
    /// The weights packed for the batch-1 kernels ([`drogue_nn::kernels`]), built on first use;
    /// dropped by everything that can change a weight.
    fast: FastCache<DetectorPacked>,
}

/// Buffers reused across calls (and the activations the backward pass needs).
#[derive(Debug, Default)]
pub struct DetectorWorkspace {
    cols: [Vec<f32>; 4],
    t: [Vec<f32>; 4],
    pooled: [Vec<f32>; 3],
    argmax: [Vec<u8>; 3],
    head: Vec<f32>,
    fast: DetectorBuffers,
    d_t: Vec<f32>,
    d_pooled: [Vec<f32>; 3],
    d_cols: Vec<f32>,
    dz: Vec<f32>,
}

/// A batch of same-size inputs, `[4][count][rows][columns]`, and their layer sizes.
pub(crate) struct Batch<'a> {
    pub(crate) input: &'a [f32],
    pub(crate) count: usize,
    pub(crate) shape: &'a Shape,
}

/// What a frame's training target says: the rim box in downscaled pixels, or none.
pub type DetectorTarget = Option<BoundingBox>;

/// Names of the layers, the checkpoint keys' prefixes.
const LAYER_NAMES: [&str; 5] = ["conv1", "conv2", "conv3", "conv4", "head"];

impl Detector {
    /// A detector with fresh weights (seeded by `config.seed`).
    ///
    /// ```
    /// # use drogue_nn::ParamSet;
    /// let d = drogue_detect::Detector::new(drogue_detect::DetectorConfig::default()).unwrap();
    /// assert!(d.parameter_count() > 10_000);
    /// ```
    pub fn new(config: DetectorConfig) -> Result<Self> {
        config.validate()?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let mut layers = Vec::new();
        let mut inputs = 4;
        for &c in &config.channels {
            layers.push(Layer::new(&mut rng, inputs, c, 3));
            inputs = c;
        }
        let mut head = Layer::new(&mut rng, inputs, HEAD_OUTPUTS, 1);
        // Start with a low drogue probability everywhere (CenterNet's prior, p ≈ 0.01), so
        // the many empty cells do not swamp the first steps.
        head.bias[0] = -4.6;
        layers.push(head);
        Ok(Self {
            config,
            layers,
            fast: FastCache::default(),
        })
    }

    /// The configuration.
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// assert_eq!(d.config().downscale, 4);
    /// ```
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Set the score threshold (e.g. the one chosen on validation frames).
    ///
    /// ```
    /// let mut d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// d.set_score_threshold(0.3).unwrap();
    /// assert!(d.set_score_threshold(1.5).is_err());
    /// ```
    pub fn set_score_threshold(&mut self, threshold: f32) -> Result<()> {
        let mut c = self.config.clone();
        c.score_threshold = threshold;
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// Forward pass over `count` inputs of the same size, `[4][count][rows][columns]`
    /// channel-major; returns the head's `[5][count][cells]` values.
    fn forward_into(&self, input: &[f32], count: usize, shape: &Shape, ws: &mut DetectorWorkspace) {
        for i in 0..4 {
            let conv = &self.layers[i];
            let (before, after) = ws.pooled.split_at_mut(i);
            let x: &[f32] = if i == 0 { input } else { &before[i - 1] };
            ops::conv_layer_forward(
                x,
                conv.inputs,
                count,
                shape.conv_in[i],
                3,
                (&conv.weight, &conv.bias),
                &mut ws.cols[i],
                &mut ws.t[i],
                (i < 3).then(|| (&mut after[0], &mut ws.argmax[i])),
            );
        }
        let head = &self.layers[4];
        let p = count * shape.grid.0 * shape.grid.1;
        ws.head.resize(HEAD_OUTPUTS * p, 0.0);
        matmul(
            &mut ws.head,
            HEAD_OUTPUTS,
            p,
            head.inputs,
            View::rows(&head.weight, head.inputs),
            View::rows(&ws.t[3], p),
            false,
        );
        ops::add_row_bias(&mut ws.head, p, &head.bias);
    }

    /// The weights packed for the batch-1 `kernels` (`None`: portable, or they do not run
    /// here).
    fn packed(&self, kernels: Kernels) -> Option<&Arc<DetectorPacked>> {
        self.fast.get_or(kernels, || {
            fn view(l: &Layer) -> ConvWeights<'_> {
                ConvWeights {
                    weight: &l.weight,
                    bias: &l.bias,
                    shape: (l.inputs, l.outputs, l.kernel),
                }
            }
            let convs = [0, 1, 2, 3].map(|i| self.layers.get(i).map(view));
            let [Some(a), Some(b), Some(c), Some(d)] = convs else {
                return None;
            };
            DetectorPacked::new(&[a, b, c, d], &view(self.layers.get(4)?), kernels)
        })
    }

    /// Forward pass over one input into `ws.head` (`[5][cells]`), on `kernels`: the
    /// direct AVX-512 or AVX2 convolutions ([`drogue_nn::kernels`]) or the training path.
    fn forward_one(
        &self,
        planes: &[f32],
        shape: &Shape,
        kernels: Kernels,
        ws: &mut DetectorWorkspace,
    ) -> Result<()> {
        match kernels {
            Kernels::Portable => self.forward_into(planes, 1, shape, ws),
            k => {
                let packed = self.packed(k).ok_or_else(|| k.unavailable())?;
                run_detector(
                    packed,
                    planes,
                    shape.conv_in,
                    shape.grid,
                    &mut ws.fast,
                    &mut ws.head,
                );
            }
        }
        Ok(())
    }

    /// The best cell of a frame, whatever its score: `(score, box in frame pixels)`.
    fn best(
        &self,
        input: &DetectorInput,
        kernels: Kernels,
        ws: &mut DetectorWorkspace,
    ) -> Result<(f32, BoundingBox)> {
        let mut all = self.peaks(input, kernels, ws, 1, f32::NEG_INFINITY)?;
        all.pop().ok_or_else(|| NnError::Shape("no cell".into()))?
    }

    /// The boxes of [`peak_cells`] (at most `max`, from score `min_score`), best first.
    fn peaks(
        &self,
        input: &DetectorInput,
        kernels: Kernels,
        ws: &mut DetectorWorkspace,
        max: usize,
        min_score: f32,
    ) -> Result<Vec<Result<(f32, BoundingBox)>>> {
        let shape = Shape::of_input(input.rows, input.columns).ok_or_else(|| {
            NnError::Shape(format!(
                "a {}×{} detector input is too small (at least {MIN_INPUT}×{MIN_INPUT})",
                input.columns, input.rows
            ))
        })?;
        if input.planes.len() != 4 * input.rows * input.columns {
            return Err(NnError::Shape(format!(
                "{} detector input values for 4×{}×{}",
                input.planes.len(),
                input.rows,
                input.columns
            )));
        }
        self.forward_one(&input.planes, &shape, kernels, ws)?;
        let (gh, gw) = shape.grid;
        let cells = gh * gw;
        let logits = &ws.head[..cells];
        let order = peak_cells(logits, gw, max, logit(min_score));
        let head = &ws.head;
        let box_of = |cell: usize| -> Result<(f32, BoundingBox)> {
            let value = |channel: usize| f64::from(head[channel * cells + cell]);
            let (row, col) = ((cell / gw) as f64, (cell % gw) as f64);
            let pad = f64::from(input.pad);
            let cx = CELL * (col + value(1)) + CELL_ORIGIN - pad;
            let cy = CELL * (row + value(2)) + CELL_ORIGIN - pad;
            let w = CELL * value(3).clamp(-6.0, 6.0).exp();
            let h = CELL * value(4).clamp(-6.0, 6.0).exp();
            let f = input.downscale;
            let (fw, fh) = (w * f64::from(f), h * f64::from(f));
            let bbox = BoundingBox::new(
                to_frame(cx, f) - fw / 2.0,
                to_frame(cy, f) - fh / 2.0,
                fw,
                fh,
            )?;
            Ok((sigmoid(head[cell]), bbox))
        };
        Ok(order.into_iter().map(box_of).collect())
    }

    /// The best cell's detection ([`Detector::detect_input`]) and after it the heat map's
    /// other peaks (cells above their eight neighbours) from `min_score`, best first, at
    /// most `max` in all: where the best cell is something else (a glint on the sky, the
    /// hose's end), the drogue is often the next peak.
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// let input = drogue_detect::DetectorInput::of_downscaled(&vec![0.5; 320 * 240], 320, 240, 4);
    /// let mut ws = Default::default();
    /// let all = d.detect_candidates(&input, 3, 0.0, &mut ws).unwrap();
    /// let best = d.detect_input(&input, &mut ws).unwrap().unwrap();
    /// assert!(!all.is_empty() && all.len() <= 3);
    /// assert_eq!(all[0].score, best.score);
    /// assert!(all.windows(2).all(|p| p[0].score >= p[1].score));
    /// ```
    pub fn detect_candidates(
        &self,
        input: &DetectorInput,
        max: usize,
        min_score: f32,
        ws: &mut DetectorWorkspace,
    ) -> Result<Vec<Detection>> {
        let mut out = Vec::new();
        for p in self.peaks(input, Kernels::detect(), ws, max.max(1), min_score)? {
            match p {
                Ok((score, bbox)) => out.push(Detection { bbox, score }),
                Err(NnError::Geometry(_)) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(out)
    }

    /// Find the drogue in a grey frame: the best cell's box if its score reaches the
    /// threshold, `None` ("no drogue") otherwise.
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// let frame = image::GrayImage::from_pixel(640, 480, image::Luma([200]));
    /// let found = d.detect(&frame, &mut Default::default()).unwrap();
    /// assert!(found.is_none()); // an untrained detector scores about 0.01 everywhere
    /// ```
    pub fn detect(
        &self,
        frame: &GrayImage,
        ws: &mut DetectorWorkspace,
    ) -> Result<Option<Detection>> {
        let input = self.input(frame, self.config.downscale);
        Ok(self
            .detect_input(&input, ws)?
            .filter(|d| d.score >= self.config.score_threshold))
    }

    /// This detector's input for a frame, area-averaged by `downscale` (the detector's own
    /// factor, or more for a large region whose drogue is large too) and padded as the
    /// detector was trained ([`DetectorConfig::pad`]).
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(drogue_detect::DetectorConfig { pad: 8, ..Default::default() }).unwrap();
    /// let input = d.input(&image::GrayImage::new(1280, 960), 4);
    /// assert_eq!((input.columns, input.rows), (168, 128));
    /// ```
    pub fn input(&self, frame: &GrayImage, downscale: u32) -> DetectorInput {
        self.input_region(
            frame,
            [0, 0, frame.width(), frame.height()],
            downscale,
            true,
        )
    }

    /// The input of the region `[x, y, width, height]` of a frame (boxes found in it are
    /// in the region's pixels), area-averaged by `downscale`, padded as trained when `pad`.
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(drogue_detect::DetectorConfig { pad: 8, ..Default::default() }).unwrap();
    /// let frame = image::GrayImage::new(1280, 960);
    /// let input = d.input_region(&frame, [100, 100, 400, 400], 4, false);
    /// assert_eq!((input.columns, input.rows, input.pad), (50, 50, 0));
    /// ```
    pub fn input_region(
        &self,
        frame: &GrayImage,
        region: [u32; 4],
        downscale: u32,
        pad: bool,
    ) -> DetectorInput {
        let (pixels, w, h) = downscale_region(frame, region, downscale);
        let pad = if pad { self.config.pad } else { 0 };
        DetectorInput::of_downscaled_padded(&pixels, w, h, downscale, pad)
    }

    /// The best cell of a prepared input as a [`Detection`], whatever its score (`None`
    /// only when the box is degenerate).
    ///
    /// ```
    /// let d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// let input = drogue_detect::DetectorInput::of_downscaled(&vec![0.5; 320 * 240], 320, 240, 4);
    /// let best = d.detect_input(&input, &mut Default::default()).unwrap().unwrap();
    /// assert!(best.score > 0.0 && best.score < 0.1);
    /// ```
    pub fn detect_input(
        &self,
        input: &DetectorInput,
        ws: &mut DetectorWorkspace,
    ) -> Result<Option<Detection>> {
        self.detect_input_with(input, Kernels::detect(), ws)
    }

    /// [`Detector::detect_input`] on the given kernels: [`Kernels::Avx512`] or
    /// [`Kernels::Avx2`] (what `detect_input` runs where the CPU has them, in that order of
    /// preference) or [`Kernels::Portable`] (the
    /// training path); an error when this CPU does not run them.
    ///
    /// ```
    /// use drogue_detect::{Detector, DetectorInput};
    /// use drogue_nn::Kernels;
    /// let d = Detector::new(Default::default()).unwrap();
    /// let input = DetectorInput::of_downscaled(&vec![0.5; 200 * 150], 200, 150, 4);
    /// let mut ws = Default::default();
    /// let portable = d.detect_input_with(&input, Kernels::Portable, &mut ws).unwrap().unwrap();
    /// let fast = d.detect_input(&input, &mut ws).unwrap().unwrap();
    /// assert!((portable.score - fast.score).abs() < 1e-5);
    /// ```
    pub fn detect_input_with(
        &self,
        input: &DetectorInput,
        kernels: Kernels,
        ws: &mut DetectorWorkspace,
    ) -> Result<Option<Detection>> {
        match self.best(input, kernels, ws) {
            Ok((score, bbox)) => Ok(Some(Detection { bbox, score })),
            Err(NnError::Geometry(_)) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Loss of a batch of same-size inputs and its gradients (added into `grads`).
    /// `targets[n]` is sample n's rim box in downscaled pixels of its input.
    pub(crate) fn loss_and_gradients(
        &self,
        batch: &Batch<'_>,
        targets: &[DetectorTarget],
        normaliser: f32,
        ws: &mut DetectorWorkspace,
        grads: &mut Detector,
    ) -> f64 {
        let (input, count, shape) = (batch.input, batch.count, batch.shape);
        grads.fast.reset(); // its layers are written below
        self.forward_into(input, count, shape, ws);
        let (gh, gw) = shape.grid;
        let cells = gh * gw;
        let p = count * cells;
        // d head, and the loss (focal loss on the heat map, smooth L1 on offset and size).
        let mut d_head = vec![0.0f32; HEAD_OUTPUTS * p];
        let mut loss = 0.0f64;
        for (n, target) in targets.iter().enumerate().take(count) {
            let heat = heat_target(target.as_ref(), gh, gw);
            for c in 0..cells {
                let i = n * cells + c;
                let z = ws.head[i];
                let (l, d) = focal(z, heat.values[c]);
                loss += f64::from(l);
                d_head[i] = d / normaliser;
            }
            if let Some(peak) = heat.peak {
                let i = n * cells + peak.cell;
                for (k, want) in peak.regression.iter().enumerate() {
                    let got = ws.head[(k + 1) * p + i];
                    let (l, d) = smooth_l1(got - want);
                    loss += f64::from(l);
                    d_head[(k + 1) * p + i] = d / normaliser;
                }
            }
        }
        let head = &self.layers[4];
        let g = &mut grads.layers[4];
        matmul(
            &mut g.weight,
            HEAD_OUTPUTS,
            head.inputs,
            p,
            View::rows(&d_head, p),
            View::transposed(&ws.t[3], p),
            true,
        );
        for (o, row) in d_head.chunks_exact(p).enumerate() {
            g.bias[o] += row.iter().sum::<f32>();
        }
        ws.d_t.resize(head.inputs * p, 0.0);
        matmul(
            &mut ws.d_t,
            head.inputs,
            p,
            HEAD_OUTPUTS,
            View::transposed(&head.weight, head.inputs),
            View::rows(&d_head, p),
            false,
        );
        ops::through_tanh(&mut ws.d_t, &ws.t[3]);
        let mut dz = std::mem::take(&mut ws.d_t);
        for i in (0..4).rev() {
            let conv = &self.layers[i];
            let (h, w) = shape.conv_in[i];
            let (oh, ow) = shape.conv_out[i];
            if i < 3 {
                ops::tanh_abs_pool_backward(
                    &ws.d_pooled[i],
                    &ws.t[i],
                    &ws.argmax[i],
                    conv.outputs * count,
                    oh,
                    ow,
                    &mut dz,
                );
            }
            let g = &mut grads.layers[i];
            let d_input = match i {
                0 => None,
                _ => Some(&mut ws.d_pooled[i - 1]),
            };
            ops::conv_layer_backward(
                &dz,
                conv.inputs,
                count,
                (h, w),
                3,
                &conv.weight,
                &ws.cols[i],
                (&mut g.weight, &mut g.bias),
                &mut ws.d_cols,
                d_input,
            );
        }
        ws.dz = dz;
        loss / f64::from(normaliser)
    }

    /// Write the detector into `dir` (`detector.json`, `model.safetensors`), atomically
    /// file by file.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let d = drogue_detect::Detector::new(Default::default()).unwrap();
    /// d.save(dir.path()).unwrap();
    /// assert_eq!(drogue_detect::Detector::load(dir.path()).unwrap(), d);
    /// ```
    pub fn save(&self, dir: &Path) -> Result<()> {
        save_weights(self, dir, None)?;
        drogue_data::write_json_atomic(&dir.join(DETECTOR_FILE), &self.config)?;
        Ok(())
    }

    /// Load a detector folder written by [`Detector::save`] (or by training).
    ///
    /// ```
    /// let err = drogue_detect::Detector::load(std::path::Path::new("no/such/folder")).unwrap_err();
    /// assert!(err.to_string().contains("detector.json"));
    /// ```
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(DETECTOR_FILE);
        let config: DetectorConfig = read_config(&path, "detector")?;
        config.validate().map_err(|e| NnError::Model {
            path: path.clone(),
            message: e.to_string(),
        })?;
        let mut detector = Self::new(config)?;
        load_weights(&mut detector, dir, DETECTOR_FILE)?;
        Ok(detector)
    }
}

/// Layer names are the checkpoint keys: `conv1.weight`, `conv1.bias`, …, `head.bias`.
///
/// ```
/// use drogue_nn::ParamSet;
/// let d = drogue_detect::Detector::new(Default::default()).unwrap();
/// assert_eq!(d.parameters()[0].0, "conv1.weight");
/// assert!(d.parameter_count() > 10_000);
/// ```
impl ParamSet for Detector {
    fn tensors(&self) -> Vec<Tensor<'_>> {
        self.layers
            .iter()
            .zip(LAYER_NAMES)
            .flat_map(|(l, name)| {
                [
                    Tensor {
                        name: format!("{name}.weight"),
                        shape: vec![l.outputs, l.inputs, l.kernel, l.kernel],
                        values: &l.weight,
                    },
                    Tensor {
                        name: format!("{name}.bias"),
                        shape: vec![l.outputs],
                        values: &l.bias,
                    },
                ]
            })
            .collect()
    }

    fn tensors_mut(&mut self) -> Vec<&mut [f32]> {
        self.fast.reset();
        self.layers
            .iter_mut()
            .flat_map(|l| [l.weight.as_mut_slice(), l.bias.as_mut_slice()])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::*;

    #[test]
    fn area_means_are_the_block_means_for_every_factor() {
        // Unrolled factors (2, 4, 8), the generic loop, the 32-bit sums (f > 257), and
        // white blocks (the largest sums).
        let frame = GrayImage::from_fn(613, 601, |x, y| {
            let v = (x * 37 + y * 91 + x * y % 7) % 300;
            image::Luma([v.min(255) as u8])
        });
        for factor in [1u32, 2, 3, 4, 5, 8, 9, 300] {
            let (out, w, h) = downscale_frame(&frame, factor);
            let f = factor as usize;
            assert_eq!((w, h), (613 / f, 601 / f));
            for (y, row) in out.chunks_exact(w).enumerate() {
                for (x, &got) in row.iter().enumerate() {
                    let mut sum = 0.0f64;
                    for yy in y * f..(y + 1) * f {
                        for xx in x * f..(x + 1) * f {
                            sum += f64::from(frame.get_pixel(xx as u32, yy as u32)[0]);
                        }
                    }
                    let want = sum / (255.0 * (f * f) as f64);
                    assert!((f64::from(got) - want).abs() < 1e-6, "f {f} ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn a_region_downscales_as_its_crop_and_is_clipped_to_the_frame() {
        let frame = GrayImage::from_fn(301, 203, |x, y| {
            image::Luma([((x * 31 + y * 17) % 256) as u8])
        });
        for (region, factor) in [
            ([17, 9, 150, 101], 4),
            ([0, 0, 301, 203], 3),
            ([290, 190, 64, 64], 2),
        ] {
            let crop =
                image::imageops::crop_imm(&frame, region[0], region[1], region[2], region[3])
                    .to_image();
            assert_eq!(
                downscale_region(&frame, region, factor),
                downscale_frame(&crop, factor),
                "{region:?}"
            );
        }
    }

    #[test]
    fn a_padded_input_gives_the_box_of_the_same_frame_padded_by_hand() {
        // For a frame constant over each 4 × 4 block, padding the downscaled frame by P
        // equals padding the frame by 4 P (edge blocks repeat either way), so the boxes
        // differ by exactly that offset.
        let frame = GrayImage::from_fn(320, 256, |x, y| {
            image::Luma([((x / 4 * 29 + y / 4 * 13) % 251) as u8])
        });
        let (p, f) = (6u32, 4u32);
        let padded = Detector::new(DetectorConfig {
            pad: p,
            ..Default::default()
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let plain = Detector::new(DetectorConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let big = GrayImage::from_fn(320 + 2 * p * f, 256 + 2 * p * f, |x, y| {
            let sx = x.saturating_sub(p * f).min(319);
            let sy = y.saturating_sub(p * f).min(255);
            *frame.get_pixel(sx, sy)
        });
        let mut ws = DetectorWorkspace::default();
        let a = padded
            .detect_input(&padded.input(&frame, f), &mut ws)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("no box"));
        let b = plain
            .detect_input(&plain.input(&big, f), &mut ws)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("no box"));
        let shift = f64::from(p * f);
        assert!(
            (b.bbox.x - shift - a.bbox.x).abs() < 1e-3
                && (b.bbox.y - shift - a.bbox.y).abs() < 1e-3,
            "{a:?} {b:?}"
        );
        assert!((a.bbox.width - b.bbox.width).abs() < 1e-3 && (a.score - b.score).abs() < 1e-6);
    }

    fn random_detector(channels: [usize; 4], seed: u64) -> Detector {
        let mut d = Detector::new(DetectorConfig {
            channels,
            seed,
            ..Default::default()
        })
        .unwrap_or_else(|e| panic!("{e}"));
        // Larger random biases so no unit sits at a tie of the max-pool.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 100);
        for l in &mut d.layers {
            for b in &mut l.bias {
                *b = rng.random_range(-0.5..0.5);
            }
        }
        d
    }

    /// The head's values for one input on `kernels`.
    fn head_on(
        det: &Detector,
        input: &DetectorInput,
        kernels: Kernels,
        ws: &mut DetectorWorkspace,
    ) -> Vec<f32> {
        let shape = Shape::of_input(input.rows, input.columns).unwrap_or_else(|| panic!("size"));
        det.forward_one(&input.planes, &shape, kernels, ws)
            .unwrap_or_else(|e| panic!("{e}"));
        let cells = shape.grid.0 * shape.grid.1;
        assert_eq!(ws.head.len(), HEAD_OUTPUTS * cells);
        ws.head.clone()
    }

    fn worst(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter()
            .zip(b)
            .map(|(x, y)| {
                assert!(x.is_finite() && y.is_finite());
                (x - y).abs()
            })
            .fold(0.0, f32::max)
    }

    fn random_input(rows: usize, columns: usize, seed: u64) -> DetectorInput {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let pixels: Vec<f32> = (0..4 * rows * columns)
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        DetectorInput::of_downscaled(&pixels, 2 * columns, 2 * rows, 4)
    }

    /// The fast paths this CPU runs against the training path on one input (both
    /// workspaces reused): the worst difference of any.
    fn compare(det: &Detector, input: &DetectorInput, fast: &mut DetectorWorkspace) -> f32 {
        let mut slow = DetectorWorkspace::default();
        let reference = head_on(det, input, Kernels::Portable, &mut slow);
        Kernels::simd_available()
            .into_iter()
            .map(|k| worst(&head_on(det, input, k, fast), &reference))
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_simd_paths_match_the_training_path_at_any_size() {
        if Kernels::simd_available().is_empty() {
            return;
        }
        // Space-to-depth (rows, columns): a 1280 × 960 frame, a 384 × 384 region, a 96 × 96
        // downscaled region, the smallest input, odd and rectangular ones either way.
        let sizes = [
            (120, 160),
            (48, 48),
            (38, 38),
            (39, 41),
            (61, 97),
            (77, 50),
            (45, 130),
            (101, 39),
        ];
        for (k, channels) in [[12, 24, 32, 32], [16, 32, 48, 48], [5, 17, 33, 7]]
            .into_iter()
            .enumerate()
        {
            let det = random_detector(channels, 5 + k as u64);
            // One workspace through every size, larger and smaller in turn.
            let mut ws = DetectorWorkspace::default();
            for (i, &(rows, columns)) in sizes.iter().enumerate() {
                let input = random_input(rows, columns, (10 * k + i) as u64);
                let d = compare(&det, &input, &mut ws);
                assert!(d < 1e-5, "{channels:?} {rows}×{columns}: {d}");
            }
        }
    }

    #[test]
    fn the_shipped_detector_matches_the_training_path_on_a_rendered_frame() {
        if Kernels::simd_available().is_empty() {
            return;
        }
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/detector");
        let det = Detector::load(&dir).unwrap_or_else(|e| panic!("{e}"));
        let scenario = drogue_synth::Scenario::preset("flight").unwrap_or_else(|e| panic!("{e}"));
        let options = drogue_synth::SampleOptions {
            framing: drogue_synth::Framing::FullFrame,
            supersampling: 1,
            ..Default::default()
        };
        let sample =
            drogue_synth::make_sample(&scenario, 3, 0, &options).unwrap_or_else(|e| panic!("{e}"));
        let frame = sample.image.to_luma8();
        let input = DetectorInput::of_frame(&frame, det.config().downscale);
        let mut ws = DetectorWorkspace::default();
        let d = compare(&det, &input, &mut ws);
        assert!(d < 1e-5, "full frame: {d}");
        // A 384 × 384 region of it, as the tracker looks.
        let region = image::imageops::crop_imm(&frame, 400, 300, 384, 384).to_image();
        let input = DetectorInput::of_frame(&region, det.config().downscale);
        let d = compare(&det, &input, &mut ws);
        assert!(d < 1e-5, "region: {d}");
        // detect and detect_input take the fast path and agree with the training path.
        let fast = det
            .detect(&frame, &mut ws)
            .unwrap_or_else(|e| panic!("{e}"));
        let input = DetectorInput::of_frame(&frame, det.config().downscale);
        let slow = det
            .detect_input_with(&input, Kernels::Portable, &mut DetectorWorkspace::default())
            .unwrap_or_else(|e| panic!("{e}"))
            .filter(|d| d.score >= det.config().score_threshold);
        assert!(det.fast.is_built());
        match (fast, slow) {
            (Some(a), Some(b)) => {
                assert!((a.score - b.score).abs() < 1e-5);
                assert!((a.bbox.centre().x - b.bbox.centre().x).abs() < 1e-2);
            }
            (None, None) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_changed_weight_drops_the_packed_detector() {
        let Some(&fast) = Kernels::simd_available().first() else {
            return;
        };
        let mut det = random_detector([12, 24, 32, 32], 9);
        let input = random_input(60, 80, 1);
        let mut ws = DetectorWorkspace::default();
        let before = head_on(&det, &input, fast, &mut ws);
        assert!(det.fast.is_built());
        let copy = det.clone();
        // What Adam does: every tensor through tensors_mut.
        for t in det.tensors_mut() {
            t.iter_mut().for_each(|v| *v *= 0.5);
        }
        assert!(!det.fast.is_built() && copy.fast.is_built());
        let after = head_on(&det, &input, fast, &mut ws);
        assert!(compare(&det, &input, &mut ws) < 1e-5);
        assert!(worst(&after, &before) > 1e-3);
        // The clone kept the old weights and their packing.
        assert!(worst(&head_on(&copy, &input, fast, &mut ws), &before) < 1e-6);
        // Loading weights drops it too.
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        copy.save(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        let loaded = Detector::load(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert!(worst(&head_on(&loaded, &input, fast, &mut ws), &before) < 1e-5);
    }

    #[test]
    fn the_portable_path_always_runs_and_simd_paths_are_refused_where_absent() {
        let det = random_detector([4, 4, 4, 4], 3);
        let input = random_input(40, 44, 2);
        let mut ws = DetectorWorkspace::default();
        assert!(
            det.detect_input_with(&input, Kernels::Portable, &mut ws)
                .is_ok()
        );
        for k in [Kernels::Avx512, Kernels::Avx2] {
            match det.detect_input_with(&input, k, &mut ws) {
                Ok(_) => assert!(k.is_available()),
                Err(e) => {
                    assert!(!k.is_available());
                    assert!(e.to_string().contains(k.requires()), "{e}");
                }
            }
        }
    }

    #[test]
    fn cell_centres_follow_the_layer_geometry() {
        // A single bright downscaled pixel moves the head's output only at cells whose
        // receptive field holds it; the field's centre is CELL·c + CELL_ORIGIN.
        let shape = Shape::of_input(60, 60).unwrap_or_else(|| panic!("shape"));
        assert_eq!(shape.grid, (3, 3));
        // Receptive field bounds in space-to-depth pixels, computed layer by layer.
        let mut lo = 0.0f64;
        let mut hi = 0.0f64;
        // conv4, pool3, conv3, pool2, conv2, pool1, conv1: a cell at 0 spans [lo, hi].
        for step in ["conv", "pool", "conv", "pool", "conv", "pool", "conv"] {
            match step {
                "conv" => hi += 2.0,
                _ => {
                    lo *= 2.0;
                    hi = 2.0 * hi + 1.0;
                }
            }
        }
        // Space to depth: pixel x covers downscaled pixels 2x and 2x + 1.
        let centre = (2.0 * lo + 2.0 * hi + 1.0) / 2.0;
        assert_eq!(centre, CELL_ORIGIN);
        assert_eq!(hi - lo + 1.0, 38.0);
    }

    #[test]
    fn downscale_averages_blocks_and_space_to_depth_interleaves() {
        let frame =
            GrayImage::from_fn(8, 8, |x, y| image::Luma([(x / 2 + 4 * (y / 2)) as u8 * 10]));
        let (pixels, w, h) = downscale_frame(&frame, 2);
        assert_eq!((w, h), (4, 4));
        assert!((pixels[5] - 50.0 / 255.0).abs() < 1e-6);
        let input = DetectorInput::of_downscaled(&pixels, w, h, 2);
        assert_eq!((input.rows, input.columns), (2, 2));
        // Channel 3 (dx = dy = 1) at (0, 0) is downscaled pixel (1, 1).
        assert!((input.planes[3 * 4] - pixels[5]).abs() < 1e-9);
    }

    #[test]
    fn box_coordinates_round_trip_through_the_downscale() {
        let b = BoundingBox::new(123.25, 456.5, 77.0, 31.0).unwrap_or_else(|e| panic!("{e}"));
        let d = box_to_downscaled(&b, 4);
        assert!((to_frame(d.x, 4) - b.x).abs() < 1e-12);
        assert!((d.width * 4.0 - b.width).abs() < 1e-12);
    }

    #[test]
    fn focal_and_smooth_l1_derivatives_match_finite_differences() {
        for &(z, y) in &[
            (0.3f32, 1.0f32),
            (-2.0, 1.0),
            (1.5, 0.2),
            (-0.7, 0.0),
            (4.0, 0.9),
        ] {
            let (_, d) = focal(z, y);
            let h = 1e-3;
            let numeric = (focal(z + h, y).0 - focal(z - h, y).0) / (2.0 * h);
            assert!(
                (d - numeric).abs() < 2e-3,
                "focal({z}, {y}): {d} vs {numeric}"
            );
        }
        for &e in &[0.05f32, -0.03, 0.5, -2.0] {
            let (_, d) = smooth_l1(e);
            let h = 1e-3;
            let numeric = (smooth_l1(e + h).0 - smooth_l1(e - h).0) / (2.0 * h);
            assert!((d - numeric).abs() < 1e-2);
        }
    }

    #[test]
    fn heat_target_peaks_at_the_centre_cell() {
        // Centre at downscaled (CELL·2 + origin + 4, CELL·1 + origin − 3): cell (1, 2).
        let (cx, cy) = (CELL * 2.0 + CELL_ORIGIN + 4.0, CELL + CELL_ORIGIN - 3.0);
        let b = BoundingBox::new(cx - 10.0, cy - 8.0, 20.0, 16.0).unwrap_or_else(|e| panic!("{e}"));
        let t = heat_target(Some(&b), 3, 5);
        let peak = t.peak.unwrap_or_else(|| panic!("no peak"));
        assert_eq!(peak.cell, 5 + 2);
        assert_eq!(t.values[peak.cell], 1.0);
        assert!(
            t.values
                .iter()
                .enumerate()
                .all(|(i, v)| i == peak.cell || *v < 1.0)
        );
        assert!((peak.regression[0] - 0.25).abs() < 1e-6);
        assert!((peak.regression[1] + 3.0 / 16.0).abs() < 1e-6);
        assert!((peak.regression[2] - (20.0f32 / 16.0).ln()).abs() < 1e-6);
        assert!(heat_target(None, 3, 5).values.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn gradients_match_finite_differences() {
        let det = random_detector([3, 4, 4, 3], 3);
        let (h, w) = (40, 44);
        let shape = Shape::of_input(h, w).unwrap_or_else(|| panic!("shape"));
        let count = 2;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let input: Vec<f32> = (0..4 * count * h * w)
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        // A drogue in sample 0 near the first cell's centre, none in sample 1.
        let b = BoundingBox::new(30.0, 28.0, 20.0, 18.0).unwrap_or_else(|e| panic!("{e}"));
        let targets = vec![Some(b), None];
        let mut ws = DetectorWorkspace::default();
        let mut grads = det.zeros_like();
        let loss = |d: &Detector, ws: &mut DetectorWorkspace| {
            let mut g = d.zeros_like();
            d.loss_and_gradients(
                &Batch {
                    input: &input,
                    count,
                    shape: &shape,
                },
                &targets,
                1.0,
                ws,
                &mut g,
            )
        };
        det.loss_and_gradients(
            &Batch {
                input: &input,
                count,
                shape: &shape,
            },
            &targets,
            1.0,
            &mut ws,
            &mut grads,
        );
        let analytic: Vec<Vec<f32>> = grads.parameters().iter().map(|(_, p)| p.to_vec()).collect();
        let mut checked = 0;
        for (t, values) in analytic.iter().enumerate() {
            for idx in [0, values.len() / 2, values.len() - 1] {
                let eps = 1e-3f32; // small: max-pool and |·| have kinks
                let mut plus = det.clone();
                plus.tensors_mut()[t][idx] += eps;
                let mut minus = det.clone();
                minus.tensors_mut()[t][idx] -= eps;
                let numeric =
                    (loss(&plus, &mut ws) - loss(&minus, &mut ws)) / (2.0 * f64::from(eps));
                let a = f64::from(values[idx]);
                assert!(
                    (a - numeric).abs() <= 2e-3 + 2e-2 * numeric.abs(),
                    "tensor {t} index {idx}: analytic {a} numeric {numeric}"
                );
                checked += 1;
            }
        }
        assert_eq!(checked, 30);
    }

    #[test]
    fn save_and_load_round_trip_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let det = random_detector([4, 4, 4, 4], 5);
        det.save(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            Detector::load(dir.path()).unwrap_or_else(|e| panic!("{e}")),
            det
        );
        let weights = dir.path().join(drogue_nn::WEIGHTS_FILE);
        std::fs::write(&weights, b"garbage").unwrap_or_else(|e| panic!("{e}"));
        let err = Detector::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("model.safetensors") && err.contains("safetensors"),
            "{err}"
        );
        std::fs::write(dir.path().join(DETECTOR_FILE), "{\"downscale\": 4}")
            .unwrap_or_else(|e| panic!("{e}"));
        let err = Detector::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains("detector.json"), "{err}");
    }

    #[test]
    fn peak_cells_are_the_best_then_local_maxima_in_order() {
        // A 5-wide, 4-high map: the best cell 7 (logit 3), its shoulder 8 (2.5, not a
        // peak), a peak at 17 (2), cell 4 (1: beside 8, so not a peak), two equal cells
        // 0 and 1 (1 is also beside 7; of a tie only the earlier counts), the rest -2.
        let mut logits = vec![-2.0f32; 20];
        logits[7] = 3.0;
        logits[8] = 2.5;
        logits[17] = 2.0;
        logits[4] = 1.0;
        logits[0] = 0.5;
        logits[1] = 0.5;
        assert_eq!(
            peak_cells(&logits, 5, 10, f32::NEG_INFINITY),
            vec![7, 17, 0]
        );
        assert_eq!(peak_cells(&logits, 5, 2, f32::NEG_INFINITY), vec![7, 17]);
        assert_eq!(peak_cells(&logits, 5, 1, f32::NEG_INFINITY), vec![7]);
        // The least logit leaves out the lower peaks, never the best.
        assert_eq!(peak_cells(&logits, 5, 10, 1.0), vec![7, 17]);
        assert_eq!(peak_cells(&logits, 5, 10, 5.0), vec![7]);
        assert!((logit(sigmoid(0.7)) - 0.7).abs() < 1e-5);
        assert_eq!(logit(0.0), f32::NEG_INFINITY);
    }

    #[test]
    fn detect_decodes_the_best_cell_into_frame_pixels() {
        // Force the head: a constant logit map except one cell, zero offsets, log size 0.
        let mut det = random_detector([4, 4, 4, 4], 7);
        let head = &mut det.layers[4];
        head.weight.fill(0.0);
        head.bias = vec![2.0, 0.0, 0.0, 0.0, 0.0];
        let input = DetectorInput::of_downscaled(&vec![0.5; 160 * 120], 160, 120, 4);
        let mut ws = DetectorWorkspace::default();
        let found = det
            .detect_input(&input, &mut ws)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("nothing"));
        // All cells tie: the first wins; a 16 × 16 downscaled box centred at (37.5, 37.5).
        assert!((found.score - sigmoid(2.0)).abs() < 1e-6);
        let c = found.bbox.centre();
        assert!((c.x - to_frame(CELL_ORIGIN, 4)).abs() < 1e-9);
        assert!((found.bbox.width - 64.0).abs() < 1e-9);
    }
}
