//! Camera files: the project's JSON (DESIGN §6) and ROS `camera_info` YAML.
//!
//! Project JSON: `{"fx": …, "fy": …, "cx": …, "cy": …, "distortion": [k1, k2, p1, p2, k3],
//! "width": …, "height": …}`; `distortion` (4 or 5 coefficients, OpenCV's order), `width`
//! and `height` are optional. The same object is an image's `camera` in a dataset.
//!
//! ROS YAML: the `camera_calibration_parsers` file that ROS calibration writes
//! (`image_width`, `image_height`, `camera_matrix: {rows, cols, data}`, `distortion_model`,
//! `distortion_coefficients: {rows, cols, data}`), or a dumped `sensor_msgs/CameraInfo`
//! message (`width`, `height`, `K`/`k`, `D`/`d`, `distortion_model`). Only the `plumb_bob`
//! model (and `rational_polynomial` with k4 = k5 = k6 = 0) is supported; `rectification_matrix`
//! and `projection_matrix` are ignored, since landmarks are measured in the raw image.

use std::path::Path;

use drogue_geometry::{Camera, Distortion, GeometryError, Intrinsics};
use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};
use crate::parse::{TextFormat, format_of, from_json, from_yaml, read_text};

/// The project's camera object, as stored in camera files and dataset images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// OpenCV distortion `[k1, k2, p1, p2]` or `[k1, k2, p1, p2, k3]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distortion: Option<Vec<f64>>,
    /// Image width, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    /// Image height, pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
}

impl CameraSpec {
    /// The spec of a camera (for writing files).
    ///
    /// ```
    /// use drogue_data::CameraSpec;
    /// let spec = CameraSpec::from_camera(&drogue_geometry::Camera::platform_default());
    /// assert_eq!((spec.width, spec.height), (Some(1280), Some(960)));
    /// ```
    pub fn from_camera(camera: &Camera) -> Self {
        let k = camera.intrinsics();
        Self {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: camera.distortion().map(|d| d.coefficients().to_vec()),
            width: camera.image_size().map(|s| s[0]),
            height: camera.image_size().map(|s| s[1]),
        }
    }

    /// Validate and build the camera; errors name the field.
    ///
    /// ```
    /// use drogue_data::CameraSpec;
    /// let spec: CameraSpec = serde_json::from_str(r#"{"fx": 800, "fy": 800, "cx": 320, "cy": 240}"#).unwrap();
    /// assert_eq!(spec.to_camera().unwrap().intrinsics().fx, 800.0);
    /// let bad = CameraSpec { fx: -1.0, ..spec };
    /// assert!(bad.to_camera().unwrap_err().to_string().contains("fx"));
    /// ```
    pub fn to_camera(&self) -> std::result::Result<Camera, GeometryError> {
        let distortion = self
            .distortion
            .as_deref()
            .map(Distortion::from_coefficients)
            .transpose()?;
        let camera = Camera::new(
            Intrinsics {
                fx: self.fx,
                fy: self.fy,
                cx: self.cx,
                cy: self.cy,
            },
            distortion,
        )?;
        match (self.width, self.height) {
            (Some(w), Some(h)) => camera.with_image_size(w, h),
            (None, None) => Ok(camera),
            _ => Err(GeometryError::InconsistentParameters(
                "give both `width` and `height`, or neither".into(),
            )),
        }
    }
}

/// Map a geometry validation error to a file error naming the field.
pub(crate) fn field_error(path: &Path, error: GeometryError) -> DataError {
    match &error {
        GeometryError::InvalidParameter { name, .. } => {
            DataError::invalid(path, name, error.to_string())
        }
        _ => DataError::invalid(path, "", error.to_string()),
    }
}

#[derive(Debug, Deserialize)]
struct RosMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct RosCameraInfo {
    // camera_calibration_parsers file
    image_width: Option<u32>,
    image_height: Option<u32>,
    camera_matrix: Option<RosMatrix>,
    distortion_coefficients: Option<RosMatrix>,
    // sensor_msgs/CameraInfo message (ROS 1 upper case, ROS 2 lower case)
    width: Option<u32>,
    height: Option<u32>,
    #[serde(alias = "k")]
    #[serde(rename = "K")]
    k_flat: Option<Vec<f64>>,
    #[serde(alias = "d")]
    #[serde(rename = "D")]
    d_flat: Option<Vec<f64>>,
    distortion_model: Option<String>,
}

