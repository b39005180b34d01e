//! What is in a synthetic image: the drogue and its look, the light, the background, the
//! occluders and the sensor. Everything is in the camera frame (DESIGN §2, metres).

use drogue_geometry::nalgebra::{Matrix3, Vector3};
use drogue_geometry::{DrogueGeometry, DroguePose};
use serde::{Deserialize, Serialize};

use crate::color::Rgb;

/// The drogue's materials and proportions beyond the three measured dimensions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrogueAppearance {
    /// Outer radius of the metal hub face, as a multiple of the dark circle's radius r1.
    /// The canopy starts there.
    pub hub_face_ratio: f64,
    /// The dark inner circle (the reception coupling's opening).
    pub hole: Rgb,
    /// The metal hub face.
    pub hub: Rgb,
    /// Number of ribs (and of fabric panels).
    pub ribs: u32,
    /// Angular width of a rib as a fraction of the panel angle.
    pub rib_width: f64,
    /// Rib colour.
    pub rib: Rgb,
    /// Alternating panel colours.
    pub panels: [Rgb; 2],
    /// A circumferential stripe, as a band of the canopy's slant (0 = hub, 1 = rim).
    pub stripe: Option<(f64, f64, Rgb)>,
    /// The rim band's width as a fraction of the slant.
    pub rim_width: f64,
    /// The rim band's colour.
    pub rim: Rgb,
    /// The canopy's outside colour.
    pub exterior: Rgb,
    /// Amount of wear and dirt, 0 (new) to 1 (heavily soiled).
    pub wear: f32,
    /// Seed of the wear pattern.
    pub wear_seed: i32,
    /// Specular strength of the fabric.
    pub fabric_specular: f32,
    /// Specular strength of the metal hub.
    pub metal_specular: f32,
}

/// Sun and sky light.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lighting {
    /// Unit vector from the scene towards the sun (or the main lamp), camera frame.
    pub sun_direction: Vector3<f64>,
    /// Sun irradiance on a surface facing it.
    pub sun: f32,
    /// Diffuse sky (or room) light from every direction.
    pub ambient: f32,
    /// The camera's exposure: radiance × exposure = pixel value before the tone curve.
    pub exposure: f32,
    /// Veiling glare around a bright sun in or near the view (0 none, 1 strong).
    pub glare: f32,
}

/// A finite cylinder (camera frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cylinder {
    /// Centre of one end.
    pub start: Vector3<f64>,
    /// Centre of the other end.
    pub end: Vector3<f64>,
    /// Radius.
    pub radius: f64,
    /// Colour.
    pub albedo: Rgb,
    /// Specular strength.
    pub specular: f32,
}

/// The tanker seen from below and behind: fuselage, one wing, the refuelling pod.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tanker {
    /// The fuselage.
    pub fuselage: Cylinder,
    /// The wing as a planar quadrilateral (root leading, tip leading, tip trailing, root
    /// trailing edge points).
    pub wing: [Vector3<f64>; 4],
    /// The wing's colour.
    pub wing_albedo: Rgb,
    /// The refuelling pod under the wing.
    pub pod: Cylinder,
}

/// An indoor laboratory (the platform experiment): a back wall, a floor, robot links.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Distance of the back wall along the optical axis.
    pub wall_distance: f64,
    /// Wall colour.
    pub wall: Rgb,
    /// Height of the floor below the camera (along world down).
    pub floor_depth: f64,
    /// Floor colour.
    pub floor: Rgb,
    /// Seed of the wall and floor texture.
    pub seed: i32,
    /// Robot links and other clutter.
    pub clutter: Vec<Cylinder>,
}

/// What lies behind the drogue.
// One per scene, never in bulk: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Background {
    /// Open sky with optional clouds, horizon and ground, and an optional tanker.
    Sky {
        /// Sky colour at the zenith.
        zenith: Rgb,
        /// Sky colour at the horizon (haze).
        horizon: Rgb,
        /// Ground colour.
        ground: Rgb,
        /// Cloud cover, 0 (clear) to 1 (overcast).
        clouds: f32,
        /// Seed of the cloud and ground texture.
        seed: i32,
        /// The tanker, if in view.
        tanker: Option<Tanker>,
    },
    /// Indoors.
    Room(Box<Room>),
}

