//! Landmark files: JSON lines, one frame a line (DESIGN §6):
//! `{"id": …, "bbox": [x, y, w, h], "inner": [[u, v] × 16], "outer": [[u, v] × 32]}`,
//! optionally with the ground truth `"drogue": {"position": [x, y, z], "axis": [x, y, z]}`.
//! Blank lines are skipped. Each line is read on its own: a bad line is reported with its
//! line number and field, and the others are still read.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use drogue_geometry::nalgebra::{Point2, Vector3};
use drogue_geometry::{BoundingBox, DrogueLandmarks, INNER_LANDMARKS, OUTER_LANDMARKS};
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{DataError, Result};
use crate::parse::from_json;

/// Ground truth carried by a landmark line or a dataset annotation (DESIGN §6 `drogue`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DrogueTruth {
    /// The hub centre in the camera frame, metres.
    pub position: [f64; 3],
    /// The drogue axis (+Z_D), unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis: Option<[f64; 3]>,
    /// Hub radius r1, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inner_radius: Option<f64>,
    /// Rim radius r2, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outer_radius: Option<f64>,
    /// Depth d, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<f64>,
    /// The landmark scheme of the labels (`major-axis` or `image-axis`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scheme: Option<String>,
}

impl DrogueTruth {
    /// The reference position.
    ///
    /// ```
    /// let t = drogue_data::DrogueTruth { position: [0.0, 0.0, 5.0], axis: None, inner_radius: None, outer_radius: None, depth: None, scheme: None };
    /// assert_eq!(t.position_vector().z, 5.0);
    /// ```
    pub fn position_vector(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// The reference axis, if given.
    ///
    /// ```
    /// let t = drogue_data::DrogueTruth { position: [0.0, 0.0, 5.0], axis: Some([0.0, 0.0, -1.0]), inner_radius: None, outer_radius: None, depth: None, scheme: None };
    /// assert_eq!(t.axis_vector().unwrap().z, -1.0);
    /// ```
    pub fn axis_vector(&self) -> Option<Vector3<f64>> {
        self.axis.map(Vector3::from)
    }
}

#[derive(Debug, Deserialize)]
struct LandmarkLine {
    #[serde(default)]
    id: Option<Value>,
    bbox: [f64; 4],
    inner: Vec<[f64; 2]>,
    outer: Vec<[f64; 2]>,
    #[serde(default)]
    drogue: Option<DrogueTruth>,
}

/// One frame of a landmark file.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkFrame {
    /// 1-based line number in the file.
    pub line: usize,
    /// The frame's `id` (the line number when the line has none).
    pub id: Value,
    /// The drogue box.
    pub bbox: BoundingBox,
    /// The 48 landmarks.
    pub landmarks: DrogueLandmarks,
    /// Ground truth, when the line carries it.
    pub truth: Option<DrogueTruth>,
}

/// A line that could not be read; the other lines are unaffected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{line}: {message}", path.display())]
pub struct FrameError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line number.
    pub line: usize,
    /// The line's `id`, when it could be read.
    pub id: Option<Value>,
    /// What was wrong (with the field, and for syntax errors the column).
    pub message: String,
}

fn points(
    field: &str,
    expected: usize,
    raw: &[[f64; 2]],
) -> std::result::Result<Vec<Point2<f64>>, String> {
    if raw.len() != expected {
        return Err(format!(
            "field `{field}`: expected {expected} landmarks, got {}",
            raw.len()
        ));
    }
    raw.iter()
        .enumerate()
        .map(|(i, [u, v])| {
            if u.is_finite() && v.is_finite() {
                Ok(Point2::new(*u, *v))
            } else {
                Err(format!("field `{field}[{i}]`: coordinates must be finite"))
            }
        })
        .collect()
}