fn ros_matrix(path: &Path, field: &str, m: &RosMatrix) -> Result<Vec<f64>> {
    if m.rows * m.cols != m.data.len() {
        return Err(DataError::invalid(
            path,
            field,
            format!(
                "rows × cols = {} × {} but data has {} values",
                m.rows,
                m.cols,
                m.data.len()
            ),
        ));
    }
    Ok(m.data.clone())
}

fn from_ros(path: &Path, info: RosCameraInfo) -> Result<Camera> {
    let (k, k_field) = match (&info.camera_matrix, &info.k_flat) {
        (Some(m), _) => {
            if (m.rows, m.cols) != (3, 3) {
                return Err(DataError::invalid(
                    path,
                    "camera_matrix",
                    format!("expected a 3×3 matrix, got {}×{}", m.rows, m.cols),
                ));
            }
            (ros_matrix(path, "camera_matrix", m)?, "camera_matrix")
        }
        (None, Some(k)) => (k.clone(), "K"),
        (None, None) => {
            return Err(DataError::invalid(
                path,
                "camera_matrix",
                "missing: a ROS camera file needs `camera_matrix` (or `K`)",
            ));
        }
    };
    if k.len() != 9 {
        return Err(DataError::invalid(
            path,
            k_field,
            format!("expected 9 values, got {}", k.len()),
        ));
    }
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(DataError::invalid(
            path,
            k_field,
            "expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] (skew is not supported)",
        ));
    }
    let d_field = if info.distortion_coefficients.is_some() {
        "distortion_coefficients"
    } else {
        "D"
    };
    let d = match (&info.distortion_coefficients, &info.d_flat) {
        (Some(m), _) => ros_matrix(path, d_field, m)?,
        (None, Some(d)) => d.clone(),
        (None, None) => Vec::new(),
    };
    let model = info.distortion_model.as_deref().unwrap_or("plumb_bob");
    let coefficients: Option<Vec<f64>> = match model {
        _ if d.iter().all(|c| *c == 0.0) => None,
        "plumb_bob" => Some(d.clone()),
        "rational_polynomial" if d.len() == 8 && d[5..].iter().all(|c| *c == 0.0) => {
            Some(d[..5].to_vec())
        }
        "rational_polynomial" => {
            return Err(DataError::invalid(
                path,
                d_field,
                "rational_polynomial with non-zero k4, k5, k6 is not supported (use plumb_bob)",
            ));
        }
        other => {
            return Err(DataError::invalid(
                path,
                "distortion_model",
                format!("`{other}` is not supported (expected plumb_bob)"),
            ));
        }
    };
    let spec = CameraSpec {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion: coefficients,
        width: info.image_width.or(info.width).filter(|w| *w > 0),
        height: info.image_height.or(info.height).filter(|h| *h > 0),
    };
    let spec = match (spec.width, spec.height) {
        (Some(_), Some(_)) => spec,
        _ => CameraSpec {
            width: None,
            height: None,
            ..spec
        },
    };
    spec.to_camera().map_err(|e| match e {
        GeometryError::InvalidParameter { name, .. } => {
            let field = if d_field == "D" { "K" } else { "camera_matrix" };
            let field = if ["k1", "k2", "p1", "p2", "k3"].contains(&name) {
                d_field
            } else {
                field
            };
            DataError::invalid(path, field, e.to_string())
        }
        other => DataError::invalid(path, d_field, other.to_string()),
    })
}

