//! Ray intersection and shading of everything in a scene: the drogue (hub, canopy, rim,
//! ribs, panels), the hose, the probe, the tanker or the room, and the sky.
//!
//! The drogue is intersected in its own frame (origin at the hub centre, +Z_D to the rim):
//! the hub face is the disk `z = 0, ρ ≤ k·r1` whose inner circle `ρ ≤ r1` is the dark
//! opening (the inner landmark contour), and the canopy is the frustum from `(ρ = k·r1,
//! z = 0)` to `(ρ = r2, z = d)`, whose front edge is the rim (the outer landmark contour).
//! Both contours are therefore exact circles of the model, as the ground truth assumes.

use drogue_geometry::nalgebra::{Matrix3, Vector3};
use fastnoise_lite::{FastNoiseLite, FractalType, NoiseType};

use crate::color::Rgb;
use crate::scene::{Background, Cylinder, Scene};

/// Object ids (low 5 bits of a sample's id); the renderer antialiases where ids change.
pub(crate) mod object {
    pub const SKY: u32 = 0;
    pub const GROUND: u32 = 1;
    pub const SUN: u32 = 2;
    pub const HOLE: u32 = 3;
    pub const HUB: u32 = 4;
    pub const CANOPY_INSIDE: u32 = 5;
    pub const CANOPY_OUTSIDE: u32 = 6;
    pub const HOSE: u32 = 7;
    pub const PROBE: u32 = 8;
    pub const FUSELAGE: u32 = 9;
    pub const WING: u32 = 10;
    pub const POD: u32 = 11;
    pub const WALL: u32 = 12;
    pub const FLOOR: u32 = 13;
    pub const CLUTTER: u32 = 14;
}

/// The bits of a sample id that name the object (the rest name texture regions).
pub(crate) const OBJECT_MASK: u32 = 0x1f;

/// Which surfaces can hide a landmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Occluder {
    /// The drogue's own canopy (self-occlusion).
    Canopy,
    /// The probe, the hose, the tanker, room clutter.
    Other,
}

/// A surface hit: distance along the unit ray, unit normal (camera frame), what was hit.
#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f64,
    normal: Vector3<f64>,
    surface: Surface,
}

#[derive(Debug, Clone, Copy)]
enum Surface {
    Hole,
    Hub,
    /// Canopy at a point of the drogue frame, seen from inside or not.
    Canopy {
        point: Vector3<f64>,
        inside: bool,
    },
    Hose,
    /// A cylinder of the scene: index into the prepared list.
    Cylinder(usize),
    Wing,
    Wall {
        point: Vector3<f64>,
    },
    Floor {
        point: Vector3<f64>,
    },
}

/// A scene prepared for tracing: frames, derived radii and noise generators.
pub(crate) struct Prepared<'a> {
    scene: &'a Scene,
    /// Drogue → camera rotation and its transpose.
    rotation: Matrix3<f64>,
    rotation_t: Matrix3<f64>,
    /// Ray origin (the camera centre) in the drogue frame.
    origin_d: Vector3<f64>,
    r1: f64,
    r_face: f64,
    depth: f64,
    /// Canopy radius ρ(z) = a + b·z.
    canopy_a: f64,
    canopy_b: f64,
    /// World horizontal basis (for clouds and ground) and up.
    up: Vector3<f64>,
    east: Vector3<f64>,
    north: Vector3<f64>,
    clouds: FastNoiseLite,
    wear: FastNoiseLite,
    /// Probe, tanker fuselage and pod, room clutter, with their object ids.
    cylinders: Vec<(&'a Cylinder, u32)>,
    sun_cos: f64,
    /// Bounding sphere of hub and canopy (camera frame): centre and squared radius.
    bound_centre: Vector3<f64>,
    bound_radius2: f64,
}

