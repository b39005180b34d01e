//! Scenario presets: documented ranges from which each sample's scene is drawn.
//!
//! Sample `i` of a run depends only on `(seed, i)`: its random stream is seeded with a hash
//! of both, so samples can be made in any order, in parallel, and again after an
//! interruption. A preset is plain JSON (`drogue synth --print-preset NAME`), so users can
//! write their own (`--config FILE`); every range is `[min, max]`.

use std::f64::consts::TAU;

use drogue_data::{CameraSpec, GeometrySpec};
use drogue_geometry::nalgebra::{Point2, Vector3};
use drogue_geometry::{Camera, DrogueGeometry, tilted};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::color::Rgb;
use crate::error::{Result, SynthError};
use crate::hash::hash;
use crate::scene::{
    Background, Cylinder, DrogueAppearance, GeometryDims, Lighting, Room, Scene, Sensor, Tanker,
};

/// Key of the per-pixel noise stream (distinct from the scene's random stream).
pub(crate) const NOISE_STREAM: u64 = 0x006e_6f69_7365;

/// Where the drogue is seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setting {
    /// In flight: sky, clouds, horizon and ground, the tanker.
    Sky,
    /// Indoors: the two-robot laboratory of the platform experiment.
    Room,
}

/// A scenario: every range a sample's scene is drawn from. All angles in degrees, lengths
/// in metres, image values in units of full scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name (for the dataset's info).
    pub name: String,
    /// What the preset is for.
    pub description: String,
    /// The drogue's dimensions.
    pub geometry: GeometrySpec,
    /// The full-frame camera (must have `width` and `height`).
    pub camera: CameraSpec,
    /// Distance of the hub from the camera, drawn log-uniformly (equal counts per octave of
    /// image scale).
    pub distance: [f64; 2],
    /// Angle between the drogue's axis and the line of sight (uniform), any azimuth.
    pub tilt: [f64; 2],
    /// Rotation of the drogue about its axis (where the ribs lie).
    pub roll: [f64; 2],
    /// Fraction of the image border kept free: the whole rim box lies this far inside
    /// (the hub's box only, in a frame whose rim is clipped).
    pub border: f64,
    /// Probability that the rim runs past the frame's edge, as in the last metres of an
    /// approach: the hub's box lies inside the border, the rim's box not wholly inside the
    /// image. 0 (absent from a scenario file) in every preset but `docking`.
    #[serde(default)]
    pub clipped_probability: f64,
    /// Camera roll about the optical axis (turns the horizon).
    pub camera_roll: [f64; 2],
    /// Camera pitch above the horizon (positive: looking up, the horizon lower in view).
    pub camera_pitch: [f64; 2],
    /// Sky or room.
    pub setting: Setting,
    /// Sun (or lamp) elevation above the horizon.
    pub sun_elevation: [f64; 2],
    /// Sun irradiance.
    pub sun: [f64; 2],
    /// Diffuse sky (or room) light.
    pub ambient: [f64; 2],
    /// Exposure.
    pub exposure: [f64; 2],
    /// Probability of strong light: the sun within 35° of the view, veiling glare, and
    /// 1.5–3× over-exposure (saturated regions).
    pub glare_probability: f64,
    /// Probability of low light: exposure × 0.15–0.4 (and relatively stronger noise).
    pub low_light_probability: f64,
    /// Cloud cover (sky only).
    pub clouds: [f64; 2],
    /// Probability that the tanker's fuselage and wing are in the scene (sky only).
    pub tanker_probability: f64,
    /// Probability that the receiver's probe enters the view.
    pub probe_probability: f64,
    /// How far the probe's tip reaches from its base towards the hub (fraction).
    pub probe_reach: [f64; 2],
    /// Probability of the hose trailing behind the hub.
    pub hose_probability: f64,
    /// Number of ribs (integer range).
    pub ribs: [u32; 2],
    /// Canopy wear and dirt.
    pub wear: [f64; 2],
    /// Read noise σ.
    pub read_noise: [f64; 2],
    /// Shot noise coefficient.
    pub shot_noise: [f64; 2],
    /// Defocus blur σ, pixels.
    pub defocus: [f64; 2],
    /// Probability of motion blur.
    pub motion_probability: f64,
    /// Motion blur length, pixels.
    pub motion: [f64; 2],
    /// Display gamma.
    pub gamma: [f64; 2],
    /// Probability of a JPEG round trip.
    pub jpeg_probability: f64,
    /// JPEG quality (integer range).
    pub jpeg_quality: [u8; 2],
}