fn parse_line(
    path: &Path,
    number: usize,
    text: &str,
) -> std::result::Result<LandmarkFrame, FrameError> {
    let line: LandmarkLine = from_json(path, text, number - 1).map_err(|e| {
        let message = match e {
            DataError::Syntax {
                column,
                field,
                message,
                ..
            } => {
                if field.is_empty() || field == "." {
                    format!("column {column}: {message}")
                } else {
                    format!("column {column}: field `{field}`: {message}")
                }
            }
            other => other.to_string(),
        };
        FrameError {
            path: path.to_path_buf(),
            line: number,
            id: None,
            message,
        }
    })?;
    let id = line.id.clone().unwrap_or_else(|| Value::from(number));
    let fail = |message: String| FrameError {
        path: path.to_path_buf(),
        line: number,
        id: Some(id.clone()),
        message,
    };
    let [x, y, w, h] = line.bbox;
    let bbox = BoundingBox::new(x, y, w, h).map_err(|e| fail(format!("field `bbox`: {e}")))?;
    let inner = points("inner", INNER_LANDMARKS, &line.inner).map_err(fail)?;
    let outer = points("outer", OUTER_LANDMARKS, &line.outer).map_err(fail)?;
    let landmarks = DrogueLandmarks::new(inner, outer).map_err(|e| fail(e.to_string()))?;
    if let Some(truth) = &line.drogue {
        if !(truth.position.iter().all(|v| v.is_finite()) && truth.position[2] > 0.0) {
            return Err(fail(
                "field `drogue.position`: must be finite with z > 0".into(),
            ));
        }
        if let Some(axis) = truth.axis {
            let n = Vector3::from(axis).norm();
            if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
                return Err(fail("field `drogue.axis`: must be a unit vector".into()));
            }
        }
    }
    Ok(LandmarkFrame {
        line: number,
        id,
        bbox,
        landmarks,
        truth: line.drogue,
    })
}

/// Read a landmark file (`-` reads standard input). The outer error is for a file that
/// cannot be read at all; each line gives a frame or a [`FrameError`].
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("frames.jsonl");
/// let circle = |n: usize, r: f64| (0..n).map(|k| {
///     let t = k as f64 * std::f64::consts::TAU / n as f64;
///     format!("[{}, {}]", 640.0 + r * t.cos(), 480.0 + r * t.sin())
/// }).collect::<Vec<_>>().join(",");
/// let good = format!(r#"{{"id": "a", "bbox": [540, 380, 200, 200], "inner": [{}], "outer": [{}]}}"#, circle(16, 40.0), circle(32, 100.0));
/// std::fs::write(&path, format!("{good}\n{{\"id\": \"b\", \"bbox\": [0, 0, 1, 1]}}\n")).unwrap();
/// let frames = drogue_data::read_landmark_lines(&path).unwrap();
/// assert!(frames[0].is_ok());
/// let error = frames[1].as_ref().unwrap_err();
/// assert_eq!(error.line, 2);
/// assert!(error.message.contains("missing field `inner`"));
/// ```
pub fn read_landmark_lines(
    path: &Path,
) -> Result<Vec<std::result::Result<LandmarkFrame, FrameError>>> {
    landmark_lines(path)?.collect()
}

/// The frames of a landmark JSON lines file (`-`: standard input) one at a time, as
/// [`read_landmark_lines`] gives them, reading a line only when asked: memory stays flat
/// whatever the file's length. An error reading the file ends the stream with it.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("l.jsonl");
/// std::fs::write(&path, "not json\n\n{}\n").unwrap();
/// let lines: Vec<_> = drogue_data::landmark_lines(&path).unwrap().collect();
/// assert_eq!(lines.len(), 2); // the blank line is skipped
/// assert_eq!(lines[1].as_ref().unwrap().as_ref().unwrap_err().line, 3);
/// ```
pub fn landmark_lines(path: &Path) -> Result<LandmarkLines> {
    let reader: Box<dyn BufRead> = if path == Path::new("-") {
        Box::new(std::io::BufReader::new(std::io::stdin()))
    } else {
        Box::new(std::io::BufReader::new(std::fs::File::open(path).map_err(
            |source| DataError::Read {
                path: path.to_path_buf(),
                source,
            },
        )?))
    };
    Ok(LandmarkLines {
        path: path.to_path_buf(),
        lines: reader.lines(),
        number: 0,
        done: false,
    })
}

