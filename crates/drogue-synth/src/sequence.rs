//! Approach sequences (issue 7): the receiver closing in on the drogue as a time series.
//!
//! Frame `k` of a sequence is seen at `t = k / fps` seconds. The drogue's hub (camera
//! frame, DESIGN §2) is the sum of three motions:
//!
//! * **the approach** (`nominal`): the depth falls from `start_distance` to `end_distance`
//!   (contact) along an exponential closing profile — fast far away, slow near contact —
//!   and the lateral/vertical offset of the drogue from the optical axis goes from
//!   `start_offset` to `end_offset` along the same profile (the pilot lines up);
//! * **the turbulence swing**: per direction (camera X lateral, Y vertical), a sum of
//!   `swing_components` sinusoids with periods drawn in `swing_period`, random phases and
//!   weights whose amplitudes add up to `swing_lateral` / `swing_vertical` (so the swing
//!   never exceeds them);
//! * **the bow wave** (section I): in the last seconds the receiver's bow wave pushes the
//!   drogue sideways by a drawn distance in a drawn direction, and away by `push`, over
//!   `duration` seconds (a smootherstep: a quick jump with no kink), and holds it there.
//!
//! The axis faces the receiver (−Z) tilted down by `rest_tilt` (the hose rises ahead to
//! the tanker; the direction drawn within 30° of straight down), and wobbles
//! with the swing as if the drogue hung from a pivot `wobble_length` ahead of it on the
//! hose: a displacement δ from the nominal path turns the axis by `atan(δ / wobble_length)`
//! towards δ. A retractable **probe** fixed to the receiver (`probe`) extends from below
//! the view towards the contact point in the last seconds. Motion blur, when `shutter` is
//! given, is the hub's image motion during the exposure.
//!
//! Everything else — the drogue's look, light, sky, tanker or room, sensor — is drawn once
//! per sequence from the scenario (sample 0 of the seed) and kept: the tanker moves with
//! the approach (it flies ahead of the drogue), the room's wall and robot links with the
//! drogue. Only the per-pixel noise differs per frame. The exact truth is recomputed per
//! frame from the scene, as for every other dataset.

use std::f64::consts::{PI, TAU};

use drogue_geometry::nalgebra::Vector3;
use drogue_geometry::{Camera, DroguePose};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use serde_json::{Value, json};

use crate::dataset::{DatasetSummary, Existing, FrameInfo, SPEC_FILE, write_samples};
use crate::error::{Result, SynthError};
use crate::hash::hash;
use crate::presets::{Conditions, NOISE_STREAM, Scenario};
use crate::sample::{Sample, SampleOptions, render_sample};
use crate::scene::{Background, Cylinder, Scene};

/// Key of a sequence's trajectory stream.
const TRAJECTORY_STREAM: u64 = 0x7365_7175_656e_6365;

/// The receiver's bow wave pushing the drogue near contact (section I).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BowWave {
    /// When the push starts, seconds before the last frame (drawn uniformly; clamped to the
    /// start of a shorter sequence).
    pub onset_before_end: [f64; 2],
    /// How long the push takes, seconds (a smootherstep from 0 to the full displacement).
    pub duration: f64,
    /// Sideways displacement (in the image plane), metres (drawn uniformly).
    pub sideways: [f64; 2],
    /// Direction of the sideways displacement in the image plane, degrees from camera +X
    /// towards +Y (−90° is straight up), drawn uniformly.
    pub direction: [f64; 2],
    /// Displacement away from the receiver (along +Z), metres.
    pub push: f64,
}

/// The receiver's retractable probe, fixed to the receiver (so to the camera).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeSpec {
    /// The probe's root in the camera frame, metres (below the view: it enters from the
    /// lower border as it extends).
    pub base: [f64; 3],
    /// The probe starts extending this long before the last frame, seconds (clamped to the
    /// start of a shorter sequence).
    pub extend_before_end: f64,
    /// Time to full extension, seconds (smootherstep).
    pub extend_duration: f64,
    /// At full extension the tip is this fraction of the way from the root to the contact
    /// point (the nominal end position of the hub).
    pub reach: f64,
    /// Radius, metres.
    pub radius: f64,
}

/// An approach sequence's settings. Lengths in metres (camera frame, DESIGN §2), times in
/// seconds, angles in degrees; every `[min, max]` range is drawn once per sequence from
/// the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceSpec {
    /// Name (`flight`, `hard`, `platform` or your own).
    pub name: String,
    /// What the sequence shows.
    pub description: String,
    /// Frames per second; frame k is at `k / fps` seconds.
    pub fps: f64,
    /// Number of frames.
    pub frames: u64,
    /// Depth (Z) of the hub's nominal position at the first frame.
    pub start_distance: f64,
    /// Depth of the hub's nominal position at the last frame (contact).
    pub end_distance: f64,
    /// Closing profile: the remaining distance falls as `(e^{−k s} − e^{−k}) / (1 − e^{−k})`
    /// of the whole over the sequence's fraction s; k = 0 is a constant speed, a larger k
    /// closes faster far away and slower near contact (k = 2: 7.4× slower at the end).
    pub closing_sharpness: f64,
    /// The hub's nominal (X, Y) offset from the optical axis at the first frame.
    pub start_offset: [f64; 2],
    /// The hub's nominal (X, Y) offset at the last frame.
    pub end_offset: [f64; 2],
    /// Largest lateral (X) swing: the components' amplitudes add up to it.
    pub swing_lateral: f64,
    /// Largest vertical (Y) swing.
    pub swing_vertical: f64,
    /// Number of sinusoids per direction.
    pub swing_components: u32,
    /// Range of the sinusoids' periods, seconds.
    pub swing_period: [f64; 2],
    /// Angle of the drogue's axis from −Z at rest, tilted down (the hose rising ahead; the
    /// direction drawn within 30° of +Y), degrees.
    pub rest_tilt: f64,
    /// The axis turns by `atan(δ / wobble_length)` towards a displacement δ from the
    /// nominal path (a pivot this far ahead on the hose), metres.
    pub wobble_length: f64,
    /// The bow wave's push near contact, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bow_wave: Option<BowWave>,
    /// The probe entering the view, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probe: Option<ProbeSpec>,
    /// Exposure time, seconds: motion blur is the hub's image motion during it (replacing
    /// the scenario's drawn blur); none keeps the scenario's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shutter: Option<f64>,
}

