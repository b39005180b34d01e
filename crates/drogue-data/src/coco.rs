//! Datasets on disk (DESIGN §6): a folder with `annotations.json` in COCO keypoint style and
//! the images it names, so that sets labelled in common tools (CVAT, Label Studio) can be
//! brought in and the project's own sets opened by them.
//!
//! Coordinates follow DESIGN §2 (the centre of the top-left pixel is (0, 0)). Keypoints are
//! COCO's flat list `[u1, v1, vis1, u2, …]` of the 48 landmarks, inner first; visibility 2 =
//! visible, 1 = labelled but hidden. Fields this crate does not know are kept on reading
//! and writing, so other tools' attributes survive a round trip.

use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};

use drogue_geometry::nalgebra::Point2;
use drogue_geometry::{
    BoundingBox, DrogueGeometry, DrogueLandmarks, Ellipse, INNER_LANDMARKS, OUTER_LANDMARKS,
    TOTAL_LANDMARKS,
};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use crate::camera_file::CameraSpec;
use crate::error::{DataError, Result};
use crate::landmarks_file::DrogueTruth;
use crate::parse::read_text;
use crate::screen::{LeftOut, read_records, screen};

/// The annotation file's name inside a dataset folder.
pub const ANNOTATIONS_FILE: &str = "annotations.json";

/// COCO keypoint names of the 48 landmarks: `inner_01 … inner_16, outer_01 … outer_32`.
///
/// ```
/// let names = drogue_data::keypoint_names();
/// assert_eq!(names[0], "inner_01");
/// assert_eq!(names[47], "outer_32");
/// ```
pub fn keypoint_names() -> Vec<String> {
    (1..=INNER_LANDMARKS)
        .map(|i| format!("inner_{i:02}"))
        .chain((1..=OUTER_LANDMARKS).map(|i| format!("outer_{i:02}")))
        .collect()
}

/// An ellipse in a dataset: centre, semi-axes and the major axis angle (pixels, degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipseSpec {
    /// Centre (u, v).
    pub centre: [f64; 2],
    /// Semi-major axis.
    pub semi_major: f64,
    /// Semi-minor axis.
    pub semi_minor: f64,
    /// Angle of the major axis from +u towards +v, degrees.
    pub angle_deg: f64,
}

impl EllipseSpec {
    /// From an ellipse.
    ///
    /// ```
    /// use drogue_data::EllipseSpec;
    /// use drogue_geometry::{nalgebra::Point2, Ellipse};
    /// let e = Ellipse::new(Point2::new(1.0, 2.0), 3.0, 2.0, 0.0).unwrap();
    /// assert_eq!(EllipseSpec::from_ellipse(&e).semi_major, 3.0);
    /// ```
    pub fn from_ellipse(e: &Ellipse) -> Self {
        Self {
            centre: [e.centre().x, e.centre().y],
            semi_major: e.semi_major(),
            semi_minor: e.semi_minor(),
            angle_deg: e.angle().to_degrees(),
        }
    }

    /// Validate and build the ellipse.
    ///
    /// ```
    /// use drogue_data::EllipseSpec;
    /// let s = EllipseSpec { centre: [0.0, 0.0], semi_major: 3.0, semi_minor: 2.0, angle_deg: 90.0 };
    /// assert!((s.to_ellipse().unwrap().angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    /// ```
    pub fn to_ellipse(&self) -> std::result::Result<Ellipse, drogue_geometry::GeometryError> {
        Ellipse::new(
            Point2::new(self.centre[0], self.centre[1]),
            self.semi_major,
            self.semi_minor,
            self.angle_deg.to_radians(),
        )
    }
}

/// The two contours' exact ellipses of an annotation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipsePair {
    /// The hub's.
    pub inner: EllipseSpec,
    /// The rim's.
    pub outer: EllipseSpec,
}

/// Manually clicked contour points (the input of `drogue label`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContourPoints {
    /// Points on the hub's contour.
    pub inner: Vec<[f64; 2]>,
    /// Points on the rim's contour.
    pub outer: Vec<[f64; 2]>,
}

