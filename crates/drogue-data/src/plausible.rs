//! Warnings for values that are legal but odd: most often a unit mistake (a focal length in
//! metres, radii in millimetres) that would otherwise give a silently wrong position.

use drogue_geometry::{Camera, DrogueGeometry};

/// A number as a person reads it in a message: as Rust shows it, except that a very large
/// or very small one is in scientific notation (Rust writes `1e300` as 301 digits).
///
/// ```
/// assert_eq!(drogue_data::readable(1e300), "1e300");
/// assert_eq!(drogue_data::readable(2.5e-9), "2.5e-9");
/// assert_eq!(drogue_data::readable(1333.5), "1333.5");
/// assert_eq!(drogue_data::readable(f64::NAN), "NaN");
/// ```
pub fn readable(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && v != 0.0 && !(1e-5..1e15).contains(&a) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// What looks wrong about a camera's values, one message each (none: nothing odd).
///
/// ```
/// use drogue_geometry::{Camera, Intrinsics};
/// let metres = Camera::new(Intrinsics { fx: 0.005, fy: 0.005, cx: 640.0, cy: 480.0 }, None).unwrap();
/// assert!(drogue_data::camera_warnings(&metres)[0].contains("pixels"));
/// assert!(drogue_data::camera_warnings(&Camera::platform_default()).is_empty());
/// ```
pub fn camera_warnings(camera: &Camera) -> Vec<String> {
    let k = camera.intrinsics();
    let mut out = Vec::new();
    if k.fx.min(k.fy) < 50.0 {
        out.push(format!(
            "focal length fx = {}, fy = {}: expected pixels (the focal length over the pixel pitch, typically 300–5000); a value this small is often metres or millimetres",
            readable(k.fx),
            readable(k.fy)
        ));
    } else if k.fx.max(k.fy) > 100_000.0 {
        out.push(format!(
            "focal length fx = {}, fy = {} pixels is unusually long (typically 300–5000)",
            readable(k.fx),
            readable(k.fy)
        ));
    }
    if k.fx > 0.0 && k.fy > 0.0 && (k.fx / k.fy).max(k.fy / k.fx) > 1.5 {
        out.push(format!(
            "fx = {} and fy = {} differ by more than half: square pixels have equal ones",
            readable(k.fx),
            readable(k.fy)
        ));
    }
    if let Some([w, h]) = camera.image_size() {
        let (w, h) = (f64::from(w), f64::from(h));
        if !(0.0..=w).contains(&k.cx) || !(0.0..=h).contains(&k.cy) {
            out.push(format!(
                "principal point ({}, {}) lies outside the {w}×{h} image",
                readable(k.cx),
                readable(k.cy)
            ));
        }
    }
    out
}

/// What looks wrong about a drogue geometry's values (metres), one message each.
///
/// ```
/// let mm = drogue_geometry::DrogueGeometry::new(40.0, 300.0, 250.0).unwrap();
/// assert!(drogue_data::geometry_warnings(&mm)[0].contains("metres"));
/// assert!(drogue_data::geometry_warnings(&Default::default()).is_empty());
/// ```
pub fn geometry_warnings(geometry: &DrogueGeometry) -> Vec<String> {
    let r = geometry.outer_radius();
    if r > 3.0 {
        vec![format!(
            "a rim radius of {} m: expected metres (a refuelling drogue's rim is about 0.3 m); a value this large is often millimetres",
            readable(r)
        )]
    } else if r < 0.02 {
        vec![format!(
            "a rim radius of {} m is unusually small (a refuelling drogue's rim is about 0.3 m; a 1/3-scale model's 0.1 m)",
            readable(r)
        )]
    } else {
        Vec::new()
    }
}
