//! The simulated two-robot platform of section VI-B (equations 18–19).
//!
//! Robot 1 holds the 1/3-scale drogue, robot 2 holds the camera on its flange. The
//! controllers report the drogue's pose in robot 1's base (`R1_T_D`) and the flange's pose
//! in robot 2's base (`R2_T_F2`); hand-eye calibration gives the camera in the flange
//! (`F2_T_C`), and the two bases are related by `R2_T_R1`. The reference position of the
//! drogue in the camera frame is then (equations 18–19)
//!
//! ```text
//! C_Õ = C_T_R1 · R1_Õ,   C_T_R1 = (F2_T_C)⁻¹ · (R2_T_F2)⁻¹ · R2_T_R1
//! ```
//!
//! where `A_T_B` maps B-frame coordinates to A-frame coordinates. The images are rendered
//! with the *true* hand-eye transform; the reference uses the *calibrated* one, which
//! differs by a configurable perturbation, as a real calibration does. So the reference
//! carries the bench's own error, and the exact truth is stored beside it.
//!
//! The sequence has, by default, the paper's 67 measurements: head-on views at 0.8–3 m,
//! posture changes (tilt 10–30°), strong tilt with self-occlusion of the hub (35–45°), and
//! illumination changes (dim, bright and side lamp light), in that order.

use drogue_geometry::nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};
use rand::{Rng, RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::hash::hash;
use crate::presets::{Conditions, NOISE_STREAM, Scenario};

/// Keys of the bench's and the sequence's random streams.
const BENCH_STREAM: u64 = 0x0062_656e_6368;
const SEQUENCE_STREAM: u64 = 0x706c_6174;
use crate::scene::Scene;

/// A rigid transform `A_T_B`: `p_A = rotation · p_B + translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rotation.
    pub rotation: Matrix3<f64>,
    /// Translation, metres.
    pub translation: Vector3<f64>,
}

impl Rigid {
    /// From a rotation and a translation.
    ///
    /// ```
    /// use drogue_synth::Rigid;
    /// use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// let t = Rigid::new(Matrix3::identity(), Vector3::new(1.0, 0.0, 0.0));
    /// assert_eq!(t.apply(&Vector3::zeros()).x, 1.0);
    /// ```
    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// Apply to a point.
    ///
    /// ```
    /// # use drogue_synth::Rigid; use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// assert_eq!(Rigid::new(-Matrix3::identity(), Vector3::zeros()).apply(&Vector3::x()).x, -1.0);
    /// ```
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The composition `self · other` (apply `other` first).
    ///
    /// ```
    /// # use drogue_synth::Rigid; use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// let a = Rigid::new(Matrix3::identity(), Vector3::x());
    /// assert_eq!(a.then_after(&a).translation.x, 2.0);
    /// ```
    pub fn then_after(&self, other: &Rigid) -> Rigid {
        Rigid::new(
            self.rotation * other.rotation,
            self.rotation * other.translation + self.translation,
        )
    }

    /// The inverse `B_T_A`.
    ///
    /// ```
    /// # use drogue_synth::Rigid; use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// let a = Rigid::new(Matrix3::identity(), Vector3::new(1.0, 2.0, 3.0));
    /// assert!(a.then_after(&a.inverse()).translation.norm() < 1e-15);
    /// ```
    pub fn inverse(&self) -> Rigid {
        let rt = self.rotation.transpose();
        Rigid::new(rt, -(rt * self.translation))
    }

    /// As a homogeneous 4×4 matrix, row-major (for files).
    ///
    /// ```
    /// # use drogue_synth::Rigid; use drogue_geometry::nalgebra::{Matrix3, Vector3};
    /// let m = Rigid::new(Matrix3::identity(), Vector3::new(1.0, 2.0, 3.0)).matrix();
    /// assert_eq!(m[0][3], 1.0);
    /// assert_eq!(m[3], [0.0, 0.0, 0.0, 1.0]);
    /// ```
    pub fn matrix(&self) -> [[f64; 4]; 4] {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        [0, 1, 2, 3].map(|r| [0, 1, 2, 3].map(|c| m[(r, c)]))
    }
}

/// The hand-eye calibration's error: a rotation of `rotation_deg` about a random axis and a
/// translation of `translation_mm` in a random direction, drawn from the run's seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandEyeError {
    /// Rotation error, degrees.
    pub rotation_deg: f64,
    /// Translation error, millimetres.
    pub translation_mm: f64,
}

impl Default for HandEyeError {
    /// 0.2° and 1 mm: a good but not perfect calibration.
    fn default() -> Self {
        Self {
            rotation_deg: 0.2,
            translation_mm: 1.0,
        }
    }
}

/// The platform's fixed transforms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bench {
    /// `R2_T_R1`: robot 1's base in robot 2's base.
    pub base2_from_base1: Rigid,
    /// The true `F2_T_C` (camera in flange), used to render.
    pub flange_from_camera: Rigid,
    /// The calibrated `F2_T_C`, used for the reference.
    pub flange_from_camera_calibrated: Rigid,
}

