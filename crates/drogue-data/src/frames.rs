//! A plain folder of frames (a recording exported as images, no annotations) read as a
//! dataset, so that whatever takes `--data` takes it too.

use std::cmp::Ordering;
use std::path::Path;

use serde_json::json;

use crate::coco::{ANNOTATIONS_FILE, CocoDataset, CocoImage, Dataset};
use crate::error::{DataError, Result};

/// The image files a frame folder is read from (by extension, any case).
pub const FRAME_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

/// How a `--data` folder was read.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenedData {
    /// The dataset: the folder's `annotations.json`, or its frames without annotations.
    pub dataset: Dataset,
    /// For a frame folder, the files that are not frames (skipped); `None` for an annotated
    /// dataset.
    pub skipped: Option<Vec<String>>,
}

/// `a` before `b` in natural order: runs of digits compare by value (`frame2` before
/// `frame10`), the rest by character; equal values with different leading zeros by text.
///
/// ```
/// use drogue_data::natural_order;
/// let mut names = vec!["f10.png", "f2.png", "f1.png", "g.png"];
/// names.sort_by(|a, b| natural_order(a, b));
/// assert_eq!(names, ["f1.png", "f2.png", "f10.png", "g.png"]);
/// ```
pub fn natural_order(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a, b);
    loop {
        match (x.chars().next(), y.chars().next()) {
            (None, None) => return a.cmp(b),
            (None, Some(_)) => return Ordering::Less,
            (Some(_), None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let split = |s: &str| s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
                let (i, j) = (split(x), split(y));
                let (m, n) = (
                    x[..i].trim_start_matches('0'),
                    y[..j].trim_start_matches('0'),
                );
                // Longer digit runs without leading zeros are larger numbers.
                let by_value = m.len().cmp(&n.len()).then_with(|| m.cmp(n));
                if by_value != Ordering::Equal {
                    return by_value;
                }
                (x, y) = (&x[i..], &y[j..]);
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(&d);
                }
                (x, y) = (&x[c.len_utf8()..], &y[d.len_utf8()..]);
            }
        }
    }
}

impl Dataset {
    /// The image files of `root` (PNG or JPEG, not its subfolders) as a dataset without
    /// annotations, in natural order of their names: image ids 1, 2, …, `frame` 0, 1, …, no
    /// timestamps, no cameras, and width and height 0 (not read: a folder of 10 000 frames
    /// is listed, not decoded). Also the names of the files skipped.
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// for name in ["f10.png", "f9.png", "notes.txt"] {
    ///     std::fs::write(dir.path().join(name), b"").unwrap();
    /// }
    /// let (d, skipped) = drogue_data::Dataset::frames(dir.path()).unwrap();
    /// let names: Vec<_> = d.coco.images.iter().map(|i| i.file_name.as_str()).collect();
    /// assert_eq!(names, ["f9.png", "f10.png"]);
    /// assert_eq!(d.coco.images[1].frame, Some(1));
    /// assert_eq!(skipped, ["notes.txt"]);
    /// ```
    pub fn frames(root: &Path) -> Result<(Self, Vec<String>)> {
        let read_error = |source| DataError::Read {
            path: root.to_path_buf(),
            source,
        };
        let mut names = Vec::new();
        let mut skipped = Vec::new();
        for entry in std::fs::read_dir(root).map_err(read_error)? {
            let entry = entry.map_err(read_error)?;
            let os_name = entry.file_name();
            let name = os_name.to_string_lossy().into_owned();
            let is_frame = Path::new(&os_name)
                .extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| FRAME_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)));
            // What a link points to decides: only regular files are frames.
            let kind = std::fs::metadata(entry.path()).map(|m| m.file_type());
            match kind {
                Ok(t) if t.is_dir() => {}
                Ok(t) if t.is_file() && is_frame => names.push((name, os_name)),
                _ if is_frame => skipped.push(format!("{name} (not a regular file)")),
                _ => skipped.push(name),
            }
        }
        if names.is_empty() {
            return Err(DataError::invalid(
                root,
                "",
                format!(
                    "neither {ANNOTATIONS_FILE} nor image files ({}) in the folder",
                    FRAME_EXTENSIONS.join(", ")
                ),
            ));
        }
        names.sort_by(|a, b| natural_order(&a.0, &b.0));
        skipped.sort_by(|a, b| natural_order(a, b));
        let mut coco = CocoDataset::new(json!({
            "description": "a folder of frames without annotations",
            "frames": names.len(),
        }));
        // A name that is not UTF-8 is shown lossily but read under its own bytes.
        let mut paths = std::collections::HashMap::new();
        for (k, (_, os_name)) in names.iter().enumerate() {
            if os_name.to_str().is_none() {
                paths.insert(k as u64 + 1, root.join(os_name));
            }
        }
        coco.images = names
            .into_iter()
            .enumerate()
            .map(|(k, (file_name, _))| CocoImage {
                id: k as u64 + 1,
                file_name,
                width: 0,
                height: 0,
                camera: None,
                timestamp: None,
                frame: Some(k as u64),
                extra: Default::default(),
            })
            .collect();
        Ok((
            Self {
                root: root.to_path_buf(),
                coco,
                left_out: Vec::new(),
                paths,
            },
            skipped,
        ))
    }

    /// `root` as `--data` takes it: its `annotations.json` where there is one
    /// ([`Dataset::open`]), else its frames ([`Dataset::frames`]).
    ///
    /// ```
    /// let dir = tempfile::tempdir().unwrap();
    /// let e = drogue_data::Dataset::open_data(dir.path()).unwrap_err().to_string();
    /// assert!(e.contains("neither annotations.json nor image files"), "{e}");
    /// std::fs::write(dir.path().join("0001.jpg"), b"").unwrap();
    /// let opened = drogue_data::Dataset::open_data(dir.path()).unwrap();
    /// assert_eq!(opened.skipped, Some(vec![]));
    /// ```
    pub fn open_data(root: &Path) -> Result<OpenedData> {
        if !root.is_dir() || root.join(ANNOTATIONS_FILE).exists() {
            return Ok(OpenedData {
                dataset: Self::open(root)?,
                skipped: None,
            });
        }
        let (dataset, skipped) = Self::frames(root)?;
        Ok(OpenedData {
            dataset,
            skipped: Some(skipped),
        })
    }
}