/// The stream of [`landmark_lines`].
pub struct LandmarkLines {
    path: std::path::PathBuf,
    lines: std::io::Lines<Box<dyn BufRead>>,
    number: usize,
    done: bool,
}

impl std::fmt::Debug for LandmarkLines {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LandmarkLines")
            .field("path", &self.path)
            .field("line", &self.number)
            .finish()
    }
}

impl Iterator for LandmarkLines {
    type Item = Result<std::result::Result<LandmarkFrame, FrameError>>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            let line = self.lines.next()?;
            self.number += 1;
            let text = match line {
                Ok(t) => t,
                Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                    return Some(Ok(Err(FrameError {
                        path: self.path.clone(),
                        line: self.number,
                        id: None,
                        message: "not valid UTF-8 text".into(),
                    })));
                }
                Err(source) => {
                    self.done = true;
                    return Some(Err(DataError::Read {
                        path: self.path.clone(),
                        source,
                    }));
                }
            };
            let text = if self.number == 1 {
                text.strip_prefix('\u{feff}').unwrap_or(&text).to_string()
            } else {
                text
            };
            if text.trim().is_empty() {
                continue;
            }
            return Some(Ok(parse_line(&self.path, self.number, &text)));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(n: usize, r: f64) -> String {
        (0..n)
            .map(|k| {
                let t = k as f64 * std::f64::consts::TAU / n as f64;
                format!("[{:.6}, {:.6}]", 640.0 + r * t.cos(), 480.0 + r * t.sin())
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    #[test]
    fn bad_lines_are_reported_and_the_rest_are_read() {
        let good = format!(
            r#"{{"id": 7, "bbox": [540, 380, 200, 200], "inner": [{}], "outer": [{}], "drogue": {{"position": [0, 0, 5], "axis": [0, 0, -1]}}}}"#,
            ring(16, 40.0),
            ring(32, 100.0)
        );
        let lines = [
            good.clone(),
            String::new(),
            good.replace(
                "\"bbox\": [540, 380, 200, 200]",
                "\"bbox\": [540, 380, 0, 200]",
            ),
            good.replace(&ring(16, 40.0), &ring(17, 40.0)),
            good.replace("\"id\": 7", "\"id\": 8")
                .replace("[0, 0, -1]", "[0, 0, -2]"),
            "{\"bbox\": [1, 2, 3]}".to_string(),
            "{not json".to_string(),
            good.replace(
                "\"drogue\": {\"position\": [0, 0, 5]",
                "\"drogue\": {\"position\": [0, 0, -5]",
            ),
            good.replacen("640.000000", "NaN", 1),
            good.replace("\"id\": 7", "\"id\": \"last\""),
        ];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.jsonl");
        std::fs::write(&path, lines.join("\n")).unwrap();
        let frames = read_landmark_lines(&path).unwrap();
        assert_eq!(frames.len(), 9, "blank line skipped");
        let first = frames[0].as_ref().unwrap();
        assert_eq!((first.line, first.id.clone()), (1, Value::from(7)));
        assert_eq!(first.truth.as_ref().unwrap().position, [0.0, 0.0, 5.0]);
        let expect_error = |i: usize, line: usize, text: &str| {
            let e = frames[i].as_ref().unwrap_err();
            assert_eq!(e.line, line, "{e}");
            assert!(
                e.to_string().contains(text),
                "line {line}: `{e}` lacks `{text}`"
            );
            assert!(
                e.to_string()
                    .starts_with(&format!("{}:{line}:", path.display()))
            );
        };
        expect_error(1, 3, "field `bbox`: invalid box width");
        expect_error(2, 4, "field `inner`: expected 16 landmarks, got 17");
        expect_error(3, 5, "field `drogue.axis`");
        expect_error(4, 6, "field `bbox`");
        expect_error(5, 7, "column");
        expect_error(6, 8, "field `drogue.position`");
        expect_error(7, 9, "column");
        assert_eq!(frames[8].as_ref().unwrap().id, Value::from("last"));
    }
}