fn noise(seed: i32, frequency: f32, octaves: i32) -> FastNoiseLite {
    let mut n = FastNoiseLite::with_seed(seed);
    n.set_noise_type(Some(NoiseType::OpenSimplex2));
    n.set_fractal_type(Some(FractalType::FBm));
    n.set_fractal_octaves(Some(octaves));
    n.set_frequency(Some(frequency));
    n
}

/// Smallest positive root of `a t² + b t + c = 0` satisfying `accept`.
fn quadratic_roots(a: f64, b: f64, c: f64) -> Option<(f64, f64)> {
    if a.abs() < 1e-300 {
        if b.abs() < 1e-300 {
            return None;
        }
        let t = -c / b;
        return Some((t, t));
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    let (t1, t2) = (q / a, if q != 0.0 { c / q } else { -b / (2.0 * a) });
    Some((t1.min(t2), t1.max(t2)))
}

/// Ray (from the camera centre, unit `dir`) against a capped finite cylinder.
fn cylinder_hit(c: &Cylinder, dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let axis_vec = c.end - c.start;
    let length = axis_vec.norm();
    if length <= 0.0 {
        return None;
    }
    // Early out against the bounding sphere.
    let mid = (c.start + c.end) * 0.5;
    let along = mid.dot(dir);
    if along < -(0.5 * length + c.radius)
        || mid.norm_squared() - along * along > 0.25 * length * length + c.radius * c.radius
    {
        return None;
    }
    let a = axis_vec / length;
    let m = -c.start;
    let d_perp = dir - a * dir.dot(&a);
    let m_perp = m - a * m.dot(&a);
    let mut best: Option<(f64, Vector3<f64>)> = None;
    let mut consider = |t: f64, n: Vector3<f64>| {
        if t > 1e-9 && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, n));
        }
    };
    if let Some((t1, t2)) = quadratic_roots(
        d_perp.dot(&d_perp),
        2.0 * m_perp.dot(&d_perp),
        m_perp.dot(&m_perp) - c.radius * c.radius,
    ) {
        for t in [t1, t2] {
            let p = dir * t;
            let s = (p - c.start).dot(&a);
            if (0.0..=length).contains(&s) {
                let radial = p - c.start - a * s;
                consider(t, radial / c.radius);
            }
        }
    }
    let da = dir.dot(&a);
    if da.abs() > 1e-12 {
        for (centre, n) in [(c.start, -a), (c.end, a)] {
            let t = centre.dot(&a) / da;
            if (dir * t - centre).norm_squared() <= c.radius * c.radius {
                consider(t, n);
            }
        }
    }
    best
}

impl<'a> Prepared<'a> {
    pub(crate) fn new(scene: &'a Scene) -> Self {
        let rotation = scene.drogue_rotation();
        let rotation_t = rotation.transpose();
        let g = scene.geometry;
        let r_face = g.inner_radius * scene.appearance.hub_face_ratio;
        let canopy_b = if g.depth > 0.0 {
            (g.outer_radius - r_face) / g.depth
        } else {
            0.0
        };
        let up = scene.world_up.normalize();
        let forward = {
            let f = Vector3::z() - up * up.z;
            if f.norm() > 1e-6 {
                f.normalize()
            } else {
                Vector3::x()
            }
        };
        let east = up.cross(&forward).normalize();
        let (seed, cylinders) = match &scene.background {
            Background::Sky { seed, tanker, .. } => {
                let mut c: Vec<(&Cylinder, u32)> = Vec::new();
                if let Some(t) = tanker {
                    c.push((&t.fuselage, object::FUSELAGE));
                    c.push((&t.pod, object::POD));
                }
                (*seed, c)
            }
            Background::Room(room) => (
                room.seed,
                room.clutter.iter().map(|c| (c, object::CLUTTER)).collect(),
            ),
        };
        let mut cylinders = cylinders;
        if let Some(p) = &scene.probe {
            cylinders.push((p, object::PROBE));
        }
        Self {
            scene,
            rotation,
            rotation_t,
            origin_d: rotation_t * (-scene.position),
            r1: g.inner_radius,
            r_face,
            depth: g.depth,
            canopy_a: r_face,
            canopy_b,
            up,
            east,
            north: forward,
            clouds: noise(seed, 0.0015, 2),
            wear: noise(scene.appearance.wear_seed, 6.0, 1),
            cylinders,
            sun_cos: (0.27f64).to_radians().cos(),
            bound_centre: scene.position + scene.axis.normalize() * (0.5 * g.depth),
            bound_radius2: g.outer_radius.max(r_face).powi(2) + (0.5 * g.depth).powi(2),
        }
    }