impl Default for SequenceSpec {
    /// The `flight` sequence.
    fn default() -> Self {
        Self {
            name: "flight".into(),
            description: "An approach in flight: 10 s at 30 fps, the full-size drogue from 30 m to \
                contact at 3 m (fast far away, slow near), swinging up to 0.45 m sideways and 0.3 m \
                vertically with periods of 1–4 s, pushed 0.2–0.4 m up or sideways by the bow wave in \
                the last 1.5–2 s, the probe extending into view from below in the last 2.5 s; the rim \
                stays inside the 1280×960 frame."
                .into(),
            fps: 30.0,
            frames: 300,
            start_distance: 30.0,
            end_distance: 3.0,
            closing_sharpness: 2.0,
            start_offset: [1.2, -0.8],
            end_offset: [0.0, 0.0],
            swing_lateral: 0.45,
            swing_vertical: 0.3,
            swing_components: 3,
            swing_period: [1.0, 4.0],
            rest_tilt: 6.0,
            wobble_length: 1.5,
            bow_wave: Some(BowWave {
                onset_before_end: [1.5, 2.0],
                duration: 0.3,
                sideways: [0.2, 0.4],
                direction: [-150.0, -30.0],
                push: 0.1,
            }),
            probe: Some(ProbeSpec {
                base: [0.15, 0.5, 0.6],
                extend_before_end: 2.5,
                extend_duration: 1.5,
                reach: 0.9,
                radius: 0.05,
            }),
            shutter: Some(0.002),
        }
    }
}

fn invalid(field: &str, message: String) -> SynthError {
    SynthError::Invalid(format!("sequence field `{field}`: {message}"))
}

fn check_positive(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        return Err(invalid(field, format!("{v} must be finite and > 0")));
    }
    Ok(())
}

fn check_non_negative(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(invalid(field, format!("{v} must be finite and ≥ 0")));
    }
    Ok(())
}

fn check_range(field: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<()> {
    if !(r[0].is_finite() && r[1].is_finite()) || r[0] > r[1] || r[0] < lo || r[1] > hi {
        return Err(invalid(
            field,
            format!(
                "[{}, {}] must be finite with min ≤ max within [{lo}, {hi}]",
                r[0], r[1]
            ),
        ));
    }
    Ok(())
}

fn check_finite(field: &str, values: &[f64]) -> Result<()> {
    if values.iter().any(|v| !v.is_finite()) {
        return Err(invalid(field, format!("{values:?} must be finite")));
    }
    Ok(())
}

fn draw(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// Smootherstep of x clamped to [0, 1]: zero slope and curvature at both ends.
fn smootherstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (6.0 * x - 15.0) + 10.0)
}

impl SequenceSpec {
    /// Names of the built-in sequence presets (one per scenario preset).
    ///
    /// ```
    /// assert_eq!(drogue_synth::SequenceSpec::preset_names(), ["flight", "platform", "hard", "docking"]);
    /// ```
    pub fn preset_names() -> [&'static str; 4] {
        ["flight", "platform", "hard", "docking"]
    }