/// The largest image file read, bytes (1 GiB): a PNG or JPEG frame is a few MiB; a file
/// past this is refused before it is read.
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 30;

/// Whether `path` can be read as an image file: a regular file (a link to one is followed)
/// of at most [`MAX_IMAGE_FILE_BYTES`]. A device, a pipe or a socket named `.png` would
/// block or never end; `Err` says which, for the caller to prefix with the path.
///
/// ```
/// assert!(drogue_data::check_image_file("/dev/zero".as_ref()).unwrap_err().contains("not a regular file"));
/// assert!(drogue_data::check_image_file("no/such.png".as_ref()).is_err());
/// ```
pub fn check_image_file(path: &Path) -> std::result::Result<(), String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read the image: {e}"))?;
    if !meta.is_file() {
        return Err(
            "cannot read the image: not a regular file (a device, a pipe or a socket)".into(),
        );
    }
    if meta.len() > MAX_IMAGE_FILE_BYTES {
        return Err(format!(
            "cannot read the image: the file is {} MiB, more than the {} MiB read",
            meta.len() >> 20,
            MAX_IMAGE_FILE_BYTES >> 20
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_order_is_by_number_then_by_text() {
        let mut names = vec![
            "frame_0010.png",
            "frame_9.png",
            "frame_09.png",
            "frame_100.png",
            "frame_1a.png",
            "Frame_1.png",
            "frame_1.png",
            "a.png",
        ];
        names.sort_by(|a, b| natural_order(a, b));
        assert_eq!(
            names,
            [
                "Frame_1.png",
                "a.png",
                "frame_1.png",
                "frame_1a.png",
                "frame_09.png",
                "frame_9.png",
                "frame_0010.png",
                "frame_100.png",
            ]
        );
        assert_eq!(natural_order("x2", "x2"), Ordering::Equal);
        assert_eq!(natural_order("x", "x1"), Ordering::Less);
        // Numbers beyond any integer type still order by value.
        assert_eq!(
            natural_order("f123456789012345678901234567890", "f99"),
            Ordering::Greater
        );
    }

    #[test]
    fn a_folder_with_annotations_is_the_dataset_and_subfolders_are_not_frames() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        std::fs::create_dir(dir.path().join("more.png")).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(dir.path().join("B.JPEG"), b"").unwrap_or_else(|e| panic!("{e}"));
        let (d, skipped) = Dataset::frames(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(d.coco.images.len(), 1);
        assert!(skipped.is_empty());
        let coco = CocoDataset::new(serde_json::Value::Null);
        crate::write_json_atomic(&dir.path().join(ANNOTATIONS_FILE), &coco)
            .unwrap_or_else(|e| panic!("{e}"));
        let opened = Dataset::open_data(dir.path()).unwrap_or_else(|e| panic!("{e}"));
        assert!(opened.skipped.is_none() && opened.dataset.coco.images.is_empty());
        // A missing folder is the dataset reader's error.
        let e = Dataset::open_data(&dir.path().join("nowhere"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no such dataset folder"), "{e}");
    }
}