    /// The nearest drogue surface (hub or canopy) along `dir` (`d` is `dir` in the drogue
    /// frame).
    fn drogue_hit(&self, dir: &Vector3<f64>, d: &Vector3<f64>, include_hub: bool) -> Option<Hit> {
        // Early out: the ray misses the sphere around hub and canopy.
        let along = self.bound_centre.dot(dir);
        if self.bound_centre.norm_squared() - along * along > self.bound_radius2 {
            return None;
        }
        let o = self.origin_d;
        let mut best: Option<Hit> = None;
        if include_hub && d.z.abs() > 1e-15 {
            let t = -o.z / d.z;
            let p = o + d * t;
            let rho2 = p.x * p.x + p.y * p.y;
            if t > 1e-9 && rho2 <= self.r_face * self.r_face {
                let normal = if o.z > 0.0 {
                    Vector3::z()
                } else {
                    -Vector3::z()
                };
                best = Some(Hit {
                    t,
                    normal,
                    surface: if rho2 <= self.r1 * self.r1 {
                        Surface::Hole
                    } else {
                        Surface::Hub
                    },
                });
            }
        }
        // Canopy: x² + y² = (a + b z)², 0 ≤ z ≤ d.
        let (a, b) = (self.canopy_a, self.canopy_b);
        let k = a + b * o.z;
        if let Some((t1, t2)) = quadratic_roots(
            d.x * d.x + d.y * d.y - b * b * d.z * d.z,
            2.0 * (o.x * d.x + o.y * d.y - b * k * d.z),
            o.x * o.x + o.y * o.y - k * k,
        ) {
            for t in [t1, t2] {
                if t <= 1e-9 || best.is_some_and(|h| h.t <= t) {
                    continue;
                }
                let p = o + d * t;
                if !(0.0..=self.depth).contains(&p.z) || a + b * p.z < 0.0 {
                    continue;
                }
                // Outward normal direction (x, y, −b·ρ) up to scale.
                let rho = (p.x * p.x + p.y * p.y).sqrt().max(1e-12);
                let outward = Vector3::new(p.x, p.y, -b * rho);
                let inside = d.dot(&outward) > 0.0;
                best = Some(Hit {
                    t,
                    normal: if inside { -outward } else { outward },
                    surface: Surface::Canopy { point: p, inside },
                });
                break;
            }
        }
        // Normals were found in the drogue frame.
        best.map(|h| Hit {
            normal: (self.rotation * h.normal).normalize(),
            ..h
        })
    }

    fn hose_hit(&self, d: &Vector3<f64>) -> Option<Hit> {
        let (radius, length, _) = self.scene.hose?;
        let o = self.origin_d;
        let (t1, t2) = quadratic_roots(
            d.x * d.x + d.y * d.y,
            2.0 * (o.x * d.x + o.y * d.y),
            o.x * o.x + o.y * o.y - radius * radius,
        )?;
        for t in [t1, t2] {
            let p = o + d * t;
            if t > 1e-9 && p.z <= 0.0 && p.z >= -length {
                let n = Vector3::new(p.x, p.y, 0.0) / radius;
                return Some(Hit {
                    t,
                    normal: self.rotation * n,
                    surface: Surface::Hose,
                });
            }
        }
        None
    }