    /// A built-in sequence by name: `flight` (the default), `hard` (a longer, rougher
    /// approach whose rim may leave the frame near contact), `platform` (robot 2
    /// approaching the 1/3-scale drogue that robot 1 swings, indoors) or `docking` (the
    /// last metres, the rim leaving the frame near contact).
    ///
    /// ```
    /// use drogue_synth::SequenceSpec;
    /// let s = SequenceSpec::preset("flight").unwrap();
    /// assert_eq!((s.fps, s.frames), (30.0, 300));
    /// assert!(SequenceSpec::preset("night").unwrap_err().to_string().contains("flight, platform, hard, docking"));
    /// ```
    pub fn preset(name: &str) -> Result<Self> {
        let flight = Self::default();
        match name {
            "flight" => Ok(flight),
            "hard" => Ok(Self {
                name: "hard".into(),
                description: "A rough approach: 12 s at 30 fps from 40 m to 3 m, swinging up to 0.6 m \
                    sideways and 0.4 m vertically with periods of 0.8–3 s, tilted 20° at rest, a strong \
                    bow wave (0.3–0.5 m in 0.25 s) in the last 1.5–2.5 s, the probe reaching close to \
                    the hub, a 4 ms exposure; near contact the rim may leave the frame."
                    .into(),
                frames: 360,
                start_distance: 40.0,
                start_offset: [2.0, -1.5],
                swing_lateral: 0.6,
                swing_vertical: 0.4,
                swing_period: [0.8, 3.0],
                rest_tilt: 20.0,
                bow_wave: Some(BowWave {
                    onset_before_end: [1.5, 2.5],
                    duration: 0.25,
                    sideways: [0.3, 0.5],
                    direction: [-170.0, -10.0],
                    push: 0.15,
                }),
                probe: Some(ProbeSpec {
                    base: [0.15, 0.5, 0.6],
                    extend_before_end: 3.0,
                    extend_duration: 1.5,
                    reach: 0.95,
                    radius: 0.05,
                }),
                shutter: Some(0.004),
                ..flight
            }),
            "platform" => Ok(Self {
                name: "platform".into(),
                description: "The bench's approach (section VI-B): 8 s at 30 fps, the camera on robot 2 \
                    closing from 3 m to 0.8 m on the 1/3-scale drogue, which robot 1 swings by up to \
                    0.1 m sideways and 0.07 m vertically (periods 2–5 s) and jolts by 0.05–0.1 m in the \
                    last 1.5–2 s (an emulated bow wave); no probe; the rim stays inside the frame."
                    .into(),
                frames: 240,
                start_distance: 3.0,
                end_distance: 0.8,
                closing_sharpness: 1.5,
                start_offset: [0.15, -0.1],
                swing_lateral: 0.1,
                swing_vertical: 0.07,
                swing_period: [2.0, 5.0],
                rest_tilt: 5.0,
                wobble_length: 0.5,
                bow_wave: Some(BowWave {
                    onset_before_end: [1.5, 2.0],
                    duration: 0.3,
                    sideways: [0.05, 0.1],
                    direction: [-150.0, -30.0],
                    push: 0.03,
                }),
                probe: None,
                shutter: Some(0.002),
                ..flight
            }),
            "docking" => Ok(Self {
                name: "docking".into(),
                description: "The last metres: 6 s at 30 fps, the full-size drogue from 8 m to contact \
                    at 1 m (fast far away, slow near), swinging up to 0.25 m sideways and 0.15 m \
                    vertically with periods of 1–3 s, pushed 0.1–0.2 m by the bow wave in the last \
                    1–1.5 s, the probe in view from the start and reaching close to the hub; near \
                    contact the rim leaves the 1280×960 frame."
                    .into(),
                frames: 180,
                start_distance: 8.0,
                end_distance: 1.0,
                start_offset: [0.4, -0.25],
                end_offset: [0.0, 0.05],
                swing_lateral: 0.25,
                swing_vertical: 0.15,
                swing_period: [1.0, 3.0],
                wobble_length: 1.0,
                bow_wave: Some(BowWave {
                    onset_before_end: [1.0, 1.5],
                    duration: 0.3,
                    sideways: [0.1, 0.2],
                    direction: [-150.0, -30.0],
                    push: 0.05,
                }),
                probe: Some(ProbeSpec {
                    base: [0.15, 0.5, 0.6],
                    extend_before_end: 6.0,
                    extend_duration: 1.0,
                    reach: 0.95,
                    radius: 0.05,
                }),
                ..flight
            }),
            other => Err(SynthError::Invalid(format!(
                "unknown sequence preset `{other}` (expected one of: {})",
                Self::preset_names().join(", ")
            ))),
        }
    }

    /// The time from the first to the last frame, seconds: `(frames − 1) / fps`.
    ///
    /// ```
    /// assert!((drogue_synth::SequenceSpec::default().duration() - 299.0 / 30.0).abs() < 1e-12);
    /// ```
    pub fn duration(&self) -> f64 {
        self.frames.saturating_sub(1) as f64 / self.fps
    }