fn check_range(name: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<()> {
    if !(r[0].is_finite() && r[1].is_finite()) || r[0] > r[1] || r[0] < lo || r[1] > hi {
        return Err(SynthError::Invalid(format!(
            "field `{name}`: [{}, {}] must be finite with min ≤ max within [{lo}, {hi}]",
            r[0], r[1]
        )));
    }
    Ok(())
}

fn check_probability(name: &str, p: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&p) {
        return Err(SynthError::Invalid(format!(
            "field `{name}`: {p} is not a probability in [0, 1]"
        )));
    }
    Ok(())
}

fn uniform<R: Rng>(rng: &mut R, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

fn chance<R: Rng>(rng: &mut R, p: f64) -> bool {
    p > 0.0 && rng.random_range(0.0..1.0) < p
}

fn pick<R: Rng, T: Copy>(rng: &mut R, items: &[T]) -> T {
    items[rng.random_range(0..items.len())]
}

/// Canopy colour schemes seen on drogues: (panel A, panel B, rim, exterior).
const PALETTES: [[Rgb; 4]; 6] = [
    [
        Rgb([0.82, 0.82, 0.80]),
        Rgb([0.70, 0.70, 0.68]),
        Rgb([0.9, 0.9, 0.88]),
        Rgb([0.6, 0.6, 0.58]),
    ],
    [
        Rgb([0.45, 0.44, 0.32]),
        Rgb([0.38, 0.37, 0.27]),
        Rgb([0.55, 0.54, 0.42]),
        Rgb([0.35, 0.34, 0.25]),
    ],
    [
        Rgb([0.85, 0.35, 0.08]),
        Rgb([0.85, 0.85, 0.82]),
        Rgb([0.85, 0.35, 0.08]),
        Rgb([0.6, 0.3, 0.1]),
    ],
    [
        Rgb([0.25, 0.25, 0.26]),
        Rgb([0.32, 0.32, 0.33]),
        Rgb([0.8, 0.8, 0.78]),
        Rgb([0.2, 0.2, 0.2]),
    ],
    [
        Rgb([0.75, 0.72, 0.60]),
        Rgb([0.75, 0.72, 0.60]),
        Rgb([0.75, 0.1, 0.08]),
        Rgb([0.5, 0.48, 0.4]),
    ],
    [
        Rgb([0.9, 0.9, 0.9]),
        Rgb([0.8, 0.15, 0.1]),
        Rgb([0.9, 0.9, 0.9]),
        Rgb([0.7, 0.7, 0.7]),
    ],
];
const STRIPES: [Rgb; 4] = [
    Rgb([0.8, 0.15, 0.08]),
    Rgb([0.9, 0.75, 0.1]),
    Rgb([0.1, 0.1, 0.1]),
    Rgb([0.95, 0.95, 0.95]),
];

/// The conditions a sample was drawn with, stored in its annotation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Conditions {
    /// Scenario name.
    pub scenario: String,
    /// Hub distance, metres.
    pub distance_m: f64,
    /// Angle between the drogue axis and the line of sight, degrees.
    pub tilt_deg: f64,
    /// Strong light (sun near the view, glare, over-exposure).
    pub glare: bool,
    /// Low light.
    pub low_light: bool,
    /// The probe is in the scene.
    pub probe: bool,
    /// The tanker is in the scene.
    pub tanker: bool,
    /// Motion blur length, pixels (0 when none).
    pub motion_px: f64,
    /// JPEG quality, if compressed.
    pub jpeg_quality: Option<u8>,
}