/// The sensor's imperfections, applied to the rendered radiance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Standard deviation of additive read noise, in units of full scale (0..1).
    pub read_noise: f32,
    /// Shot noise: variance grows as `shot_noise² × value`.
    pub shot_noise: f32,
    /// Defocus blur: standard deviation of a Gaussian, pixels.
    pub defocus_px: f32,
    /// Motion blur: length of the smear, pixels.
    pub motion_px: f32,
    /// Motion blur direction, radians from +u towards +v.
    pub motion_angle: f32,
    /// Display gamma of the stored image (2.2 ≈ sRGB).
    pub gamma: f32,
    /// JPEG quality of a compression round trip, if any.
    pub jpeg_quality: Option<u8>,
}

impl Sensor {
    /// A perfect sensor: no noise, no blur, gamma 2.2, no compression.
    ///
    /// ```
    /// assert_eq!(drogue_synth::Sensor::ideal().read_noise, 0.0);
    /// ```
    pub fn ideal() -> Self {
        Self {
            read_noise: 0.0,
            shot_noise: 0.0,
            defocus_px: 0.0,
            motion_px: 0.0,
            motion_angle: 0.0,
            gamma: 2.2,
            jpeg_quality: None,
        }
    }
}

/// A complete synthetic scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The drogue's dimensions.
    pub geometry: GeometryDims,
    /// The drogue's pose (hub centre and axis, camera frame).
    pub position: Vector3<f64>,
    /// Unit drogue axis (+Z_D).
    pub axis: Vector3<f64>,
    /// Rotation of the drogue about its axis (where the first rib lies), radians.
    pub roll: f64,
    /// The drogue's look.
    pub appearance: DrogueAppearance,
    /// Light.
    pub lighting: Lighting,
    /// World "up" in the camera frame (sky above, ground below).
    pub world_up: Vector3<f64>,
    /// The background.
    pub background: Background,
    /// The refuelling hose: radius and length, trailing from the hub along −Z_D.
    pub hose: Option<(f64, f64, Rgb)>,
    /// The receiver's probe, entering the view towards the drogue.
    pub probe: Option<Cylinder>,
    /// The sensor.
    pub sensor: Sensor,
    /// Seed of the per-pixel noise (differs per sample).
    pub noise_seed: u64,
}

/// The drogue's three dimensions in metres (serialisable twin of [`DrogueGeometry`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeometryDims {
    /// r1.
    pub inner_radius: f64,
    /// r2.
    pub outer_radius: f64,
    /// d.
    pub depth: f64,
}

impl GeometryDims {
    /// From a validated geometry.
    ///
    /// ```
    /// let g = drogue_synth::GeometryDims::from(&drogue_geometry::DrogueGeometry::default());
    /// assert_eq!(g.depth, 0.25);
    /// ```
    pub fn from(g: &DrogueGeometry) -> Self {
        Self {
            inner_radius: g.inner_radius(),
            outer_radius: g.outer_radius(),
            depth: g.depth(),
        }
    }

    /// Back to a validated geometry.
    ///
    /// ```
    /// let g = drogue_geometry::DrogueGeometry::default();
    /// assert_eq!(drogue_synth::GeometryDims::from(&g).to_geometry().unwrap(), g);
    /// ```
    pub fn to_geometry(&self) -> drogue_geometry::Result<DrogueGeometry> {
        DrogueGeometry::new(self.inner_radius, self.outer_radius, self.depth)
    }
}

impl Scene {
    /// The drogue's pose as the geometry crate's type.
    ///
    /// ```
    /// # let scene = drogue_synth::Scene::example();
    /// assert!(scene.pose().unwrap().position.z > 0.0);
    /// ```
    pub fn pose(&self) -> drogue_geometry::Result<DroguePose> {
        DroguePose::new(self.position, self.axis)
    }