    fn scenery_hit(&self, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (i, (c, _)) in self.cylinders.iter().enumerate() {
            if let Some((t, n)) = cylinder_hit(c, dir) {
                if best.is_none_or(|b| t < b.t) {
                    best = Some(Hit {
                        t,
                        normal: n,
                        surface: Surface::Cylinder(i),
                    });
                }
            }
        }
        if let Background::Sky {
            tanker: Some(t), ..
        } = &self.scene.background
        {
            if let Some(h) = quad_hit(&t.wing, dir) {
                if best.is_none_or(|b| h.0 < b.t) {
                    best = Some(Hit {
                        t: h.0,
                        normal: h.1,
                        surface: Surface::Wing,
                    });
                }
            }
        }
        best
    }

    fn nearest(&self, dir: &Vector3<f64>) -> Option<Hit> {
        let d = self.rotation_t * dir;
        let mut best = self.drogue_hit(dir, &d, true);
        for h in [self.hose_hit(&d), self.scenery_hit(dir)]
            .into_iter()
            .flatten()
        {
            if best.is_none_or(|b| h.t < b.t) {
                best = Some(h);
            }
        }
        best
    }

    /// Distance along `dir` to the nearest surface of the given kind (for landmark
    /// visibility): the canopy alone, or everything that is not the drogue.
    pub(crate) fn occluder_distance(&self, dir: &Vector3<f64>, kind: Occluder) -> Option<f64> {
        let d = self.rotation_t * dir;
        match kind {
            Occluder::Canopy => self.drogue_hit(dir, &d, false).map(|h| h.t),
            Occluder::Other => {
                let mut t: Option<f64> = None;
                for h in [self.hose_hit(&d), self.scenery_hit(dir)]
                    .into_iter()
                    .flatten()
                {
                    t = Some(t.map_or(h.t, |x: f64| x.min(h.t)));
                }
                t
            }
        }
    }

    /// Radiance and object id seen along the unit ray `dir`.
    pub(crate) fn trace(&self, dir: &Vector3<f64>) -> (Rgb, u32) {
        self.trace_objects(dir)
            .unwrap_or_else(|| self.background(dir))
    }

    /// Radiance and id of the nearest object along `dir`, or `None` where the ray reaches
    /// the background (sky and ground, or the room's far wall).
    pub(crate) fn trace_objects(&self, dir: &Vector3<f64>) -> Option<(Rgb, u32)> {
        self.nearest(dir).map(|hit| self.shade(dir, &hit))
    }

    /// Whether the background is smooth enough at `id` to be interpolated between samples
    /// (sky, ground, and one wall panel or floor tile: the id names the panel or tile, so
    /// seams are never interpolated across).
    pub(crate) fn smooth_background(id: u32) -> bool {
        matches!(
            id & OBJECT_MASK,
            object::SKY | object::GROUND | object::WALL | object::FLOOR
        )
    }

    fn light(
        &self,
        albedo: Rgb,
        normal: &Vector3<f64>,
        dir: &Vector3<f64>,
        specular: f32,
        translucent: bool,
    ) -> Rgb {
        let l = &self.scene.lighting;
        let sun = l.sun_direction;
        let n_dot_l = normal.dot(&sun) as f32;
        let mut diffuse = l.ambient + l.sun * n_dot_l.max(0.0);
        if translucent {
            diffuse += 0.35 * l.sun * (-n_dot_l).max(0.0);
        }
        let mut c = albedo * diffuse;
        if specular > 0.0 && n_dot_l > 0.0 {
            let h = (sun - dir).normalize();
            let s = (normal.dot(&h).max(0.0) as f32).powi(40);
            c += Rgb::grey(specular * l.sun * s);
        }
        c
    }