/// One image of a dataset. Frames of a sequence (`drogue synth --sequence`) carry their
/// `timestamp` (seconds) and `frame` index; other images have neither.
///
/// ```
/// let i: drogue_data::CocoImage = serde_json::from_str(
///     r#"{"id": 8, "file_name": "images/000007.png", "width": 4, "height": 4, "timestamp": 0.23, "frame": 7}"#,
/// ).unwrap();
/// assert_eq!((i.timestamp, i.frame), (Some(0.23), Some(7)));
/// let old: drogue_data::CocoImage = serde_json::from_str(r#"{"id": 1, "file_name": "a.png", "width": 4, "height": 4}"#).unwrap();
/// assert_eq!((old.timestamp, old.frame), (None, None));
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoImage {
    /// Unique id.
    pub id: u64,
    /// Path relative to the dataset folder.
    pub file_name: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The image's camera (a crop has its own cx, cy, and fx, fy when resized).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSpec>,
    /// Time of the frame in a sequence, seconds from its first frame (absent outside
    /// sequences and in older datasets).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestamp: Option<f64>,
    /// Index of the frame in a sequence, 0-based (absent outside sequences).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// Fields of other tools, kept as they are.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// The `drogue` category.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoCategory {
    /// Id.
    pub id: u64,
    /// `drogue`.
    pub name: String,
    /// COCO super-category.
    #[serde(default)]
    pub supercategory: String,
    /// The 48 keypoint names.
    #[serde(default)]
    pub keypoints: Vec<String>,
    /// Keypoint links for viewers: each contour as a closed loop (1-based, COCO's style).
    #[serde(default)]
    pub skeleton: Vec<[u32; 2]>,
}

impl CocoCategory {
    /// The project's `drogue` category, id 1.
    ///
    /// ```
    /// let c = drogue_data::CocoCategory::drogue();
    /// assert_eq!(c.keypoints.len(), 48);
    /// assert_eq!(c.skeleton.len(), 48);
    /// ```
    pub fn drogue() -> Self {
        let ring = |start: u32, n: u32| (0..n).map(move |k| [start + k, start + (k + 1) % n]);
        Self {
            id: 1,
            name: "drogue".into(),
            supercategory: "aerial-refuelling".into(),
            keypoints: keypoint_names(),
            skeleton: ring(1, INNER_LANDMARKS as u32)
                .chain(ring(1 + INNER_LANDMARKS as u32, OUTER_LANDMARKS as u32))
                .collect(),
        }
    }
}

/// One drogue annotation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoAnnotation {
    /// Unique id.
    pub id: u64,
    /// The image it belongs to.
    pub image_id: u64,
    /// The category (the `drogue` category's id).
    pub category_id: u64,
    /// The drogue box `[x, y, w, h]` (the tight box of the rim); zeros when not given.
    #[serde(default)]
    pub bbox: [f64; 4],
    /// Box area (COCO).
    #[serde(default)]
    pub area: f64,
    /// COCO's crowd flag, always 0 here.
    #[serde(default)]
    pub iscrowd: u8,
    /// Number of labelled keypoints (visibility > 0).
    #[serde(default)]
    pub num_keypoints: u32,
    /// `[u, v, visibility] × 48`, flattened; empty when not yet labelled.
    #[serde(default)]
    pub keypoints: Vec<f64>,
    /// Ground truth, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drogue: Option<DrogueTruth>,
    /// The two exact ellipses, where known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ellipses: Option<EllipsePair>,
    /// Manually clicked contour points (the input of `drogue label`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contours: Option<ContourPoints>,
    /// Scene conditions of a synthetic image (for breakdowns by condition).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<Value>,
    /// Fields of other tools, kept as they are.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// Labelled landmarks of an annotation: points and visibilities.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledLandmarks {
    /// The 48 points.
    pub landmarks: DrogueLandmarks,
    /// Visibility per landmark (2 visible, 1 hidden).
    pub visibility: Vec<u8>,
}

