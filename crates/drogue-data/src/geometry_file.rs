//! Drogue geometry files: `{"inner_radius": …, "outer_radius": …, "depth": …}` in metres.

use std::path::Path;

use drogue_geometry::{DrogueGeometry, GeometryError};
use serde::{Deserialize, Serialize};

use crate::camera_file::field_error;
use crate::error::{DataError, Result};
use crate::parse::{from_json, read_text};

/// The geometry file's object.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometrySpec {
    /// Hub (inner circle) radius r1, metres.
    pub inner_radius: f64,
    /// Canopy rim (outer circle) radius r2, metres.
    pub outer_radius: f64,
    /// Distance d between the two circles' planes, metres.
    pub depth: f64,
}

impl GeometrySpec {
    /// The spec of a geometry (for writing files).
    ///
    /// ```
    /// let s = drogue_data::GeometrySpec::from_geometry(&drogue_geometry::DrogueGeometry::default());
    /// assert_eq!(s.depth, 0.25);
    /// ```
    pub fn from_geometry(g: &DrogueGeometry) -> Self {
        Self {
            inner_radius: g.inner_radius(),
            outer_radius: g.outer_radius(),
            depth: g.depth(),
        }
    }

    /// Validate and build the geometry.
    ///
    /// ```
    /// use drogue_data::GeometrySpec;
    /// let g = GeometrySpec { inner_radius: 0.04, outer_radius: 0.1, depth: 0.083 }.to_geometry().unwrap();
    /// assert_eq!(g.outer_radius(), 0.1);
    /// assert!(GeometrySpec { inner_radius: 0.2, outer_radius: 0.1, depth: 0.1 }.to_geometry().is_err());
    /// ```
    pub fn to_geometry(&self) -> std::result::Result<DrogueGeometry, GeometryError> {
        DrogueGeometry::new(self.inner_radius, self.outer_radius, self.depth)
    }
}

/// Load a drogue geometry file (JSON).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("drogue.json");
/// std::fs::write(&path, r#"{"inner_radius": 0.12, "outer_radius": 0.3, "depth": 0.25}"#).unwrap();
/// assert_eq!(drogue_data::load_geometry(&path).unwrap().depth(), 0.25);
/// ```
pub fn load_geometry(path: &Path) -> Result<DrogueGeometry> {
    let text = read_text(path)?;
    let spec: GeometrySpec = from_json(path, &text, 0)?;
    spec.to_geometry().map_err(|e| match e {
        GeometryError::InconsistentParameters(m) => DataError::invalid(path, "outer_radius", m),
        other => field_error(path, other),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_geometry_files_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("g.json");
        for (text, expected) in [
            (
                r#"{"inner_radius": 0, "outer_radius": 0.3, "depth": 0.25}"#,
                "field `inner_radius`",
            ),
            (
                r#"{"inner_radius": 0.12, "outer_radius": -0.3, "depth": 0.25}"#,
                "field `outer_radius`",
            ),
            (
                r#"{"inner_radius": 0.3, "outer_radius": 0.3, "depth": 0.25}"#,
                "must be smaller",
            ),
            (
                r#"{"inner_radius": 0.12, "outer_radius": 0.3, "depth": -0.25}"#,
                "field `depth`",
            ),
            (
                r#"{"inner_radius": 0.12, "outer_radius": 0.3}"#,
                "missing field `depth`",
            ),
            (
                r#"{"inner_radius": 0.12, "outer_radius": 0.3, "depth": 0.25, "r3": 1}"#,
                "unknown field `r3`",
            ),
            (r#""a string""#, "g.json:1:"),
        ] {
            std::fs::write(&p, text).unwrap();
            let message = load_geometry(&p).unwrap_err().to_string();
            assert!(message.contains(expected), "`{text}` gave `{message}`");
        }
    }
}