    fn shade(&self, dir: &Vector3<f64>, hit: &Hit) -> (Rgb, u32) {
        let a = &self.scene.appearance;
        match hit.surface {
            Surface::Hole => (
                self.light(a.hole, &hit.normal, dir, 0.0, false),
                object::HOLE,
            ),
            Surface::Hub => (
                self.light(a.hub, &hit.normal, dir, a.metal_specular, false),
                object::HUB,
            ),
            Surface::Canopy { point, inside } => {
                let s = if self.depth > 0.0 {
                    point.z / self.depth
                } else {
                    1.0
                };
                let theta = point.y.atan2(point.x);
                // Position around the canopy in panels: 0 ≤ x < ribs.
                let turns = if theta < 0.0 {
                    theta + std::f64::consts::TAU
                } else {
                    theta
                } / std::f64::consts::TAU;
                let x = turns * a.ribs as f64;
                let u = x - x.floor(); // 0..1 across a panel
                let panel = (x as u32) % 2;
                let rib = u < 0.5 * a.rib_width || u > 1.0 - 0.5 * a.rib_width;
                let band = if s > 1.0 - a.rim_width {
                    2
                } else if a.stripe.is_some_and(|(s0, s1, _)| s >= s0 && s <= s1) {
                    1
                } else {
                    0
                };
                let mut albedo = if !inside {
                    a.exterior
                } else if band == 2 {
                    a.rim
                } else if rib {
                    a.rib
                } else if band == 1 {
                    a.stripe.map_or(a.panels[panel as usize], |(_, _, c)| c)
                } else {
                    a.panels[panel as usize]
                };
                if a.wear > 0.0 {
                    let w = self
                        .wear
                        .get_noise_2d((theta * 0.5) as f32, (s * 2.0) as f32);
                    albedo = albedo * (1.0 - a.wear * 0.5 * (w + 1.0) * 0.6);
                }
                let id = if inside {
                    object::CANOPY_INSIDE
                } else {
                    object::CANOPY_OUTSIDE
                } | (panel << 5)
                    | (u32::from(rib) << 6)
                    | (band << 7);
                (
                    self.light(albedo, &hit.normal, dir, a.fabric_specular, true),
                    id,
                )
            }
            Surface::Hose => {
                let c = self.scene.hose.map_or(Rgb::grey(0.1), |h| h.2);
                (self.light(c, &hit.normal, dir, 0.3, false), object::HOSE)
            }
            Surface::Cylinder(i) => {
                let (c, id) = self.cylinders[i];
                (
                    self.light(c.albedo, &hit.normal, dir, c.specular, false),
                    id,
                )
            }
            Surface::Wing => {
                let albedo = match &self.scene.background {
                    Background::Sky {
                        tanker: Some(t), ..
                    } => t.wing_albedo,
                    _ => Rgb::grey(0.5),
                };
                let n = if hit.normal.dot(dir) > 0.0 {
                    -hit.normal
                } else {
                    hit.normal
                };
                (self.light(albedo, &n, dir, 0.2, false), object::WING)
            }
            Surface::Wall { point } => {
                let Background::Room(room) = &self.scene.background else {
                    return (Rgb::BLACK, object::WALL);
                };
                let x = point.dot(&self.east) as f32;
                let y = point.dot(&self.up) as f32;
                let texture = 0.85 + 0.15 * self.clouds.get_noise_2d(x * 400.0, y * 400.0);
                let (px, py) = ((x * 1.2).floor(), (y * 1.2).floor());
                let seam = (x * 1.2 - px) < 0.01 || (y * 1.2 - py) < 0.01;
                let c = room.wall * if seam { 0.7 } else { texture };
                // The id names the panel, so that interpolation never crosses a seam.
                let panel = ((px as i64 & 7) as u32) << 6 | ((py as i64 & 7) as u32) << 9;
                (
                    self.light(c, &hit.normal, dir, 0.0, false),
                    object::WALL | (u32::from(seam) << 5) | panel,
                )
            }
            Surface::Floor { point } => {
                let Background::Room(room) = &self.scene.background else {
                    return (Rgb::BLACK, object::FLOOR);
                };
                let x = point.dot(&self.east) as f32;
                let y = point.dot(&self.north) as f32;
                let tile = ((x * 2.0).floor() + (y * 2.0).floor()) as i64 % 2 == 0;
                let c = room.floor * if tile { 1.0 } else { 0.85 };
                (
                    self.light(c, &hit.normal, dir, 0.1, false),
                    object::FLOOR | (u32::from(tile) << 5),
                )
            }
        }
    }