impl CocoAnnotation {
    /// The drogue box.
    ///
    /// ```
    /// # use drogue_data::CocoAnnotation;
    /// let a: CocoAnnotation = serde_json::from_str(r#"{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4]}"#).unwrap();
    /// assert_eq!(a.bounding_box().unwrap().width, 3.0);
    /// ```
    pub fn bounding_box(&self) -> std::result::Result<BoundingBox, String> {
        let [x, y, w, h] = self.bbox;
        BoundingBox::new(x, y, w, h).map_err(|e| format!("field `bbox`: {e}"))
    }

    /// The 48 labelled landmarks, or why they cannot be read.
    ///
    /// ```
    /// # use drogue_data::CocoAnnotation;
    /// let mut a: CocoAnnotation = serde_json::from_str(r#"{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4]}"#).unwrap();
    /// assert!(a.labelled_landmarks().is_err());
    /// a.keypoints = (0..48).flat_map(|i| [i as f64, 1.0, 2.0]).collect();
    /// assert_eq!(a.labelled_landmarks().unwrap().visibility[0], 2);
    /// ```
    pub fn labelled_landmarks(&self) -> std::result::Result<LabelledLandmarks, String> {
        if self.keypoints.len() != 3 * TOTAL_LANDMARKS {
            return Err(format!(
                "field `keypoints`: expected {} values (48 × [u, v, visibility]), got {}",
                3 * TOTAL_LANDMARKS,
                self.keypoints.len()
            ));
        }
        let mut points = Vec::with_capacity(TOTAL_LANDMARKS);
        let mut visibility = Vec::with_capacity(TOTAL_LANDMARKS);
        for (i, k) in self.keypoints.chunks_exact(3).enumerate() {
            if !(k[0].is_finite() && k[1].is_finite()) {
                return Err(format!(
                    "field `keypoints`: landmark {} is not finite",
                    i + 1
                ));
            }
            let v = k[2];
            if !(v == 0.0 || v == 1.0 || v == 2.0) {
                return Err(format!(
                    "field `keypoints`: visibility of landmark {} is {v} (expected 0, 1 or 2)",
                    i + 1
                ));
            }
            if v == 0.0 {
                return Err(format!(
                    "field `keypoints`: landmark {} is not labelled (visibility 0); all 48 are needed",
                    i + 1
                ));
            }
            points.push(Point2::new(k[0], k[1]));
            visibility.push(v as u8);
        }
        let outer = points.split_off(INNER_LANDMARKS);
        let landmarks = DrogueLandmarks::new(points, outer).map_err(|e| e.to_string())?;
        Ok(LabelledLandmarks {
            landmarks,
            visibility,
        })
    }

    /// Set the keypoints from landmarks and visibilities (and `num_keypoints`).
    ///
    /// ```
    /// # use drogue_data::CocoAnnotation;
    /// use drogue_geometry::{nalgebra::Point2, DrogueLandmarks};
    /// let mut a: CocoAnnotation = serde_json::from_str(r#"{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 2, 3, 4]}"#).unwrap();
    /// let l = DrogueLandmarks::new(vec![Point2::new(1.0, 2.0); 16], vec![Point2::new(3.0, 4.0); 32]).unwrap();
    /// a.set_landmarks(&l, &[2; 48]);
    /// assert_eq!(a.keypoints.len(), 144);
    /// assert_eq!(a.num_keypoints, 48);
    /// ```
    pub fn set_landmarks(&mut self, landmarks: &DrogueLandmarks, visibility: &[u8]) {
        self.keypoints = landmarks
            .inner()
            .iter()
            .chain(landmarks.outer())
            .zip(visibility.iter().chain(std::iter::repeat(&2)))
            .flat_map(|(p, v)| [p.x, p.y, f64::from(*v)])
            .collect();
        self.num_keypoints = visibility.iter().filter(|v| **v > 0).count() as u32;
    }
}