/// What the bench records for one measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlatformRecord {
    /// Measurement number, 1-based as in the paper's figures.
    pub measurement: u64,
    /// What the measurement shows: `head-on`, `tilted`, `self-occluded` or
    /// `illumination-changed`.
    pub kind: String,
    /// The reference position of the drogue in the camera frame (equations 18–19, with the
    /// calibrated hand-eye transform), metres.
    pub reference_position: [f64; 3],
    /// `R1_T_D` from robot 1's controller.
    pub base1_from_drogue: [[f64; 4]; 4],
    /// `R2_T_F2` from robot 2's controller.
    pub base2_from_flange: [[f64; 4]; 4],
    /// The calibrated hand-eye transform `F2_T_C`.
    pub flange_from_camera: [[f64; 4]; 4],
    /// `R2_T_R1`.
    pub base2_from_base1: [[f64; 4]; 4],
}

fn rotation_about(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle).into_inner()
}

fn random_unit<R: Rng>(rng: &mut R) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

impl Bench {
    /// The bench of a run: robots 3.5 m apart facing each other, the camera 8 cm in front of
    /// the flange, and the calibration error drawn from `seed`.
    ///
    /// ```
    /// let b = drogue_synth::Bench::new(1, &drogue_synth::HandEyeError::default());
    /// let d = (b.flange_from_camera.translation - b.flange_from_camera_calibrated.translation).norm();
    /// assert!(d > 0.0 && d < 0.002); // about 1 mm
    /// assert_ne!(b.flange_from_camera.rotation, b.flange_from_camera_calibrated.rotation);
    /// ```
    pub fn new(seed: u64, error: &HandEyeError) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(hash(&[seed, BENCH_STREAM]));
        // Base 1 faces base 2 across the lab: rotated 180° about the vertical (−Y... here Z up
        // in base frames), 3.5 m away.
        let base2_from_base1 = Rigid::new(
            rotation_about(Vector3::z(), std::f64::consts::PI),
            Vector3::new(3.5, 0.1, 0.0),
        );
        let flange_from_camera = Rigid::new(
            rotation_about(Vector3::new(0.3, -0.2, 1.0), 0.05),
            Vector3::new(0.012, -0.03, 0.08),
        );
        let perturbation = Rigid::new(
            rotation_about(random_unit(&mut rng), error.rotation_deg.to_radians()),
            random_unit(&mut rng) * (error.translation_mm * 1e-3),
        );
        Self {
            base2_from_base1,
            flange_from_camera,
            flange_from_camera_calibrated: perturbation.then_after(&flange_from_camera),
        }
    }

    /// From a drogue pose in the camera frame (`C_T_D`) and the camera's pose in base 2
    /// (`R2_T_C`), what the two controllers report and the reference position.
    fn record(
        &self,
        measurement: u64,
        kind: &str,
        camera_from_drogue: &Rigid,
        base2_from_camera: &Rigid,
    ) -> PlatformRecord {
        let base2_from_flange = base2_from_camera.then_after(&self.flange_from_camera.inverse());
        let base1_from_drogue = self
            .base2_from_base1
            .inverse()
            .then_after(&base2_from_camera.then_after(camera_from_drogue));
        // Equations 18–19 with the calibrated hand-eye transform.
        let camera_from_base1 = self
            .flange_from_camera_calibrated
            .inverse()
            .then_after(&base2_from_flange.inverse())
            .then_after(&self.base2_from_base1);
        let reference = camera_from_base1.apply(&base1_from_drogue.apply(&Vector3::zeros()));
        PlatformRecord {
            measurement,
            kind: kind.to_string(),
            reference_position: reference.into(),
            base1_from_drogue: base1_from_drogue.matrix(),
            base2_from_flange: base2_from_flange.matrix(),
            flange_from_camera: self.flange_from_camera_calibrated.matrix(),
            base2_from_base1: self.base2_from_base1.matrix(),
        }
    }
}

/// Which part of the sequence measurement `k` of `n` belongs to.
fn kind_of(k: u64, n: u64) -> &'static str {
    let f = k as f64 / n as f64;
    if f < 0.15 {
        "head-on"
    } else if f < 0.45 {
        "tilted"
    } else if f < 0.7 {
        "self-occluded"
    } else {
        "illumination-changed"
    }
}