    /// Rotation from the drogue frame to the camera frame: columns X_D, Y_D, Z_D (= axis),
    /// with X_D turned by `roll` about the axis.
    ///
    /// ```
    /// # let scene = drogue_synth::Scene::example();
    /// let r = scene.drogue_rotation();
    /// assert!((r.column(2) - scene.axis).norm() < 1e-12);
    /// assert!((r.determinant() - 1.0).abs() < 1e-12);
    /// ```
    pub fn drogue_rotation(&self) -> Matrix3<f64> {
        let z = self.axis.normalize();
        let helper = if z.y.abs() < 0.9 {
            Vector3::y()
        } else {
            Vector3::x()
        };
        let x0 = helper.cross(&z).normalize();
        let y0 = z.cross(&x0);
        let (s, c) = self.roll.sin_cos();
        let x = x0 * c + y0 * s;
        let y = z.cross(&x);
        Matrix3::from_columns(&[x, y, z])
    }

    /// A simple, valid scene for examples and tests: the full-size drogue 8 m ahead, tilted
    /// 20°, clear sky, no occluders, an ideal sensor.
    ///
    /// ```
    /// let s = drogue_synth::Scene::example();
    /// assert_eq!(s.geometry.outer_radius, 0.30);
    /// ```
    pub fn example() -> Self {
        let tilt = 20f64.to_radians();
        Self {
            geometry: GeometryDims::from(&DrogueGeometry::default()),
            position: Vector3::new(0.3, -0.2, 8.0),
            axis: Vector3::new(tilt.sin(), 0.0, -tilt.cos()),
            roll: 0.3,
            appearance: DrogueAppearance {
                hub_face_ratio: 1.4,
                hole: Rgb::grey(0.03),
                hub: Rgb::grey(0.55),
                ribs: 16,
                rib_width: 0.08,
                rib: Rgb::grey(0.25),
                panels: [Rgb([0.85, 0.85, 0.82]), Rgb([0.75, 0.74, 0.70])],
                stripe: Some((0.55, 0.7, Rgb([0.8, 0.2, 0.1]))),
                rim_width: 0.06,
                rim: Rgb::grey(0.9),
                exterior: Rgb::grey(0.6),
                wear: 0.2,
                wear_seed: 1,
                fabric_specular: 0.05,
                metal_specular: 0.6,
            },
            lighting: Lighting {
                sun_direction: Vector3::new(0.3, -0.8, -0.5).normalize(),
                sun: 1.0,
                ambient: 0.35,
                exposure: 0.8,
                glare: 0.0,
            },
            world_up: -Vector3::y(),
            background: Background::Sky {
                zenith: Rgb([0.25, 0.42, 0.75]),
                horizon: Rgb([0.7, 0.78, 0.88]),
                ground: Rgb([0.3, 0.33, 0.25]),
                clouds: 0.3,
                seed: 1,
                tanker: None,
            },
            hose: Some((0.05, 6.0, Rgb::grey(0.15))),
            probe: None,
            sensor: Sensor::ideal(),
            noise_seed: 1,
        }
    }

    /// The camera that a scene's image is seen with must be valid; this checks the scene's
    /// own values (geometry, pose, appearance ranges).
    ///
    /// ```
    /// assert!(drogue_synth::Scene::example().validate().is_ok());
    /// ```
    pub fn validate(&self) -> Result<(), String> {
        self.geometry.to_geometry().map_err(|e| e.to_string())?;
        self.pose().map_err(|e| e.to_string())?;
        let a = &self.appearance;
        if !(a.hub_face_ratio >= 1.0
            && a.hub_face_ratio * self.geometry.inner_radius < self.geometry.outer_radius)
        {
            return Err(format!(
                "hub_face_ratio {} must be ≥ 1 and keep the hub face inside the rim",
                a.hub_face_ratio
            ));
        }
        if a.ribs == 0 {
            return Err("the canopy needs at least one rib".into());
        }
        Ok(())
    }
}