    pub(crate) fn background(&self, dir: &Vector3<f64>) -> (Rgb, u32) {
        match &self.scene.background {
            Background::Room(room) => {
                // The far wall or the floor, whichever the ray meets first.
                let mut best: Option<Hit> = None;
                if dir.z > 1e-9 {
                    let t = room.wall_distance / dir.z;
                    best = Some(Hit {
                        t,
                        normal: -Vector3::z(),
                        surface: Surface::Wall { point: dir * t },
                    });
                }
                let down = -dir.dot(&self.up);
                if down > 1e-9 {
                    let t = room.floor_depth / down;
                    if best.is_none_or(|b| t < b.t) {
                        best = Some(Hit {
                            t,
                            normal: self.up,
                            surface: Surface::Floor { point: dir * t },
                        });
                    }
                }
                match best {
                    Some(hit) => self.shade(dir, &hit),
                    None => (room.wall * self.scene.lighting.ambient, object::WALL),
                }
            }
            Background::Sky {
                zenith,
                horizon,
                ground,
                clouds,
                ..
            } => {
                let l = &self.scene.lighting;
                let e = dir.dot(&self.up);
                let sun_cos = dir.dot(&l.sun_direction);
                if e < 0.0 {
                    // Ground far below, fading into haze at the horizon.
                    let t = 2000.0 / (-e).max(1e-3);
                    let p = dir * t;
                    let x = p.dot(&self.east) as f32;
                    let y = p.dot(&self.north) as f32;
                    let texture = 0.8 + 0.2 * self.clouds.get_noise_2d(x * 0.3, y * 0.3);
                    let haze = (-(-e) as f32 * 12.0).exp();
                    let c = (*ground * (texture * (l.ambient + 0.6 * l.sun))).lerp(*horizon, haze);
                    return (c, object::GROUND);
                }
                if sun_cos > self.sun_cos {
                    return (Rgb::grey(40.0 * l.sun), object::SUN);
                }
                let sky = horizon.lerp(*zenith, (e as f32).sqrt().min(1.0));
                let glow = (sun_cos.max(0.0) as f32).powi(64) * 1.5 * l.sun;
                let mut c = sky * (0.6 + 0.6 * l.sun.min(1.5)) + Rgb::grey(glow);
                if *clouds > 0.0 && e > 0.02 {
                    let t = 3000.0 / e;
                    let p = dir * t;
                    let n = self
                        .clouds
                        .get_noise_2d(p.dot(&self.east) as f32, p.dot(&self.north) as f32);
                    let density = ((n + 1.0) * 0.5 - (1.0 - clouds)).clamp(0.0, 0.35) / 0.35;
                    let density = density * (1.0 - (-(e as f32) * 8.0).exp());
                    let cloud = Rgb::grey(0.75 * (l.ambient + 0.8 * l.sun) + 0.3 * glow);
                    c = c.lerp(cloud, density);
                }
                (c, object::SKY)
            }
        }
    }
}

/// Ray against a planar convex quadrilateral.
fn quad_hit(q: &[Vector3<f64>; 4], dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
    let n = (q[1] - q[0]).cross(&(q[3] - q[0]));
    let norm = n.norm();
    if norm <= 0.0 {
        return None;
    }
    let n = n / norm;
    let dn = dir.dot(&n);
    if dn.abs() < 1e-12 {
        return None;
    }
    let t = q[0].dot(&n) / dn;
    if t <= 0.0 {
        return None;
    }
    let p = dir * t;
    let mut sign = 0.0;
    for i in 0..4 {
        let e = q[(i + 1) % 4] - q[i];
        let s = e.cross(&(p - q[i])).dot(&n);
        if sign == 0.0 {
            sign = s.signum();
        } else if s * sign < 0.0 {
            return None;
        }
    }
    Some((t, n))
}