/// Measurement `k` (0-based) of an `n`-measurement platform sequence with `seed`: the scene
/// (drawn from `scenario`, whose appearance and room stay the same for the whole sequence)
/// and the bench's record.
///
/// ```
/// use drogue_synth::{platform_measurement, HandEyeError, Scenario};
/// let s = Scenario::preset("platform").unwrap();
/// let (scene, _, record) = platform_measurement(&s, 1, 0, 67, &HandEyeError::default()).unwrap();
/// assert_eq!(record.kind, "head-on");
/// let reference = drogue_geometry::nalgebra::Vector3::from(record.reference_position);
/// // The calibration error moves the reference by about a millimetre, not more.
/// assert!((reference - scene.position).norm() < 0.02);
/// ```
pub fn platform_measurement(
    scenario: &Scenario,
    seed: u64,
    k: u64,
    n: u64,
    error: &HandEyeError,
) -> Result<(Scene, Conditions, PlatformRecord)> {
    if n == 0 || k >= n {
        return Err(SynthError::Invalid(format!(
            "measurement {k} of a {n}-measurement sequence"
        )));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(hash(&[seed, k, SEQUENCE_STREAM]));
    let kind = kind_of(k, n);
    let [d0, d1] = scenario.distance;
    let mut frac = |a: f64, b: f64| rng.random_range(a..b);
    let (distance, tilt_deg) = match kind {
        "head-on" => {
            let steps = (0.15 * n as f64).ceil().max(1.0);
            (
                d0 + (d1 - d0) * (k as f64 / (steps - 1.0).max(1.0)).min(1.0),
                frac(0.0, 1.0),
            )
        }
        "tilted" => (frac(d0, d1), frac(10.0, 30.0)),
        "self-occluded" => (frac(d0, 0.6 * (d0 + d1)), frac(35.0, 45.0)),
        _ => (frac(d0, d1), frac(0.0, 25.0)),
    };
    // The drogue near the image centre (the robots aim at each other), at any azimuth.
    let lateral = Vector3::new(frac(-0.12, 0.12), frac(-0.09, 0.09), 1.0).normalize();
    let position = lateral * distance;
    let azimuth = frac(0.0, std::f64::consts::TAU);
    let toward = -lateral;
    let helper = if toward.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = helper.cross(&toward).normalize();
    let e2 = toward.cross(&e1);
    let t = tilt_deg.to_radians();
    let axis = toward * t.cos() + (e1 * azimuth.cos() + e2 * azimuth.sin()) * t.sin();

    // One drogue and one lab for the whole sequence: the scene is drawn from stream 0.
    let (mut scene, mut conditions) = scenario.sample_at(seed, 0, Some((position, axis)))?;
    scene.noise_seed = hash(&[seed, k, NOISE_STREAM]);
    if kind == "illumination-changed" {
        match k % 3 {
            0 => {
                scene.lighting.exposure *= frac(0.2, 0.4) as f32;
                conditions.low_light = true;
            }
            1 => {
                scene.lighting.exposure *= frac(1.3, 1.8) as f32;
                conditions.glare = true;
            }
            _ => {
                scene.lighting.sun_direction = Vector3::new(
                    frac(0.7, 1.0) * if k % 2 == 0 { 1.0 } else { -1.0 },
                    frac(-0.3, 0.3),
                    -0.3,
                )
                .normalize();
                scene.lighting.sun *= 1.5;
                scene.lighting.ambient *= 0.5;
            }
        }
    }

    // The camera's pose in base 2: on an arc in front of robot 2, looking along +X of base 2
    // with the camera's Y down (base Z up).
    let bench = Bench::new(seed, error);
    let look = Matrix3::from_columns(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    let wobble_axis = random_unit(&mut rng);
    let mut frac = |a: f64, b: f64| rng.random_range(a..b);
    let wobble = rotation_about(wobble_axis, frac(0.0, 0.08));
    let base2_from_camera = Rigid::new(
        wobble * look,
        Vector3::new(frac(0.4, 0.7), frac(-0.2, 0.2), frac(0.9, 1.3)),
    );
    let camera_from_drogue = Rigid::new(scene.drogue_rotation(), scene.position);
    let record = bench.record(k + 1, kind, &camera_from_drogue, &base2_from_camera);
    Ok((scene, conditions, record))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chain_recovers_the_truth_with_a_perfect_calibration() {
        let s = Scenario::preset("platform").unwrap();
        let exact = HandEyeError {
            rotation_deg: 0.0,
            translation_mm: 0.0,
        };
        for k in [0, 20, 40, 60] {
            let (scene, _, record) = platform_measurement(&s, 4, k, 67, &exact).unwrap();
            let reference = Vector3::from(record.reference_position);
            assert!(
                (reference - scene.position).norm() < 1e-12,
                "{k}: {reference:?} vs {:?}",
                scene.position
            );
        }
        // With the default calibration error the reference moves by about 1 mm + 0.2° × range.
        let (scene, _, record) =
            platform_measurement(&s, 4, 30, 67, &HandEyeError::default()).unwrap();
        let d = (Vector3::from(record.reference_position) - scene.position).norm();
        assert!(d > 1e-4 && d < 0.001 + 0.2f64.to_radians() * 3.5, "{d}");
    }

    #[test]
    fn the_sequence_covers_the_papers_conditions() {
        let s = Scenario::preset("platform").unwrap();
        let mut kinds = std::collections::BTreeMap::new();
        for k in 0..67 {
            let (_, c, r) = platform_measurement(&s, 1, k, 67, &HandEyeError::default()).unwrap();
            *kinds.entry(r.kind.clone()).or_insert(0) += 1;
            if r.kind == "self-occluded" {
                assert!(c.tilt_deg >= 35.0);
            }
            if r.kind == "head-on" {
                assert!(c.tilt_deg < 1.0 + 1e-9);
            }
        }
        assert_eq!(kinds.values().sum::<i32>(), 67);
        assert_eq!(kinds.len(), 4, "{kinds:?}");
    }
}