impl Scenario {
    /// Check every field; errors name the field.
    ///
    /// ```
    /// let mut s = drogue_synth::Scenario::preset("flight").unwrap();
    /// assert!(s.validate().is_ok());
    /// s.tilt = [50.0, 10.0];
    /// assert!(s.validate().unwrap_err().to_string().contains("field `tilt`"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        self.geometry
            .to_geometry()
            .map_err(|e| SynthError::Invalid(format!("field `geometry`: {e}")))?;
        let camera = self.camera()?;
        if camera.image_size().is_none() {
            return Err(SynthError::Invalid(
                "field `camera`: `width` and `height` are needed".into(),
            ));
        }
        check_range("distance", self.distance, 1e-3, 1e4)?;
        if self.distance[0] <= 0.0 {
            return Err(SynthError::Invalid("field `distance`: must be > 0".into()));
        }
        check_range("tilt", self.tilt, 0.0, 80.0)?;
        check_range("roll", self.roll, -720.0, 720.0)?;
        if !(0.0..0.45).contains(&self.border) {
            return Err(SynthError::Invalid(format!(
                "field `border`: {} must be in [0, 0.45)",
                self.border
            )));
        }
        check_range("camera_roll", self.camera_roll, -180.0, 180.0)?;
        check_range("camera_pitch", self.camera_pitch, -89.0, 89.0)?;
        check_range("sun_elevation", self.sun_elevation, -10.0, 90.0)?;
        check_range("sun", self.sun, 0.0, 100.0)?;
        check_range("ambient", self.ambient, 0.0, 100.0)?;
        check_range("exposure", self.exposure, 1e-4, 100.0)?;
        check_range("clouds", self.clouds, 0.0, 1.0)?;
        check_range("probe_reach", self.probe_reach, 0.0, 1.0)?;
        check_range("wear", self.wear, 0.0, 1.0)?;
        check_range("read_noise", self.read_noise, 0.0, 1.0)?;
        check_range("shot_noise", self.shot_noise, 0.0, 1.0)?;
        check_range("defocus", self.defocus, 0.0, 20.0)?;
        check_range("motion", self.motion, 0.0, 50.0)?;
        check_range("gamma", self.gamma, 0.5, 4.0)?;
        for (name, p) in [
            ("glare_probability", self.glare_probability),
            ("low_light_probability", self.low_light_probability),
            ("tanker_probability", self.tanker_probability),
            ("probe_probability", self.probe_probability),
            ("hose_probability", self.hose_probability),
            ("motion_probability", self.motion_probability),
            ("jpeg_probability", self.jpeg_probability),
            ("clipped_probability", self.clipped_probability),
        ] {
            check_probability(name, p)?;
        }
        if self.ribs[0] == 0 || self.ribs[0] > self.ribs[1] || self.ribs[1] > 64 {
            return Err(SynthError::Invalid(format!(
                "field `ribs`: [{}, {}] must have 1 ≤ min ≤ max ≤ 64",
                self.ribs[0], self.ribs[1]
            )));
        }
        if self.jpeg_quality[0] == 0
            || self.jpeg_quality[0] > self.jpeg_quality[1]
            || self.jpeg_quality[1] > 100
        {
            return Err(SynthError::Invalid(format!(
                "field `jpeg_quality`: [{}, {}] must have 1 ≤ min ≤ max ≤ 100",
                self.jpeg_quality[0], self.jpeg_quality[1]
            )));
        }
        Ok(())
    }

    /// The full-frame camera.
    ///
    /// ```
    /// let s = drogue_synth::Scenario::preset("platform").unwrap();
    /// assert_eq!(s.camera().unwrap().image_size(), Some([1280, 960]));
    /// ```
    pub fn camera(&self) -> Result<Camera> {
        self.camera
            .to_camera()
            .map_err(|e| SynthError::Invalid(format!("field `camera`: {e}")))
    }

    /// The drogue geometry.
    ///
    /// ```
    /// let s = drogue_synth::Scenario::preset("platform").unwrap();
    /// assert!((s.drogue().unwrap().outer_radius() - 0.1).abs() < 1e-12);
    /// ```
    pub fn drogue(&self) -> Result<DrogueGeometry> {
        self.geometry
            .to_geometry()
            .map_err(|e| SynthError::Invalid(format!("field `geometry`: {e}")))
    }

    /// Names of the built-in presets.
    ///
    /// ```
    /// assert_eq!(drogue_synth::Scenario::preset_names(), ["flight", "platform", "hard", "docking"]);
    /// ```
    pub fn preset_names() -> [&'static str; 4] {
        ["flight", "platform", "hard", "docking"]
    }

    /// A built-in preset by name: `flight`, `platform`, `hard` or `docking`.
    ///
    /// ```
    /// assert!(drogue_synth::Scenario::preset("hard").is_ok());
    /// let e = drogue_synth::Scenario::preset("night").unwrap_err().to_string();
    /// assert!(e.contains("flight, platform, hard, docking"));
    /// ```
    pub fn preset(name: &str) -> Result<Self> {
        let platform_camera = CameraSpec::from_camera(&Camera::platform_default());
        let full = GeometrySpec::from_geometry(&DrogueGeometry::default());
        let flight = Scenario {
            name: "flight".into(),
            description:
                "Refuelling in flight: the full-size drogue 3–30 m ahead, tilted up to 35° by \
                turbulence, sky with clouds, horizon and ground, the tanker's fuselage and wing in \
                40 % of the images, the probe in 30 %, sun glare in 10 %, low light in 10 %, \
                mild sensor noise, blur and JPEG."
                    .into(),
            geometry: full,
            camera: platform_camera.clone(),
            distance: [3.0, 30.0],
            tilt: [0.0, 35.0],
            roll: [0.0, 360.0],
            border: 0.02,
            clipped_probability: 0.0,
            camera_roll: [-15.0, 15.0],
            camera_pitch: [-3.0, 12.0],
            setting: Setting::Sky,
            sun_elevation: [10.0, 75.0],
            sun: [0.6, 1.3],
            ambient: [0.25, 0.5],
            exposure: [0.6, 1.0],
            glare_probability: 0.1,
            low_light_probability: 0.1,
            clouds: [0.0, 0.7],
            tanker_probability: 0.4,
            probe_probability: 0.3,
            probe_reach: [0.3, 0.85],
            hose_probability: 0.9,
            ribs: [12, 24],
            wear: [0.0, 0.5],
            read_noise: [0.002, 0.012],
            shot_noise: [0.0, 0.03],
            defocus: [0.0, 0.8],
            motion_probability: 0.2,
            motion: [0.5, 3.0],
            gamma: [1.9, 2.4],
            jpeg_probability: 0.5,
            jpeg_quality: [60, 95],
        };
        match name {
            "flight" => Ok(flight),
            "hard" => Ok(Scenario {
                name: "hard".into(),
                description: "The difficult cases: strong tilt (25–45°, self-occlusion of the hub), the \
                    probe in 85 % of the images reaching close to the hub, the tanker in 70 %, glare in \
                    40 %, low light in 25 %, small scale (10–40 m), heavier noise, blur and compression."
                    .into(),
                distance: [10.0, 40.0],
                tilt: [25.0, 45.0],
                glare_probability: 0.4,
                low_light_probability: 0.25,
                clouds: [0.2, 1.0],
                tanker_probability: 0.7,
                probe_probability: 0.85,
                probe_reach: [0.6, 0.97],
                read_noise: [0.005, 0.03],
                shot_noise: [0.01, 0.06],
                defocus: [0.3, 1.5],
                motion_probability: 0.4,
                motion: [1.0, 5.0],
                jpeg_probability: 0.7,
                jpeg_quality: [35, 85],
                ..flight
            }),
            "platform" => Ok(Scenario {
                name: "platform".into(),
                description: "The paper's two-robot bench (section VI-B): the drogue scaled to 1/3 held by \
                    robot 1 at 0.8–3 m from the camera on robot 2's flange, the 1280×960 f = 5 mm camera, \
                    an indoor laboratory with a wall, a floor and robot links, lamp light with \
                    illumination changes, tilt up to 45°, no probe."
                    .into(),
                // The full-size drogue (DESIGN §2) scaled by 1/3.
                geometry: GeometrySpec {
                    inner_radius: 0.04,
                    outer_radius: 0.10,
                    depth: 0.25 / 3.0,
                },
                distance: [0.8, 3.0],
                tilt: [0.0, 45.0],
                camera_roll: [-5.0, 5.0],
                camera_pitch: [-5.0, 5.0],
                setting: Setting::Room,
                sun_elevation: [20.0, 70.0],
                sun: [0.5, 1.2],
                ambient: [0.3, 0.6],
                glare_probability: 0.05,
                low_light_probability: 0.15,
                tanker_probability: 0.0,
                probe_probability: 0.0,
                hose_probability: 0.0,
                read_noise: [0.002, 0.008],
                shot_noise: [0.0, 0.02],
                defocus: [0.0, 0.6],
                motion_probability: 0.05,
                jpeg_probability: 0.2,
                jpeg_quality: [75, 95],
                ..flight
            }),
            "docking" => Ok(Scenario {
                name: "docking".into(),
                description: "The last metres of an approach: the full-size drogue 1–4 m ahead, tilted \
                    up to 20°, the probe always in view and reaching close to the hub, the rim running \
                    past the frame's edge in 30 % of the images (the hub always inside), the tanker in \
                    40 %, glare in 10 %, low light in 10 %, the flight preset's sensor."
                    .into(),
                distance: [1.0, 4.0],
                tilt: [0.0, 20.0],
                clipped_probability: 0.3,
                probe_probability: 1.0,
                probe_reach: [0.6, 0.95],
                ..flight
            }),
            other => Err(SynthError::Invalid(format!(
                "unknown preset `{other}` (expected one of: {})",
                Self::preset_names().join(", ")
            ))),
        }
    }

    /// The random stream of sample `index` of a run with `seed`.
    fn stream(seed: u64, index: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(hash(&[seed, index]))
    }

    /// Draw sample `index` of a run with `seed`: its scene and the conditions drawn.
    ///
    /// ```
    /// let s = drogue_synth::Scenario::preset("flight").unwrap();
    /// let (a, _) = s.sample(7, 3).unwrap();
    /// let (b, _) = s.sample(7, 3).unwrap();
    /// assert_eq!(a, b); // depends only on (seed, index)
    /// assert_ne!(a, s.sample(8, 3).unwrap().0);
    /// ```
    pub fn sample(&self, seed: u64, index: u64) -> Result<(Scene, Conditions)> {
        self.sample_at(seed, index, None)
    }

    /// Like [`Scenario::sample`], with the drogue's pose (hub position, axis) given instead
    /// of drawn; everything else is drawn from the same stream.
    ///
    /// ```
    /// use drogue_geometry::nalgebra::Vector3;
    /// let s = drogue_synth::Scenario::preset("platform").unwrap();
    /// let pose = (Vector3::new(0.0, 0.0, 1.5), -Vector3::z());
    /// let (scene, c) = s.sample_at(1, 0, Some(pose)).unwrap();
    /// assert_eq!(scene.position, pose.0);
    /// assert!(c.tilt_deg.abs() < 1e-9);
    /// ```
    pub fn sample_at(
        &self,
        seed: u64,
        index: u64,
        pose: Option<(Vector3<f64>, Vector3<f64>)>,
    ) -> Result<(Scene, Conditions)> {
        self.validate()?;
        let camera = self.camera()?;
        let geometry = self.drogue()?;
        let mut rng = Self::stream(seed, index);
        let [width, height] = camera.image_size().unwrap_or([1280, 960]);
        let dims = GeometryDims::from(&geometry);
        let scale = geometry.outer_radius() / 0.30;

        // Pose: distance log-uniform, hub anywhere with the rim box inside the border.
        let (position, axis, tilt) = if let Some((position, axis)) = pose {
            let axis = drogue_geometry::DroguePose::new(position, axis)?.axis;
            let tilt = axis.dot(&(-position.normalize())).clamp(-1.0, 1.0).acos();
            (position, axis, tilt)
        } else {
            // Drawn only where clipping is possible, so that the other scenarios' streams
            // (and every dataset rendered before) stay as they were.
            let clipped =
                self.clipped_probability > 0.0 && chance(&mut rng, self.clipped_probability);
            let mut attempt = 0;
            loop {
                attempt += 1;
                let distance =
                    (uniform(&mut rng, [self.distance[0].ln(), self.distance[1].ln()])).exp();
                let margin = self.border * width.min(height) as f64;
                let pixel = Point2::new(
                    rng.random_range(margin..(width as f64 - margin).max(margin + 1.0)),
                    rng.random_range(margin..(height as f64 - margin).max(margin + 1.0)),
                );
                let n = camera.normalize(pixel)?;
                let direction = Vector3::new(n.x, n.y, 1.0).normalize();
                let position = direction * distance;
                let tilt = uniform(&mut rng, self.tilt).to_radians();
                let axis = tilted(&(-direction), tilt, rng.random_range(0.0..TAU));
                let pose = drogue_geometry::DroguePose::new(position, axis)?;
                let (w, h) = (width as f64, height as f64);
                let within = |x0: f64, y0: f64, x1: f64, y1: f64, m: f64| {
                    x0 >= m && y0 >= m && x1 <= w - m && y1 <= h - m
                };
                let fits = pose
                    .project(
                        &camera,
                        &geometry,
                        drogue_geometry::LandmarkScheme::MajorAxis,
                    )
                    .map(|p| {
                        let b = p.bbox;
                        let rim_inside = within(b.x, b.y, b.x + b.width, b.y + b.height, margin);
                        if clipped {
                            let c = p.inner_ellipse.centre();
                            let [hx, hy] = p.inner_ellipse.half_extents();
                            within(c.x - hx, c.y - hy, c.x + hx, c.y + hy, margin)
                                && !within(b.x, b.y, b.x + b.width, b.y + b.height, 0.0)
                        } else {
                            rim_inside
                        }
                    })
                    .unwrap_or(false);
                if fits || attempt > 200 {
                    if !fits {
                        let wanted = if clipped {
                            "the hub inside the image and the rim past its edge"
                        } else {
                            "the rim inside the image"
                        };
                        return Err(SynthError::Invalid(format!(
                            "scenario `{}`: no pose found with {wanted} (distance {:?} wrong for this camera?)",
                            self.name, self.distance
                        )));
                    }
                    break (position, axis, tilt);
                }
            }
        };
        let roll = uniform(&mut rng, self.roll).to_radians();

        // The world: up vector from camera roll and pitch.
        let camera_roll = uniform(&mut rng, self.camera_roll).to_radians();
        let pitch = uniform(&mut rng, self.camera_pitch).to_radians();
        // World up in the camera frame: −Y when level; looking up by `pitch` gives it a +Z
        // part (the optical axis points into the sky), rolling turns it about Z.
        let up = Vector3::new(
            camera_roll.sin() * pitch.cos(),
            -camera_roll.cos() * pitch.cos(),
            pitch.sin(),
        )
        .normalize();
        let forward = (Vector3::z() - up * up.z).normalize();
        let east = up.cross(&forward);

        // Light.
        let glare = chance(&mut rng, self.glare_probability);
        let low_light = !glare && chance(&mut rng, self.low_light_probability);
        let sun_elevation = uniform(&mut rng, self.sun_elevation).to_radians();
        let sun_azimuth = if glare {
            rng.random_range(-0.6..0.6f64)
        } else {
            rng.random_range(0.0..TAU)
        };
        let sun_direction = (up * sun_elevation.sin()
            + (forward * sun_azimuth.cos() + east * sun_azimuth.sin()) * sun_elevation.cos())
        .normalize();
        let sun_direction = if glare {
            // Within 35° of the optical axis, above the horizon.
            let angle = rng.random_range(8.0..35.0f64).to_radians();
            let d = tilted(&Vector3::z(), angle, rng.random_range(0.0..TAU));
            let height = d.dot(&up);
            if height < 0.05 {
                (d + up * (0.05 - 2.0 * height)).normalize()
            } else {
                d
            }
        } else {
            sun_direction
        };
        let mut exposure = uniform(&mut rng, self.exposure) as f32;
        if glare {
            exposure *= rng.random_range(1.5..3.0f32);
        }
        if low_light {
            exposure *= rng.random_range(0.15..0.4f32);
        }
        let lighting = Lighting {
            sun_direction,
            sun: uniform(&mut rng, self.sun) as f32,
            ambient: uniform(&mut rng, self.ambient) as f32,
            exposure,
            glare: if glare {
                rng.random_range(0.3..1.0f32)
            } else {
                0.0
            },
        };

        // The drogue's look.
        let palette = pick(&mut rng, &PALETTES);
        let ribs = rng.random_range(self.ribs[0]..=self.ribs[1]);
        let stripe = if chance(&mut rng, 0.5) {
            let s0 = rng.random_range(0.3..0.8);
            Some((
                s0,
                s0 + rng.random_range(0.05..0.15),
                pick(&mut rng, &STRIPES),
            ))
        } else {
            None
        };
        let appearance = DrogueAppearance {
            hub_face_ratio: rng.random_range(1.2..1.6),
            hole: Rgb::grey(rng.random_range(0.01..0.07)),
            hub: Rgb::grey(rng.random_range(0.4..0.75)),
            ribs,
            rib_width: rng.random_range(0.04..0.12),
            rib: Rgb::grey(rng.random_range(0.15..0.5)),
            panels: [palette[0], palette[1]],
            stripe,
            rim_width: rng.random_range(0.03..0.1),
            rim: palette[2],
            exterior: palette[3],
            wear: uniform(&mut rng, self.wear) as f32,
            wear_seed: rng.random_range(0..i32::MAX),
            fabric_specular: rng.random_range(0.0..0.15),
            metal_specular: rng.random_range(0.3..0.9),
        };

        // Background.
        let seed_bg = rng.random_range(0..i32::MAX);
        let mut tanker_present = false;
        let background = match self.setting {
            Setting::Sky => {
                let tanker = if chance(&mut rng, self.tanker_probability) {
                    tanker_present = true;
                    Some(sample_tanker(
                        &mut rng,
                        &up,
                        &forward,
                        &east,
                        position.norm(),
                    ))
                } else {
                    None
                };
                Background::Sky {
                    zenith: Rgb([
                        rng.random_range(0.15..0.3),
                        rng.random_range(0.3..0.45),
                        rng.random_range(0.6..0.85),
                    ]),
                    horizon: Rgb::grey(rng.random_range(0.65..0.85)).tint(Rgb([0.95, 1.0, 1.05])),
                    ground: Rgb([
                        rng.random_range(0.2..0.4),
                        rng.random_range(0.25..0.4),
                        rng.random_range(0.15..0.3),
                    ]),
                    clouds: uniform(&mut rng, self.clouds) as f32,
                    seed: seed_bg,
                    tanker,
                }
            }
            Setting::Room => Background::Room(Box::new(sample_room(
                &mut rng, &position, &axis, &up, scale, seed_bg,
            ))),
        };

        // Occluders.
        let hose = chance(&mut rng, self.hose_probability).then(|| {
            (
                geometry.inner_radius() * rng.random_range(0.3..0.45),
                rng.random_range(5.0..15.0) * scale,
                Rgb::grey(rng.random_range(0.08..0.3)),
            )
        });
        let probe_present = chance(&mut rng, self.probe_probability);
        let probe = probe_present.then(|| {
            let side = rng.random_range(0..3);
            let border_pixel = match side {
                0 => Point2::new(
                    rng.random_range(0.2..0.9) * width as f64,
                    height as f64 * 1.05,
                ),
                1 => Point2::new(
                    -0.05 * width as f64,
                    rng.random_range(0.5..1.0) * height as f64,
                ),
                _ => Point2::new(
                    width as f64 * 1.05,
                    rng.random_range(0.5..1.0) * height as f64,
                ),
            };
            let n = camera.normalize_ideal(border_pixel);
            let base_depth = rng.random_range(0.4..1.2) * scale.max(0.3);
            let base = Vector3::new(n.x, n.y, 1.0) * base_depth;
            let reach = uniform(&mut rng, self.probe_reach);
            let tip = base + (position - base) * reach;
            Cylinder {
                start: base,
                end: tip,
                radius: geometry.inner_radius() * rng.random_range(0.3..0.5),
                albedo: Rgb::grey(rng.random_range(0.25..0.6)),
                specular: rng.random_range(0.2..0.8),
            }
        });

        // Sensor.
        let motion = if chance(&mut rng, self.motion_probability) {
            uniform(&mut rng, self.motion)
        } else {
            0.0
        };
        let jpeg_quality = chance(&mut rng, self.jpeg_probability)
            .then(|| rng.random_range(self.jpeg_quality[0]..=self.jpeg_quality[1]));
        let mut read_noise = uniform(&mut rng, self.read_noise) as f32;
        if low_light {
            read_noise *= 1.5;
        }
        let sensor = Sensor {
            read_noise,
            shot_noise: uniform(&mut rng, self.shot_noise) as f32,
            defocus_px: uniform(&mut rng, self.defocus) as f32,
            motion_px: motion as f32,
            motion_angle: rng.random_range(0.0..std::f32::consts::PI),
            gamma: uniform(&mut rng, self.gamma) as f32,
            jpeg_quality,
        };
        let scene = Scene {
            geometry: dims,
            position,
            axis,
            roll,
            appearance,
            lighting,
            world_up: up,
            background,
            hose,
            probe,
            sensor,
            noise_seed: hash(&[seed, index, NOISE_STREAM]),
        };
        let conditions = Conditions {
            scenario: self.name.clone(),
            distance_m: position.norm(),
            tilt_deg: tilt.to_degrees(),
            glare,
            low_light,
            probe: probe_present,
            tanker: tanker_present,
            motion_px: motion,
            jpeg_quality,
        };
        Ok((scene, conditions))
    }
}