/// The whole annotation file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CocoDataset {
    /// Free-form information: the generator, its settings and seed.
    #[serde(default)]
    pub info: Value,
    /// Images.
    pub images: Vec<CocoImage>,
    /// Categories (one: `drogue`).
    #[serde(default)]
    pub categories: Vec<CocoCategory>,
    /// Annotations.
    #[serde(default)]
    pub annotations: Vec<CocoAnnotation>,
    /// Fields of other tools, kept as they are.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A dataset folder: where it is and its annotations.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The folder.
    pub root: PathBuf,
    /// The parsed `annotations.json`: the records that can be used.
    pub coco: CocoDataset,
    /// The records left out, each with why ([`Dataset::open`]); a command that reads the
    /// dataset reports them and says so in its exit status.
    pub left_out: Vec<LeftOut>,
    /// Files whose names are not UTF-8, by image id (a folder of frames): `file_name`
    /// shows such a name lossily, [`Dataset::image_path`] gives the file.
    pub(crate) paths: HashMap<u64, PathBuf>,
}

impl CocoDataset {
    /// An empty dataset with the `drogue` category.
    ///
    /// ```
    /// let d = drogue_data::CocoDataset::new(serde_json::json!({"generator": "test"}));
    /// assert_eq!(d.categories[0].name, "drogue");
    /// ```
    pub fn new(info: Value) -> Self {
        Self {
            info,
            images: Vec::new(),
            categories: vec![CocoCategory::drogue()],
            annotations: Vec::new(),
            extra: Map::new(),
        }
    }

    /// Check the file's structure; every problem found is listed (with the id it concerns).
    ///
    /// Checks unique image and annotation ids, annotations pointing at existing images,
    /// a `drogue` category with 48 keypoints when there are keypoints, positive image sizes.
    ///
    /// ```
    /// let mut d = drogue_data::CocoDataset::new(serde_json::Value::Null);
    /// assert!(d.problems().is_empty());
    /// d.images.push(serde_json::from_str(r#"{"id": 1, "file_name": "a.png", "width": 0, "height": 4}"#).unwrap());
    /// assert_eq!(d.problems().len(), 1);
    /// ```
    pub fn problems(&self) -> Vec<String> {
        let mut problems = Vec::new();
        let mut ids = HashSet::new();
        for image in &self.images {
            if !ids.insert(image.id) {
                problems.push(format!("image id {} is used twice", image.id));
            }
            if image.width == 0 || image.height == 0 {
                problems.push(format!(
                    "image {} (`{}`): size {}×{} is empty",
                    image.id, image.file_name, image.width, image.height
                ));
            }
        }
        let categories: HashMap<u64, &CocoCategory> =
            self.categories.iter().map(|c| (c.id, c)).collect();
        let mut annotation_ids = HashSet::new();
        for a in &self.annotations {
            if !annotation_ids.insert(a.id) {
                problems.push(format!("annotation id {} is used twice", a.id));
            }
            if !ids.contains(&a.image_id) {
                problems.push(format!(
                    "annotation {}: image_id {} names no image",
                    a.id, a.image_id
                ));
            }
            match categories.get(&a.category_id) {
                None => problems.push(format!(
                    "annotation {}: category_id {} names no category",
                    a.id, a.category_id
                )),
                Some(c) if !a.keypoints.is_empty() && c.keypoints.len() != TOTAL_LANDMARKS => {
                    problems.push(format!(
                        "category {} (`{}`) has {} keypoints, expected the 48 of DESIGN §3",
                        c.id,
                        c.name,
                        c.keypoints.len()
                    ))
                }
                _ => {}
            }
        }
        problems
    }