    /// Check every field; errors name the field.
    ///
    /// ```
    /// let mut s = drogue_synth::SequenceSpec::default();
    /// assert!(s.validate().is_ok());
    /// s.fps = 0.0;
    /// assert!(s.validate().unwrap_err().to_string().contains("field `fps`"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        check_positive("fps", self.fps)?;
        if self.fps > 10_000.0 {
            return Err(invalid(
                "fps",
                format!("{} must be at most 10000", self.fps),
            ));
        }
        if self.frames == 0 || self.frames > 10_000_000 {
            return Err(invalid(
                "frames",
                format!("{} must be within 1–10000000", self.frames),
            ));
        }
        check_positive("start_distance", self.start_distance)?;
        check_positive("end_distance", self.end_distance)?;
        if !(self.closing_sharpness.is_finite() && (0.0..=50.0).contains(&self.closing_sharpness)) {
            return Err(invalid(
                "closing_sharpness",
                format!("{} must be within 0–50", self.closing_sharpness),
            ));
        }
        check_finite("start_offset", &self.start_offset)?;
        check_finite("end_offset", &self.end_offset)?;
        check_non_negative("swing_lateral", self.swing_lateral)?;
        check_non_negative("swing_vertical", self.swing_vertical)?;
        if !(1..=16).contains(&self.swing_components) {
            return Err(invalid(
                "swing_components",
                format!("{} must be within 1–16", self.swing_components),
            ));
        }
        check_range("swing_period", self.swing_period, 1e-3, 1e4)?;
        if !(self.rest_tilt.is_finite() && (0.0..80.0).contains(&self.rest_tilt)) {
            return Err(invalid(
                "rest_tilt",
                format!("{} must be within [0, 80) degrees", self.rest_tilt),
            ));
        }
        check_positive("wobble_length", self.wobble_length)?;
        if let Some(b) = &self.bow_wave {
            check_range("bow_wave.onset_before_end", b.onset_before_end, 0.0, 1e6)?;
            check_positive("bow_wave.duration", b.duration)?;
            check_range("bow_wave.sideways", b.sideways, 0.0, 1e3)?;
            check_range("bow_wave.direction", b.direction, -360.0, 360.0)?;
            check_finite("bow_wave.push", &[b.push])?;
        }
        if let Some(p) = &self.probe {
            check_finite("probe.base", &p.base)?;
            if p.base[2] <= 0.0 {
                return Err(invalid(
                    "probe.base",
                    format!("depth {} must be > 0 (in front of the camera)", p.base[2]),
                ));
            }
            check_non_negative("probe.extend_before_end", p.extend_before_end)?;
            check_positive("probe.extend_duration", p.extend_duration)?;
            if !(p.reach.is_finite() && p.reach > 0.0 && p.reach <= 1.0) {
                return Err(invalid(
                    "probe.reach",
                    format!("{} must be in (0, 1]", p.reach),
                ));
            }
            check_positive("probe.radius", p.radius)?;
        }
        if let Some(s) = self.shutter {
            if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
                return Err(invalid("shutter", format!("{s} s must be within 0–1 s")));
            }
        }
        Ok(())
    }

    /// Draw the sequence's trajectory for `seed` (phases, periods, the bow wave, the rest
    /// tilt's direction): the same seed gives the same trajectory.
    ///
    /// ```
    /// let s = drogue_synth::SequenceSpec::default();
    /// let (a, b) = (s.trajectory(1).unwrap(), s.trajectory(1).unwrap());
    /// assert_eq!(a.at(150).position, b.at(150).position);
    /// assert_ne!(a.at(150).position, s.trajectory(2).unwrap().at(150).position);
    /// ```
    pub fn trajectory(&self, seed: u64) -> Result<Trajectory> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(hash(&[seed, TRAJECTORY_STREAM]));
        let swing = |rng: &mut ChaCha8Rng, total: f64| -> Vec<Sinusoid> {
            let parts: Vec<(f64, f64, f64)> = (0..self.swing_components)
                .map(|_| {
                    (
                        rng.random_range(0.5..1.0),
                        draw(rng, self.swing_period),
                        rng.random_range(0.0..TAU),
                    )
                })
                .collect();
            let sum: f64 = parts.iter().map(|p| p.0).sum();
            parts
                .into_iter()
                .map(|(w, period, phase)| Sinusoid {
                    amplitude: total * w / sum,
                    period,
                    phase,
                })
                .collect()
        };
        let lateral = swing(&mut rng, self.swing_lateral);
        let vertical = swing(&mut rng, self.swing_vertical);
        // At rest the axis tilts down (within 30° of +Y), so the hose (−Z_D) rises ahead
        // towards the tanker's pod.
        let azimuth = rng.random_range(-30f64..30.0).to_radians();
        let r = self.rest_tilt.to_radians();
        let rest_axis = Vector3::new(r.sin() * azimuth.sin(), r.sin() * azimuth.cos(), -r.cos());
        let duration = self.duration();
        let bow_wave = self.bow_wave.as_ref().map(|b| {
            let onset = (duration - draw(&mut rng, b.onset_before_end)).max(0.0);
            let sideways = draw(&mut rng, b.sideways);
            let direction = draw(&mut rng, b.direction).to_radians();
            DrawnBowWave {
                onset,
                duration: b.duration,
                displacement: Vector3::new(
                    sideways * direction.cos(),
                    sideways * direction.sin(),
                    b.push,
                ),
            }
        });
        let probe = self.probe.as_ref().map(|p| DrawnProbe {
            base: Vector3::from(p.base),
            onset: (duration - p.extend_before_end).max(0.0),
            duration: p.extend_duration,
            reach: p.reach,
            radius: p.radius,
            albedo: rng.random_range(0.25..0.6),
            specular: rng.random_range(0.2..0.8),
        });
        Ok(Trajectory {
            spec: self.clone(),
            lateral,
            vertical,
            rest_axis,
            bow_wave,
            probe,
        })
    }
}

/// One sinusoid of the swing: `amplitude · sin(2π t / period + phase)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sinusoid {
    /// Metres.
    pub amplitude: f64,
    /// Seconds.
    pub period: f64,
    /// Radians.
    pub phase: f64,
}

/// The bow wave as drawn for a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrawnBowWave {
    /// Start of the push, seconds from the first frame.
    pub onset: f64,
    /// Duration of the push, seconds.
    pub duration: f64,
    /// The full displacement (camera frame), metres.
    pub displacement: Vector3<f64>,
}

/// The probe as drawn for a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DrawnProbe {
    /// Root, camera frame.
    pub base: Vector3<f64>,
    /// Start of the extension, seconds from the first frame.
    pub onset: f64,
    /// Time to full extension, seconds.
    pub duration: f64,
    /// Fraction of the way to the contact point at full extension.
    pub reach: f64,
    /// Radius, metres.
    pub radius: f64,
    /// Grey albedo.
    pub albedo: f32,
    /// Specular strength.
    pub specular: f32,
}

/// A sequence's drawn trajectory: the drogue's pose at any time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// The settings it was drawn from.
    pub spec: SequenceSpec,
    /// Lateral (X) swing components.
    pub lateral: Vec<Sinusoid>,
    /// Vertical (Y) swing components.
    pub vertical: Vec<Sinusoid>,
    /// The axis at rest (unit, camera frame).
    pub rest_axis: Vector3<f64>,
    /// The bow wave, if any.
    pub bow_wave: Option<DrawnBowWave>,
    /// The probe, if any.
    pub probe: Option<DrawnProbe>,
}

/// The drogue's exact state in one frame of a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramePose {
    /// Frame index.
    pub frame: u64,
    /// Time, seconds (`frame / fps`).
    pub time: f64,
    /// The hub's position, camera frame, metres.
    pub position: Vector3<f64>,
    /// The drogue's unit axis (+Z_D), camera frame.
    pub axis: Vector3<f64>,
    /// The hub's velocity, m/s (camera frame).
    pub velocity: Vector3<f64>,
    /// The approach's nominal position (without swing and bow wave).
    pub nominal: Vector3<f64>,
    /// The turbulence swing (X, Y), metres.
    pub swing: [f64; 2],
    /// How far the bow wave's push has gone, 0–1.
    pub bow_wave: f64,
    /// How far the probe has extended, 0–1.
    pub probe_extension: f64,
}