fn sample_tanker<R: Rng>(
    rng: &mut R,
    up: &Vector3<f64>,
    forward: &Vector3<f64>,
    east: &Vector3<f64>,
    distance: f64,
) -> Tanker {
    // The tanker flies ahead and above; the drogue trails from its wing pod.
    let ahead = distance + rng.random_range(8.0..30.0);
    let above = rng.random_range(4.0..12.0);
    let lateral = rng.random_range(-14.0..14.0);
    let centre = forward * ahead + up * above + east * lateral;
    let radius = rng.random_range(1.6..2.6);
    let fuselage = Cylinder {
        start: centre - forward * 20.0,
        end: centre + forward * 25.0,
        radius,
        albedo: Rgb::grey(rng.random_range(0.35..0.6)),
        specular: 0.3,
    };
    let side = if rng.random_range(0.0..1.0) < 0.5 {
        1.0
    } else {
        -1.0
    };
    let span = rng.random_range(15.0..24.0);
    let root_chord = rng.random_range(5.0..8.0);
    let tip_chord = root_chord * rng.random_range(0.3..0.5);
    let sweep = rng.random_range(3.0..8.0);
    let root_le = centre + forward * (root_chord * 0.5) - up * (radius * 0.6);
    let tip_le = root_le + east * (side * span) - forward * sweep + up * rng.random_range(0.5..2.0);
    let wing = [
        root_le,
        tip_le,
        tip_le - forward * tip_chord,
        root_le - forward * root_chord,
    ];
    let pod_centre = root_le + east * (side * span * 0.6)
        - forward * (sweep * 0.6 + root_chord * 0.4)
        - up * 1.0;
    Tanker {
        fuselage,
        wing,
        wing_albedo: Rgb::grey(rng.random_range(0.3..0.55)),
        pod: Cylinder {
            start: pod_centre - forward * 2.0,
            end: pod_centre + forward * 2.0,
            radius: 0.45,
            albedo: Rgb::grey(rng.random_range(0.3..0.6)),
            specular: 0.4,
        },
    }
}