    /// The drogue geometry its annotations state (`drogue.inner_radius`, `outer_radius`,
    /// `depth`, as `drogue synth` writes them): `Ok(None)` when none states it, an error
    /// naming two annotations that state different ones.
    ///
    /// ```
    /// let d = drogue_data::CocoDataset::new(serde_json::Value::Null);
    /// assert_eq!(d.stated_geometry().unwrap(), None);
    /// ```
    pub fn stated_geometry(&self) -> std::result::Result<Option<DrogueGeometry>, String> {
        let mut found: Option<(u64, [f64; 3])> = None;
        for a in &self.annotations {
            let Some(d) = &a.drogue else { continue };
            let (Some(r1), Some(r2), Some(depth)) = (d.inner_radius, d.outer_radius, d.depth)
            else {
                continue;
            };
            match found {
                None => found = Some((a.id, [r1, r2, depth])),
                Some((id, g)) if g != [r1, r2, depth] => {
                    return Err(format!(
                        "annotations {id} and {} state different drogues ({g:?} and {:?} m)",
                        a.id,
                        [r1, r2, depth]
                    ));
                }
                Some(_) => {}
            }
        }
        found
            .map(|(id, [r1, r2, depth])| {
                DrogueGeometry::new(r1, r2, depth)
                    .map_err(|e| format!("annotation {id}: drogue: {e}"))
            })
            .transpose()
    }

    /// Annotations by image id.
    ///
    /// ```
    /// let d = drogue_data::CocoDataset::new(serde_json::Value::Null);
    /// assert!(d.annotations_by_image().is_empty());
    /// ```
    pub fn annotations_by_image(&self) -> HashMap<u64, Vec<&CocoAnnotation>> {
        let mut map: HashMap<u64, Vec<&CocoAnnotation>> = HashMap::new();
        for a in &self.annotations {
            map.entry(a.image_id).or_default().push(a);
        }
        map
    }
}

impl Dataset {
    /// Read `DIR/annotations.json` record by record. The file is refused only where it is
    /// not a JSON object of images, categories and annotations; a record that cannot be
    /// used (it does not read, its id is taken, its image file is missing, its box lies
    /// outside its image, …) is left out and listed in [`Dataset::left_out`] with why, and
    /// the rest are kept.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let d = drogue_data::CocoDataset::new(serde_json::Value::Null);
    /// drogue_data::write_json_atomic(&dir.path().join("annotations.json"), &d).unwrap();
    /// assert!(drogue_data::Dataset::open(dir.path()).unwrap().coco.images.is_empty());
    /// // An image whose file is missing is left out, with its id and why.
    /// std::fs::write(dir.path().join("annotations.json"), r#"{"images": [
    ///     {"id": 4, "file_name": "a.png", "width": 8, "height": 8}]}"#).unwrap();
    /// let d = drogue_data::Dataset::open(dir.path()).unwrap();
    /// assert!(d.coco.images.is_empty());
    /// assert!(d.left_out[0].to_string().starts_with("image 4 (a.png) left out: its file"));
    /// ```
    pub fn open(root: &Path) -> Result<Self> {
        let path = root.join(ANNOTATIONS_FILE);
        if !root.is_dir() {
            return Err(DataError::Read {
                path: root.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such dataset folder"),
            });
        }
        let mut left_out = Vec::new();
        let coco = screen(
            root,
            read_records(&path, &read_text(&path)?)?,
            &mut left_out,
        );
        Ok(Self {
            root: root.to_path_buf(),
            coco,
            left_out,
            paths: HashMap::new(),
        })
    }

    /// The full path of an image of the dataset.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// std::fs::write(dir.path().join("a.png"), b"").unwrap();
    /// let (d, _) = drogue_data::Dataset::frames(dir.path()).unwrap();
    /// assert_eq!(d.image_path(&d.coco.images[0]), dir.path().join("a.png"));
    /// ```
    pub fn image_path(&self, image: &CocoImage) -> PathBuf {
        match self.paths.get(&image.id) {
            Some(path) => path.clone(),
            None => self.root.join(&image.file_name),
        }
    }
}

/// Write JSON to `path` atomically: a temporary file beside it, then a rename, so that a
/// reader never sees a half-written file and an interruption leaves the old one intact.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("x.json");
/// drogue_data::write_json_atomic(&p, &serde_json::json!({"a": 1})).unwrap();
/// assert_eq!(std::fs::read_to_string(&p).unwrap().trim(), "{\n  \"a\": 1\n}");
/// ```
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut bytes = serde_json::to_vec_pretty(value)
        .map_err(|e| DataError::invalid(path, "", e.to_string()))?;
    bytes.push(b'\n');
    write_bytes_atomic(path, &bytes)
}