/// Load a camera file: `.json` (the project's format) or `.yaml`/`.yml` (ROS).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("camera.yaml");
/// std::fs::write(&path, "image_width: 1280\nimage_height: 960\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [1333.3, 0, 639.5, 0, 1333.3, 479.5, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.1, 0.01, 0, 0, 0]\n").unwrap();
/// let camera = drogue_data::load_camera(&path).unwrap();
/// assert_eq!(camera.intrinsics().cy, 479.5);
/// assert_eq!(camera.distortion().unwrap().k1, -0.1);
/// ```
pub fn load_camera(path: &Path) -> Result<Camera> {
    let format = format_of(
        path,
        "a .json camera file or a .yaml/.yml ROS camera_info file",
    )?;
    let text = read_text(path)?;
    match format {
        TextFormat::Json => {
            let spec: CameraSpec = from_json(path, &text, 0)?;
            spec.to_camera().map_err(|e| field_error(path, e))
        }
        TextFormat::Yaml => {
            let info: RosCameraInfo = from_yaml(path, &text)?;
            from_ros(path, info)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn json_camera_with_distortion() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            &dir,
            "c.json",
            r#"{"fx": 900, "fy": 901, "cx": 640, "cy": 480, "distortion": [-0.2, 0.05, 0.001, 0.0]}"#,
        );
        let c = load_camera(&p).unwrap();
        assert_eq!(c.distortion().unwrap().p1, 0.001);
        assert_eq!(c.distortion().unwrap().k3, 0.0);
    }

    #[test]
    fn json_errors_name_the_file_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (
                r#"{"fx": 900, "fy": 0, "cx": 640, "cy": 480}"#,
                "field `fy`",
            ),
            (r#"{"fx": 900, "fy": 900, "cx": 640}"#, "missing field `cy`"),
            (
                "{\"fx\": 900,\n \"fy\": \"a\", \"cx\": 640, \"cy\": 480}",
                ":2:",
            ),
            (
                r#"{"fx": 900, "fy": 900, "cx": 640, "cy": 480, "focal": 1}"#,
                "unknown field `focal`",
            ),
            (
                r#"{"fx": 900, "fy": 900, "cx": 640, "cy": 480, "distortion": [0.1]}"#,
                "4 or 5 coefficients",
            ),
            (
                r#"{"fx": 1e999, "fy": 900, "cx": 640, "cy": 480}"#,
                "c.json:1:",
            ),
            (
                r#"{"fx": 900, "fy": 900, "cx": 640, "cy": 480, "width": 10}"#,
                "both `width` and `height`",
            ),
            ("{\"fx\": 9", "EOF"),
        ];
        for (text, expected) in cases {
            let p = write(&dir, "c.json", text);
            let message = load_camera(&p).unwrap_err().to_string();
            assert!(message.contains("c.json"), "{message}");
            assert!(
                message.contains(expected),
                "`{text}` gave `{message}`, expected `{expected}`"
            );
        }
    }

    #[test]
    fn ros_calibration_file_and_message_forms() {
        let dir = tempfile::tempdir().unwrap();
        let file = "image_width: 640\nimage_height: 480\ncamera_name: narrow\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500.0, 0.0, 320.5, 0.0, 501.0, 240.5, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.3, 0.1, 0.001, -0.002, 0.0]\nrectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n";
        let c = load_camera(&write(&dir, "a.yaml", file)).unwrap();
        assert_eq!(c.intrinsics().fy, 501.0);
        assert_eq!(c.image_size(), Some([640, 480]));
        assert_eq!(c.distortion().unwrap().p2, -0.002);
        let message = "height: 480\nwidth: 640\ndistortion_model: rational_polynomial\nD: [-0.3, 0.1, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0]\nK: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]\n";
        let c = load_camera(&write(&dir, "b.yml", message)).unwrap();
        assert_eq!(c.distortion().unwrap().k3, 0.01);
        let ros2 = "k: [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]\nd: []\n";
        assert!(
            load_camera(&write(&dir, "c.yaml", ros2))
                .unwrap()
                .distortion()
                .is_none()
        );
    }

    #[test]
    fn ros_errors_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (
                "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0]\n",
                "field `camera_matrix`",
            ),
            (
                "camera_matrix:\n  rows: 2\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240]\n",
                "3×3",
            ),
            (
                "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [-5, 0, 320, 0, 500, 240, 0, 0, 1]\n",
                "fx",
            ),
            (
                "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 1, 320, 0, 500, 240, 0, 0, 1]\n",
                "skew",
            ),
            (
                "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: equidistant\nD: [0.1, 0, 0, 0]\n",
                "equidistant",
            ),
            ("image_width: 640\n", "missing"),
            ("camera_matrix: [1, 2\n", "a.yaml:"),
            (
                "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, x, 240, 0, 0, 1]\n",
                "camera_matrix.data",
            ),
        ];
        for (text, expected) in cases {
            let message = load_camera(&write(&dir, "a.yaml", text))
                .unwrap_err()
                .to_string();
            assert!(
                message.contains(expected),
                "`{text}` gave `{message}`, expected `{expected}`"
            );
        }
    }

    #[test]
    fn unknown_extension_and_missing_file() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            load_camera(&dir.path().join("c.txt")),
            Err(DataError::UnsupportedFormat { .. })
        ));
        let message = load_camera(&dir.path().join("nope.json"))
            .unwrap_err()
            .to_string();
        assert!(message.contains("nope.json: cannot read"), "{message}");
    }
}