fn sample_room<R: Rng>(
    rng: &mut R,
    position: &Vector3<f64>,
    axis: &Vector3<f64>,
    up: &Vector3<f64>,
    scale: f64,
    seed: i32,
) -> Room {
    // Robot 1's last link behind the drogue, and its upper arm rising from the floor.
    let wrist = position - axis * (0.15 * scale / 0.3 + 0.05);
    let elbow = wrist - axis * rng.random_range(0.3..0.6) + up * rng.random_range(0.2..0.5);
    let orange = Rgb([0.85, rng.random_range(0.35..0.5), 0.05]);
    let link = |a: Vector3<f64>, b: Vector3<f64>, r: f64| Cylinder {
        start: a,
        end: b,
        radius: r,
        albedo: orange,
        specular: 0.4,
    };
    let floor_depth = rng.random_range(0.8..1.4);
    let base = elbow - up * (floor_depth + elbow.dot(up));
    Room {
        wall_distance: position.z + rng.random_range(1.5..4.0),
        wall: Rgb::grey(rng.random_range(0.5..0.85)).tint(Rgb([
            1.0,
            rng.random_range(0.95..1.0),
            rng.random_range(0.85..1.0),
        ])),
        floor_depth,
        floor: Rgb::grey(rng.random_range(0.3..0.55)),
        seed,
        clutter: vec![link(wrist, elbow, 0.06), link(elbow, base, 0.09)],
    }
}