/// Write bytes to `path` atomically (temporary file in the same folder, then rename): an
/// interrupted process never leaves a partial file. Not flushed to the disk before the
/// rename (thousands of images a run); annotation files are ([`write_json_atomic`]).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let p = dir.path().join("x.bin");
/// drogue_data::write_bytes_atomic(&p, b"abc").unwrap();
/// assert_eq!(std::fs::read(&p).unwrap(), b"abc");
/// ```
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, bytes, false)
}

/// Remove the temporary files that interrupted atomic writes left in `dir` and its folders
/// `depth` levels down (0: `dir` alone); they are named `.NAME.PID.tmp`, never a user's
/// file. Returns how many. A resumed run calls this so that nothing half-written stays
/// behind.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// std::fs::write(dir.path().join(".000001.png.4242.tmp"), b"half").unwrap();
/// std::fs::write(dir.path().join(".notes.tmp"), b"mine").unwrap();
/// std::fs::create_dir(dir.path().join("images")).unwrap();
/// std::fs::write(dir.path().join("images/.000002.png.4242.tmp"), b"half").unwrap();
/// assert_eq!(drogue_data::remove_temporaries(dir.path(), 0).unwrap(), 1);
/// assert_eq!(drogue_data::remove_temporaries(dir.path(), 1).unwrap(), 1);
/// assert!(dir.path().join(".notes.tmp").is_file());
/// ```
pub fn remove_temporaries(dir: &Path, depth: usize) -> Result<usize> {
    let read_error = |source| DataError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut removed = 0;
    for entry in std::fs::read_dir(dir).map_err(read_error)? {
        let entry = entry.map_err(read_error)?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let is_temporary = name
            .strip_prefix('.')
            .and_then(|n| n.strip_suffix(".tmp"))
            .and_then(|n| n.rsplit_once('.'))
            .is_some_and(|(stem, pid)| {
                !stem.is_empty() && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit())
            });
        let kind = entry.file_type().ok();
        if is_temporary && kind.is_some_and(|t| t.is_file()) {
            std::fs::remove_file(entry.path()).map_err(|source| DataError::Write {
                path: entry.path(),
                source,
            })?;
            removed += 1;
        } else if depth > 0 && kind.is_some_and(|t| t.is_dir()) {
            removed += remove_temporaries(&entry.path(), depth - 1)?;
        }
    }
    Ok(removed)
}