fn swing_at(components: &[Sinusoid], t: f64) -> f64 {
    components
        .iter()
        .map(|c| c.amplitude * (TAU * t / c.period + c.phase).sin())
        .sum()
}

impl Trajectory {
    /// The nominal position at time t: the approach without swing or bow wave.
    fn nominal(&self, t: f64) -> Vector3<f64> {
        let s = &self.spec;
        let duration = s.duration();
        let x = if duration > 0.0 {
            (t / duration).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let k = s.closing_sharpness;
        // Remaining fraction of the approach: 1 at the start, 0 at contact.
        let g = if k < 1e-9 {
            1.0 - x
        } else {
            ((-k * x).exp() - (-k).exp()) / (1.0 - (-k).exp())
        };
        let lerp = |a: f64, b: f64| b + (a - b) * g;
        Vector3::new(
            lerp(s.start_offset[0], s.end_offset[0]),
            lerp(s.start_offset[1], s.end_offset[1]),
            lerp(s.start_distance, s.end_distance),
        )
    }

    fn bow_wave_progress(&self, t: f64) -> f64 {
        self.bow_wave
            .map_or(0.0, |b| smootherstep((t - b.onset) / b.duration))
    }

    /// The hub's position at time t and its parts (nominal, swing, bow wave progress).
    fn position(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, [f64; 2], f64) {
        let nominal = self.nominal(t);
        let swing = [swing_at(&self.lateral, t), swing_at(&self.vertical, t)];
        let progress = self.bow_wave_progress(t);
        let push = self
            .bow_wave
            .map_or(Vector3::zeros(), |b| b.displacement * progress);
        (
            nominal + Vector3::new(swing[0], swing[1], 0.0) + push,
            nominal,
            swing,
            progress,
        )
    }

    /// The state at time `t` seconds (any time, not only a frame's).
    ///
    /// ```
    /// let t = drogue_synth::SequenceSpec::default().trajectory(1).unwrap();
    /// let p = t.at_time(0.0);
    /// assert!((p.nominal.z - 30.0).abs() < 1e-9);
    /// ```
    pub fn at_time(&self, t: f64) -> FramePose {
        let (position, nominal, swing, bow_wave) = self.position(t);
        let h = 1e-4;
        let velocity = (self.position(t + h).0 - self.position(t - h).0) / (2.0 * h);
        // The pivot sits `wobble_length` ahead (+Z) of the drogue on its nominal path: the
        // axis points from it through the hub, turned by the rest tilt.
        let delta = position - nominal;
        let l = self.spec.wobble_length;
        let hose = Vector3::new(delta.x, delta.y, -l).normalize();
        // Rotate the rest axis by the rotation taking −Z to `hose`.
        let from = -Vector3::z();
        let axis = match drogue_geometry::nalgebra::Rotation3::rotation_between(&from, &hose) {
            Some(r) => (r * self.rest_axis).normalize(),
            None => self.rest_axis,
        };
        let probe_extension = self
            .probe
            .map_or(0.0, |p| smootherstep((t - p.onset) / p.duration));
        FramePose {
            frame: (t * self.spec.fps).round().max(0.0) as u64,
            time: t,
            position,
            axis,
            velocity,
            nominal,
            swing,
            bow_wave,
            probe_extension,
        }
    }

    /// The state in frame `frame` (at `frame / fps` seconds).
    ///
    /// ```
    /// let t = drogue_synth::SequenceSpec::default().trajectory(1).unwrap();
    /// let (first, last) = (t.at(0), t.at(299));
    /// assert!(first.position.z > 25.0 && last.position.z < 4.0);
    /// assert_eq!(last.time, 299.0 / 30.0);
    /// ```
    pub fn at(&self, frame: u64) -> FramePose {
        let mut pose = self.at_time(frame as f64 / self.spec.fps);
        pose.frame = frame;
        pose
    }

    /// The probe's cylinder at a state, if it has come out.
    fn probe_cylinder(&self, pose: &FramePose) -> Option<Cylinder> {
        let p = self.probe?;
        if pose.probe_extension <= 0.0 {
            return None;
        }
        let contact = self.nominal(self.spec.duration());
        let tip = p.base + (contact - p.base) * (p.reach * pose.probe_extension);
        ((tip - p.base).norm() > 1e-3).then(|| Cylinder {
            start: p.base,
            end: tip,
            radius: p.radius,
            albedo: crate::color::Rgb::grey(p.albedo),
            specular: p.specular,
        })
    }
}

/// Frame `frame` of the sequence `trajectory` with `seed`: the scene (drawn once per
/// sequence from `scenario`, sample 0 of `seed`, with this frame's pose, probe, noise and
/// motion blur), its conditions and the exact state.
///
/// ```
/// use drogue_synth::{sequence_frame, Scenario, SequenceSpec};
/// let scenario = Scenario::preset("flight").unwrap();
/// let t = SequenceSpec::default().trajectory(3).unwrap();
/// let (a, _, pose) = sequence_frame(&scenario, &t, 3, 0).unwrap();
/// let (b, c, _) = sequence_frame(&scenario, &t, 3, 299).unwrap();
/// assert_eq!(a.appearance, b.appearance); // one drogue for the whole sequence
/// assert_eq!(a.position, pose.position);
/// assert!(c.distance_m < 4.5 && c.probe);
/// ```
pub fn sequence_frame(
    scenario: &Scenario,
    trajectory: &Trajectory,
    seed: u64,
    frame: u64,
) -> Result<(Scene, Conditions, FramePose)> {
    let frames = trajectory.spec.frames;
    if frame >= frames {
        return Err(SynthError::Invalid(format!(
            "frame {frame} of a {frames}-frame sequence"
        )));
    }
    let first = trajectory.at(0);
    let pose = trajectory.at(frame);
    let (mut scene, mut conditions) =
        scenario.sample_at(seed, 0, Some((first.position, first.axis)))?;
    let approach = pose.nominal - first.nominal;
    let moved = pose.position - first.position;
    match &mut scene.background {
        Background::Sky {
            tanker: Some(tanker),
            ..
        } => {
            // The tanker flies ahead of the drogue: it comes nearer with the approach.
            tanker.fuselage.start += approach;
            tanker.fuselage.end += approach;
            tanker.pod.start += approach;
            tanker.pod.end += approach;
            for corner in &mut tanker.wing {
                *corner += approach;
            }
        }
        Background::Room(room) => {
            // Robot 2 carries the camera towards the wall; robot 1's links hold the drogue.
            room.wall_distance += approach.z;
            for link in &mut room.clutter {
                link.start += moved;
                link.end += moved;
            }
        }
        Background::Sky { tanker: None, .. } => {}
    }
    let checked = DroguePose::new(pose.position, pose.axis)?;
    scene.position = checked.position;
    scene.axis = checked.axis;
    scene.probe = trajectory.probe_cylinder(&pose);
    scene.noise_seed = hash(&[seed, frame, NOISE_STREAM, TRAJECTORY_STREAM]);
    if let Some(shutter) = trajectory.spec.shutter {
        let camera = scenario.camera()?;
        let (u, v) = image_motion(&camera, &pose, shutter);
        let length = u.hypot(v);
        scene.sensor.motion_px = length as f32;
        scene.sensor.motion_angle = v.atan2(u).rem_euclid(PI) as f32;
        conditions.motion_px = if length > 0.5 { length } else { 0.0 };
    }
    conditions.distance_m = scene.position.norm();
    conditions.tilt_deg = scene
        .axis
        .dot(&(-scene.position.normalize()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    conditions.probe = scene.probe.is_some();
    Ok((scene, conditions, pose))
}

/// The hub's image motion (pixels) during an exposure of `shutter` seconds centred on the
/// frame's time.
fn image_motion(camera: &Camera, pose: &FramePose, shutter: f64) -> (f64, f64) {
    let half = pose.velocity * (0.5 * shutter);
    match (
        camera.project(&(pose.position - half)),
        camera.project(&(pose.position + half)),
    ) {
        (Some(a), Some(b)) => {
            let d = b - a;
            (d.x, d.y)
        }
        _ => (0.0, 0.0),
    }
}

/// A sequence dataset's settings, stored as `synth.json` beside the data (and checked on
/// `--resume`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceRun {
    /// The scenario the world is drawn from (once per sequence).
    pub scenario: Scenario,
    /// The approach.
    pub sequence: SequenceSpec,
    /// Seed of the run.
    pub seed: u64,
    /// Rendering and labelling options (`drogue synth --sequence` uses full frames).
    pub options: SampleOptions,
}

impl SequenceRun {
    /// Check every setting.
    ///
    /// ```
    /// use drogue_synth::{Framing, SampleOptions, Scenario, SequenceRun, SequenceSpec};
    /// let mut run = SequenceRun { scenario: Scenario::preset("flight").unwrap(), sequence: SequenceSpec::default(), seed: 1, options: SampleOptions { framing: Framing::FullFrame, ..Default::default() } };
    /// assert!(run.validate().is_ok());
    /// run.sequence.frames = 0;
    /// assert!(run.validate().unwrap_err().to_string().contains("frames"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        self.sequence.validate()?;
        self.scenario.validate()?;
        self.options.validate()
    }
}

/// Make (or resume) a sequence dataset in `out`: `images/NNNNNN.png` is frame NNNNNN, and
/// `annotations.json` (DESIGN §6) gives each image its `timestamp` (seconds) and `frame`,
/// each annotation the frame's exact state under `sequence`, and the info the sequence's
/// settings and drawn trajectory. A frame whose drogue is wholly outside the image gets no
/// annotation. `progress` is called with the number of frames done so far.
///
/// ```no_run
/// use drogue_synth::{write_sequence, Existing, Framing, SampleOptions, Scenario, SequenceRun, SequenceSpec};
/// let run = SequenceRun { scenario: Scenario::preset("flight").unwrap(), sequence: SequenceSpec::default(), seed: 1, options: SampleOptions { framing: Framing::FullFrame, ..Default::default() } };
/// let summary = write_sequence(&run, "data/approach".as_ref(), Existing::Refuse, |_| {}).unwrap();
/// assert_eq!(summary.written, 300);
/// ```
pub fn write_sequence(
    run: &SequenceRun,
    out: &std::path::Path,
    existing: Existing,
    progress: impl Fn(u64) + Sync,
) -> Result<DatasetSummary> {
    run.validate()?;
    let trajectory = run.sequence.trajectory(run.seed)?;
    let camera = run.scenario.camera()?;
    let spec = &run.sequence;
    let info = json!({
        "generator": "drogue synth --sequence",
        "version": env!("CARGO_PKG_VERSION"),
        "scenario": run.scenario.name,
        "seed": run.seed,
        "count": spec.frames,
        "framing": run.options.framing,
        "scheme": run.options.scheme.name(),
        "grey": run.options.grey,
        "coordinates": "DESIGN §2: pixel centres at integer coordinates, the top-left pixel's centre at (0, 0)",
        "settings": SPEC_FILE,
        "platform_sequence": false,
        "sequence": spec,
        "fps": spec.fps,
        "frames": spec.frames,
        "duration_s": spec.duration(),
        "time": "images[].timestamp = images[].frame / fps seconds; images are in time order",
        "trajectory": {
            "lateral": trajectory.lateral,
            "vertical": trajectory.vertical,
            "rest_axis": trajectory.rest_axis,
            "bow_wave": trajectory.bow_wave,
            "probe": trajectory.probe,
        },
    });
    let make = |frame: u64| -> Result<(Sample, Option<FrameInfo>)> {
        let (scene, conditions, pose) =
            sequence_frame(&run.scenario, &trajectory, run.seed, frame)?;
        let sample = render_sample(scene, conditions, &camera, &run.options)?;
        let record = serde_json::to_value(pose).unwrap_or(Value::Null);
        Ok((
            sample,
            Some(FrameInfo {
                timestamp: pose.time,
                frame,
                record,
            }),
        ))
    };
    write_samples(
        run,
        out,
        existing,
        spec.frames,
        run.options.scheme,
        info,
        make,
        progress,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_frame_over_fps_and_increase() {
        let spec = SequenceSpec {
            fps: 25.0,
            frames: 50,
            ..SequenceSpec::default()
        };
        let t = spec.trajectory(1).unwrap();
        let mut last = -1.0;
        for k in 0..50 {
            let p = t.at(k);
            assert_eq!(p.frame, k);
            assert_eq!(p.time, k as f64 / 25.0);
            assert!(p.time > last);
            last = p.time;
        }
    }

    #[test]
    fn the_receiver_closes_in_fast_far_and_slow_near() {
        for name in SequenceSpec::preset_names() {
            let spec = SequenceSpec::preset(name).unwrap();
            let t = spec.trajectory(5).unwrap();
            let n = spec.frames - 1;
            let (first, last) = (t.at(0), t.at(n));
            assert!(
                (first.nominal.z - spec.start_distance).abs() < 1e-9,
                "{name}"
            );
            assert!((last.nominal.z - spec.end_distance).abs() < 1e-9, "{name}");
            assert!(first.position.norm() > 3.0 * last.position.norm(), "{name}");
            // The nominal depth falls monotonically, faster at the start than at the end.
            for k in 1..=n {
                assert!(t.at(k).nominal.z < t.at(k - 1).nominal.z, "{name} {k}");
            }
            let far = first.nominal.z - t.at(1).nominal.z;
            let near = t.at(n - 1).nominal.z - last.nominal.z;
            assert!(far > 3.0 * near, "{name}: {far} vs {near}");
        }
    }

    #[test]
    fn the_swing_stays_within_its_amplitude_and_uses_it() {
        let spec = SequenceSpec::default();
        for seed in 0..8 {
            let t = spec.trajectory(seed).unwrap();
            for c in t.lateral.iter().chain(&t.vertical) {
                assert!((1.0..=4.0).contains(&c.period));
            }
            let (mut max_x, mut max_y) = (0f64, 0f64);
            for k in 0..spec.frames {
                let p = t.at(k);
                max_x = max_x.max(p.swing[0].abs());
                max_y = max_y.max(p.swing[1].abs());
            }
            assert!(max_x <= spec.swing_lateral + 1e-12, "{seed}: {max_x}");
            assert!(max_y <= spec.swing_vertical + 1e-12, "{seed}: {max_y}");
            assert!(max_x > 0.3 * spec.swing_lateral, "{seed}: {max_x}");
            assert!(max_y > 0.3 * spec.swing_vertical, "{seed}: {max_y}");
        }
    }

    #[test]
    fn the_axis_wobbles_with_the_swing() {
        let spec = SequenceSpec::default();
        let t = spec.trajectory(2).unwrap();
        for k in (0..spec.frames).step_by(7) {
            let p = t.at(k);
            assert!((p.axis.norm() - 1.0).abs() < 1e-12);
            // The axis keeps the rest tilt from the hose's direction, which follows the
            // displacement from the nominal path.
            let delta = p.position - p.nominal;
            let hose = Vector3::new(delta.x, delta.y, -spec.wobble_length).normalize();
            let tilt = p.axis.angle(&hose).to_degrees();
            assert!((tilt - spec.rest_tilt).abs() < 1e-9, "{k}: {tilt}");
            if delta.xy().norm() > 0.1 {
                assert!(p.axis.angle(&t.rest_axis) > 0.02, "{k}");
            }
            // Facing the receiver.
            assert!(p.axis.z < -0.7);
        }
    }

    #[test]
    fn the_bow_wave_jumps_near_the_end() {
        let spec = SequenceSpec::default();
        for seed in 0..6 {
            let t = spec.trajectory(seed).unwrap();
            let b = t.bow_wave.unwrap();
            let end = spec.duration();
            assert!(b.onset >= end - 2.0 - 1e-9 && b.onset <= end - 1.5 + 1e-9);
            let side = b.displacement.xy().norm();
            assert!((0.2..=0.4).contains(&side), "{side}");
            // Before the onset nothing, after onset + duration the whole push.
            let before = t.at_time(b.onset - 0.01);
            let after = t.at_time(b.onset + b.duration + 0.01);
            assert_eq!(before.bow_wave, 0.0);
            assert_eq!(after.bow_wave, 1.0);
            let jump = (after.position
                - after.nominal
                - Vector3::new(after.swing[0], after.swing[1], 0.0))
                - (before.position
                    - before.nominal
                    - Vector3::new(before.swing[0], before.swing[1], 0.0));
            assert!((jump - b.displacement).norm() < 1e-12);
            // Quick: over 0.3 s, and the last frame shows the drogue pushed.
            assert_eq!(t.at(spec.frames - 1).bow_wave, 1.0);
            assert_eq!(t.at(0).bow_wave, 0.0);
        }
    }

    #[test]
    fn the_probe_comes_out_in_the_last_seconds_from_below() {
        let spec = SequenceSpec::default();
        let t = spec.trajectory(1).unwrap();
        assert!(t.probe_cylinder(&t.at(0)).is_none());
        let last = t.at(spec.frames - 1);
        assert!(last.probe_extension > 0.999);
        let probe = t.probe_cylinder(&last).unwrap();
        let camera = Camera::platform_default();
        let base = camera.project(&probe.start).unwrap();
        let tip = camera.project(&probe.end).unwrap();
        assert!(base.y > 960.0, "{base:?}"); // the root is below the view
        assert!(tip.y < 960.0 && tip.y > 400.0, "{tip:?}"); // the tip is in the lower part
        let early =
            t.at_time(spec.duration() - spec.probe.as_ref().unwrap().extend_before_end - 0.1);
        assert_eq!(early.probe_extension, 0.0);
    }

    /// Frames (of `seeds` sequences) whose rim box leaves the image.
    fn frames_with_the_rim_outside(name: &str, seeds: u64) -> (u64, u64) {
        let scenario = Scenario::preset(name).unwrap();
        let camera = scenario.camera().unwrap();
        let [w, h] = camera.image_size().unwrap();
        let geometry = scenario.drogue().unwrap();
        let spec = SequenceSpec::preset(name).unwrap();
        let mut outside = 0;
        for seed in 0..seeds {
            let t = spec.trajectory(seed).unwrap();
            for k in 0..spec.frames {
                let p = t.at(k);
                let b = DroguePose::new(p.position, p.axis)
                    .unwrap()
                    .project(
                        &camera,
                        &geometry,
                        drogue_geometry::LandmarkScheme::MajorAxis,
                    )
                    .unwrap()
                    .bbox;
                let inside = b.x >= -0.5
                    && b.y >= -0.5
                    && b.x + b.width <= w as f64 - 0.5
                    && b.y + b.height <= h as f64 - 0.5;
                outside += u64::from(!inside);
            }
        }
        (outside, seeds * spec.frames)
    }

    #[test]
    fn the_flight_and_platform_rims_stay_inside_the_frame() {
        for name in ["flight", "platform"] {
            let (outside, all) = frames_with_the_rim_outside(name, 20);
            assert_eq!(outside, 0, "{name}: {outside} of {all}");
        }
        // The hard approach lets it leave, near contact only, in a few frames.
        let (outside, all) = frames_with_the_rim_outside("hard", 20);
        eprintln!("hard: {outside} of {all}");
        assert!(outside * 20 < all, "{outside} of {all}");
    }

    #[test]
    fn frames_keep_the_world_and_move_the_drogue() {
        let scenario = Scenario::preset("hard").unwrap();
        let t = SequenceSpec::preset("hard").unwrap().trajectory(4).unwrap();
        let (a, ca, _) = sequence_frame(&scenario, &t, 4, 10).unwrap();
        let (b, cb, pose) = sequence_frame(&scenario, &t, 4, 350).unwrap();
        assert_eq!(a.appearance, b.appearance);
        assert_eq!(a.lighting, b.lighting);
        assert_eq!(a.sensor.gamma, b.sensor.gamma);
        assert_ne!(a.noise_seed, b.noise_seed);
        assert_eq!(b.position, pose.position);
        assert!(ca.distance_m > cb.distance_m);
        assert_eq!(
            (ca.glare, ca.low_light, ca.tanker),
            (cb.glare, cb.low_light, cb.tanker)
        );
        // The same call gives the same scene.
        assert_eq!(sequence_frame(&scenario, &t, 4, 350).unwrap().0, b);
        assert!(sequence_frame(&scenario, &t, 4, 360).is_err());
    }

    #[test]
    fn invalid_settings_are_named() {
        type Change = Box<dyn Fn(&mut SequenceSpec)>;
        let cases: Vec<(&str, Change)> = vec![
            ("fps", Box::new(|s| s.fps = -1.0)),
            ("fps", Box::new(|s| s.fps = f64::NAN)),
            ("frames", Box::new(|s| s.frames = 0)),
            ("start_distance", Box::new(|s| s.start_distance = 0.0)),
            ("end_distance", Box::new(|s| s.end_distance = -3.0)),
            (
                "closing_sharpness",
                Box::new(|s| s.closing_sharpness = -1.0),
            ),
            ("swing_lateral", Box::new(|s| s.swing_lateral = -0.1)),
            ("swing_components", Box::new(|s| s.swing_components = 0)),
            ("swing_period", Box::new(|s| s.swing_period = [3.0, 1.0])),
            ("rest_tilt", Box::new(|s| s.rest_tilt = 90.0)),
            ("wobble_length", Box::new(|s| s.wobble_length = 0.0)),
            (
                "bow_wave.duration",
                Box::new(|s| {
                    if let Some(b) = &mut s.bow_wave {
                        b.duration = 0.0;
                    }
                }),
            ),
            (
                "probe.reach",
                Box::new(|s| {
                    if let Some(p) = &mut s.probe {
                        p.reach = 1.5;
                    }
                }),
            ),
            ("shutter", Box::new(|s| s.shutter = Some(-0.1))),
        ];
        for (field, change) in cases {
            let mut s = SequenceSpec::default();
            change(&mut s);
            let e = s.validate().unwrap_err().to_string();
            assert!(e.contains(&format!("field `{field}`")), "{field}: {e}");
            assert!(s.trajectory(1).is_err());
        }
        for name in SequenceSpec::preset_names() {
            SequenceSpec::preset(name).unwrap().validate().unwrap();
        }
        let text = serde_json::to_string(&SequenceSpec::default()).unwrap();
        let again: SequenceSpec = serde_json::from_str(&text).unwrap();
        assert_eq!(again, SequenceSpec::default());
        assert!(serde_json::from_str::<SequenceSpec>(&text.replace("\"fps\"", "\"fsp\"")).is_err());
    }
}
