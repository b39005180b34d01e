//! Box JSON lines (`measure --boxes`): one `{"image": PATH, "bbox": [x, y, w, h]}` a line.

use std::path::{Path, PathBuf};

use drogue_geometry::BoundingBox;
use serde_json::Value;

use crate::error::{DataError, Result};

/// One line of a box file: the image it names (relative to the file's folder; the file's
/// `FILE:LINE` where the line names none) and its box, or what is wrong with the line.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxLine {
    /// The image, relative names resolved against the box file's folder.
    pub image: PathBuf,
    /// The box, or a message naming `FILE:LINE` and the field.
    pub bbox: std::result::Result<BoundingBox, String>,
}

/// Read a box JSON lines file. A line that is not JSON, names no image or has no valid box
/// is a [`BoxLine`] with an error of its own, so that the other lines are still measured;
/// blank lines are skipped and a UTF-8 byte-order mark is accepted.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let f = dir.path().join("boxes.jsonl");
/// std::fs::write(&f, "{\"image\": \"a.png\", \"bbox\": [1, 2, 30, 30]}\nnot json\n").unwrap();
/// let lines = drogue_data::read_box_lines(&f).unwrap();
/// assert_eq!(lines[0].image, dir.path().join("a.png"));
/// assert!(lines[0].bbox.is_ok());
/// assert!(lines[1].bbox.as_ref().unwrap_err().contains("boxes.jsonl:2: not JSON"));
/// ```
pub fn read_box_lines(file: &Path) -> Result<Vec<BoxLine>> {
    let text = std::fs::read_to_string(file).map_err(|source| DataError::Read {
        path: file.to_path_buf(),
        source,
    })?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let base = file.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let at = format!("{}:{}", file.display(), i + 1);
        let value: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(e) => {
                out.push(BoxLine {
                    image: PathBuf::from(&at),
                    bbox: Err(format!("{at}: not JSON: {e}")),
                });
                continue;
            }
        };
        let Some(image) = value["image"].as_str().filter(|s| !s.is_empty()) else {
            out.push(BoxLine {
                image: PathBuf::from(&at),
                bbox: Err(format!("{at}: field `image`: expected a path")),
            });
            continue;
        };
        let bbox = value["bbox"]
            .as_array()
            .filter(|a| a.len() == 4)
            .and_then(|a| a.iter().map(Value::as_f64).collect::<Option<Vec<f64>>>())
            .ok_or_else(|| format!("{at}: field `bbox`: expected [x, y, w, h]"))
            .and_then(|v| {
                BoundingBox::new(v[0], v[1], v[2], v[3])
                    .map_err(|e| format!("{at}: field `bbox`: {e}"))
            });
        out.push(BoxLine {
            image: base.join(image),
            bbox,
        });
    }
    Ok(out)
}