fn write_atomic(path: &Path, bytes: &[u8], durable: bool) -> Result<()> {
    let write_error = |source| DataError::Write {
        path: path.to_path_buf(),
        source,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("file");
    let temporary = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut file = std::fs::File::create(&temporary)?;
        file.write_all(bytes)?;
        if durable {
            file.sync_all()?;
        }
        std::fs::rename(&temporary, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&temporary);
    }
    result.map_err(write_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_other_tools_fields() {
        let text = r#"{
            "info": {"description": "cvat export"},
            "licenses": [{"id": 1}],
            "images": [{"id": 3, "file_name": "a.png", "width": 64, "height": 48, "date_captured": "x"}],
            "categories": [{"id": 1, "name": "drogue", "keypoints": [], "skeleton": []}],
            "annotations": [{"id": 9, "image_id": 3, "category_id": 1, "bbox": [1, 2, 3, 4], "segmentation": [], "attributes": {"occluded": false}}]
        }"#;
        let d: CocoDataset = serde_json::from_str(text).unwrap();
        assert!(d.problems().is_empty(), "{:?}", d.problems());
        assert!(d.extra.contains_key("licenses"));
        assert!(d.images[0].extra.contains_key("date_captured"));
        assert!(d.annotations[0].extra.contains_key("attributes"));
        let again: CocoDataset = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
        assert_eq!(again, d);
    }

    #[test]
    fn sequence_fields_are_optional_and_round_trip() {
        let text = r#"{"images": [
            {"id": 1, "file_name": "a.png", "width": 4, "height": 4},
            {"id": 2, "file_name": "b.png", "width": 4, "height": 4, "timestamp": 0.5, "frame": 15, "date_captured": "x"}
        ]}"#;
        let d: CocoDataset = serde_json::from_str(text).unwrap();
        assert_eq!((d.images[0].timestamp, d.images[0].frame), (None, None));
        assert_eq!(
            (d.images[1].timestamp, d.images[1].frame),
            (Some(0.5), Some(15))
        );
        assert!(!d.images[1].extra.contains_key("timestamp"));
        let written = serde_json::to_value(&d).unwrap();
        assert!(written["images"][0].get("timestamp").is_none());
        assert!(written["images"][0].get("frame").is_none());
        assert_eq!(written["images"][1]["frame"], 15);
        let again: CocoDataset = serde_json::from_value(written).unwrap();
        assert_eq!(again, d);
    }

    #[test]
    fn structural_problems_are_all_listed() {
        let text = r#"{
            "images": [{"id": 1, "file_name": "a.png", "width": 4, "height": 4}, {"id": 1, "file_name": "b.png", "width": 4, "height": 4}],
            "categories": [{"id": 1, "name": "drogue", "keypoints": ["a"]}],
            "annotations": [{"id": 1, "image_id": 7, "category_id": 1, "bbox": [0, 0, 1, 1], "keypoints": [1, 2, 2]},
                            {"id": 1, "image_id": 1, "category_id": 5, "bbox": [0, 0, 1, 1]}]
        }"#;
        let d: CocoDataset = serde_json::from_str(text).unwrap();
        let p = d.problems().join("\n");
        for expected in [
            "image id 1 is used twice",
            "image_id 7 names no image",
            "category_id 5",
            "annotation id 1 is used twice",
            "has 1 keypoints",
        ] {
            assert!(p.contains(expected), "{expected} missing from\n{p}");
        }
    }

    #[test]
    fn missing_images_are_left_out_and_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut d = CocoDataset::new(Value::Null);
        for (id, name) in [(1, "here.png"), (2, "gone.png"), (3, "sub/also-gone.png")] {
            d.images.push(CocoImage {
                id,
                file_name: name.into(),
                width: 2,
                height: 2,
                camera: None,
                timestamp: None,
                frame: None,
                extra: Map::new(),
            });
        }
        std::fs::write(dir.path().join("here.png"), b"x").unwrap();
        write_json_atomic(&dir.path().join(ANNOTATIONS_FILE), &d).unwrap();
        let d = Dataset::open(dir.path()).unwrap();
        let kept: Vec<u64> = d.coco.images.iter().map(|i| i.id).collect();
        assert_eq!(kept, [1]);
        let said: Vec<String> = d.left_out.iter().map(|l| l.to_string()).collect();
        assert_eq!(said.len(), 2, "{said:?}");
        assert!(
            said[0].starts_with("image 2 (gone.png) left out: its file"),
            "{said:?}"
        );
        assert!(
            said[1].starts_with("image 3 (sub/also-gone.png) left out"),
            "{said:?}"
        );
        let message = Dataset::open(&dir.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(message.contains("no such dataset folder"), "{message}");
    }

    #[test]
    fn keypoint_problems_are_explained() {
        let mut a: CocoAnnotation = serde_json::from_str(
            r#"{"id": 1, "image_id": 1, "category_id": 1, "bbox": [0, 0, 1, 1]}"#,
        )
        .unwrap();
        a.keypoints = vec![0.0; 143];
        assert!(a.labelled_landmarks().unwrap_err().contains("expected 144"));
        a.keypoints = (0..48).flat_map(|_| [1.0, 1.0, 3.0]).collect();
        assert!(
            a.labelled_landmarks()
                .unwrap_err()
                .contains("visibility of landmark 1 is 3")
        );
        a.keypoints = (0..48)
            .flat_map(|i| [1.0, 1.0, if i == 5 { 0.0 } else { 2.0 }])
            .collect();
        assert!(
            a.labelled_landmarks()
                .unwrap_err()
                .contains("landmark 6 is not labelled")
        );
    }
}
