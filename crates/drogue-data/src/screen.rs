//! A dataset's records read and checked one by one: a bad image or annotation is left out
//! and said, with its id and why, and the rest are kept, so that one bad record never
//! stops or skews a whole dataset.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::coco::{CocoCategory, CocoDataset, CocoImage};
use crate::error::Result;
use crate::parse::from_json;

/// A record of a dataset that was left out, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeftOut {
    /// The record: `image 3 (images/000003.png)`, `annotation 7`, `annotations[4]` (where
    /// it has no readable id).
    pub record: String,
    /// Why it was left out.
    pub why: String,
}

impl std::fmt::Display for LeftOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} left out: {}", self.record, self.why)
    }
}

/// `text` with the tokens `NaN`, `Infinity` and `-Infinity` outside strings (what Python's
/// `json.dump` writes for non-finite floats) replaced by `null`, and how many there were.
fn non_finite_to_null(text: &str) -> (String, usize) {
    let mut out = String::with_capacity(text.len());
    let mut count = 0;
    let mut in_string = false;
    let mut escaped = false;
    let mut rest = text;
    while let Some(c) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
        } else if c == '"' {
            in_string = true;
        } else if let Some(token) = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| rest.starts_with(t))
        {
            out.push_str("null");
            count += 1;
            rest = &rest[token.len()..];
            continue;
        }
        out.push(c);
        rest = &rest[c.len_utf8()..];
    }
    (out, count)
}

/// The record's name from its `id` where it has one.
fn record_name(kind: &str, list: &str, k: usize, value: &Value) -> String {
    match value.get("id").and_then(Value::as_u64) {
        Some(id) => format!("{kind} {id}"),
        None => format!("{list}[{k}]"),
    }
}

/// Each element of `values` as a `T`; those that are not go into `left_out`, and where
/// they name an image (`image_id`), that image and the record into `images_of_broken`.
fn each<T: DeserializeOwned>(
    values: Vec<Value>,
    (kind, list): (&str, &str),
    left_out: &mut Vec<LeftOut>,
    images_of_broken: &mut Vec<(u64, String)>,
) -> Vec<T> {
    let mut kept = Vec::with_capacity(values.len());
    for (k, value) in values.into_iter().enumerate() {
        let record = record_name(kind, list, k, &value);
        let image = value.get("image_id").and_then(Value::as_u64);
        match serde_path_to_error::deserialize::<_, T>(value) {
            Ok(t) => kept.push(t),
            Err(e) => {
                let field = e.path().to_string();
                let inner = e.into_inner();
                let why = if field == "." {
                    inner.to_string()
                } else {
                    format!("field `{field}`: {inner}")
                };
                if let Some(image) = image {
                    images_of_broken.push((image, record.clone()));
                }
                left_out.push(LeftOut { record, why });
            }
        }
    }
    kept
}

/// `annotations.json` (`path`, its text `text`) read record by record: where the whole file
/// reads as a dataset it is taken as it is; otherwise each image, category and annotation
/// that does not read is left out (a non-finite number, a field of the wrong type), and the
/// file is refused only where it is not a JSON object of such lists at all.
pub(crate) fn read_records(path: &Path, text: &str) -> Result<Records> {
    let strict = match from_json::<CocoDataset>(path, text, 0) {
        Ok(coco) => {
            return Ok(Records {
                coco,
                left_out: Vec::new(),
                images_of_broken: Vec::new(),
            });
        }
        Err(e) => e,
    };
    let (cleaned, _) = non_finite_to_null(text);
    let Ok(Value::Object(mut top)) = serde_json::from_str::<Value>(&cleaned) else {
        return Err(strict);
    };
    let mut list = |key: &str| match top.remove(key) {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(Value::Array(values)) => Ok(values),
        Some(_) => Err(()),
    };
    let (Ok(images), Ok(categories), Ok(annotations)) =
        (list("images"), list("categories"), list("annotations"))
    else {
        return Err(strict);
    };
    for key in ["images", "categories", "annotations"] {
        top.insert(key.into(), Value::Array(Vec::new()));
    }
    let Ok(mut coco) = serde_json::from_value::<CocoDataset>(Value::Object(top)) else {
        return Err(strict);
    };
    let (mut left_out, mut broken) = (Vec::new(), Vec::new());
    coco.images = each(images, ("image", "images"), &mut left_out, &mut broken);
    coco.categories = each(
        categories,
        ("category", "categories"),
        &mut left_out,
        &mut broken,
    );
    coco.annotations = each(
        annotations,
        ("annotation", "annotations"),
        &mut left_out,
        &mut broken,
    );
    Ok(Records {
        coco,
        left_out,
        images_of_broken: broken,
    })
}

/// What [`read_records`] read.
pub(crate) struct Records {
    /// The records that read.
    pub coco: CocoDataset,
    /// Those that did not.
    pub left_out: Vec<LeftOut>,
    /// The images named by annotations that did not read, with those annotations: their
    /// truth is unknown.
    pub images_of_broken: Vec<(u64, String)>,
}

/// Why an annotation's box `[x, y, w, h]` cannot be scored on its `width` × `height` image,
/// if it cannot: not finite, of no size, or wholly outside the image (partly outside is a
/// drogue at the frame's edge, and fine).
///
/// ```
/// assert_eq!(drogue_data::box_problem([10.0, 10.0, 40.0, 40.0], 64, 64), None);
/// assert!(drogue_data::box_problem([1906.0, 10.0, 40.0, 40.0], 1280, 960).unwrap().contains("outside"));
/// ```
pub fn box_problem(bbox: [f64; 4], width: u32, height: u32) -> Option<String> {
    let [x, y, w, h] = bbox;
    if bbox.iter().any(|v| !v.is_finite()) {
        return Some(format!("its bbox {bbox:?} is not four finite numbers"));
    }
    if w <= 0.0 || h <= 0.0 {
        return Some(format!(
            "its bbox {bbox:?} has no size (missing, or a width or height ≤ 0)"
        ));
    }
    if x >= f64::from(width) || y >= f64::from(height) || x + w <= 0.0 || y + h <= 0.0 {
        return Some(format!(
            "its bbox {bbox:?} lies wholly outside its {width} × {height} image"
        ));
    }
    None
}

/// The records of `coco` (the dataset in `root`) that can be used, and those that cannot:
/// an image whose id is taken twice, whose size is empty, whose file is missing or whose
/// camera is impossible; an annotation whose id is taken already, whose image or category
/// does not exist, or whose box cannot be scored. An image goes with its annotations and an
/// annotation left out takes its image with it (its truth is then unknown: a detector's
/// score on it would count a drogue as a false alarm).
pub(crate) fn screen(root: &Path, records: Records, left_out: &mut Vec<LeftOut>) -> CocoDataset {
    let Records {
        mut coco,
        left_out: unread,
        images_of_broken,
    } = records;
    left_out.extend(unread);
    let image_name = |i: &CocoImage| format!("image {} ({})", i.id, i.file_name);
    let mut uses: HashMap<u64, usize> = HashMap::new();
    for image in &coco.images {
        *uses.entry(image.id).or_default() += 1;
    }
    let all_ids: HashSet<u64> = uses.keys().copied().collect();
    let mut out_images: HashSet<u64> = HashSet::new();
    let mut keep_image = |image: &CocoImage, left_out: &mut Vec<LeftOut>| {
        let why = if uses[&image.id] > 1 {
            Some(format!("its id is used by {} images", uses[&image.id]))
        } else if image.width == 0 || image.height == 0 {
            Some(format!(
                "its size {} × {} is empty",
                image.width, image.height
            ))
        } else if !root.join(&image.file_name).is_file() {
            Some(format!(
                "its file {} is missing (or not a regular file)",
                root.join(&image.file_name).display()
            ))
        } else {
            image
                .camera
                .as_ref()
                .and_then(|c| c.to_camera().err())
                .map(|e| format!("its camera is impossible: {e}"))
        };
        match why {
            Some(why) => {
                left_out.push(LeftOut {
                    record: image_name(image),
                    why,
                });
                out_images.insert(image.id);
                false
            }
            None => true,
        }
    };
    let images: Vec<CocoImage> = std::mem::take(&mut coco.images)
        .into_iter()
        .filter(|i| keep_image(i, left_out))
        .collect();
    let by_id: HashMap<u64, &CocoImage> = images.iter().map(|i| (i.id, i)).collect();
    let categories: HashMap<u64, &CocoCategory> =
        coco.categories.iter().map(|c| (c.id, c)).collect();
    let mut annotation_ids = HashSet::new();
    let mut annotations = Vec::with_capacity(coco.annotations.len());
    let mut taken_out: Vec<(u64, String)> = images_of_broken
        .into_iter()
        .filter(|(image, _)| by_id.contains_key(image))
        .collect();
    for a in std::mem::take(&mut coco.annotations) {
        let why = if !annotation_ids.insert(a.id) {
            Some("its id is used by an earlier annotation".to_string())
        } else if !all_ids.contains(&a.image_id) {
            Some(format!("its image_id {} names no image", a.image_id))
        } else if out_images.contains(&a.image_id) {
            Some(format!("its image {} is left out", a.image_id))
        } else {
            match categories.get(&a.category_id) {
                None => Some(format!(
                    "its category_id {} names no category",
                    a.category_id
                )),
                Some(c)
                    if !a.keypoints.is_empty()
                        && c.keypoints.len() != drogue_geometry::TOTAL_LANDMARKS =>
                {
                    Some(format!(
                        "its category {} (`{}`) names {} keypoints, not the 48 of the hub and rim",
                        c.id,
                        c.name,
                        c.keypoints.len()
                    ))
                }
                Some(_) => by_id
                    .get(&a.image_id)
                    .and_then(|i| box_problem(a.bbox, i.width, i.height))
                    .or_else(|| impossible_ellipses(&a)),
            }
        };
        match why {
            Some(why) => {
                if by_id.contains_key(&a.image_id) && !out_images.contains(&a.image_id) {
                    taken_out.push((a.image_id, format!("annotation {}", a.id)));
                }
                left_out.push(LeftOut {
                    record: format!("annotation {}", a.id),
                    why,
                });
            }
            None => annotations.push(a),
        }
    }
    // An annotation left out takes its image, and the image's other annotations, with it.
    let mut gone: HashSet<u64> = HashSet::new();
    for (image_id, annotation) in taken_out {
        if gone.insert(image_id)
            && let Some(image) = by_id.get(&image_id)
        {
            left_out.push(LeftOut {
                record: image_name(image),
                why: format!("its {annotation} is left out"),
            });
        }
    }
    annotations.retain(|a| {
        let keep = !gone.contains(&a.image_id);
        if !keep {
            left_out.push(LeftOut {
                record: format!("annotation {}", a.id),
                why: format!("its image {} is left out", a.image_id),
            });
        }
        keep
    });
    coco.images = images
        .into_iter()
        .filter(|i| !gone.contains(&i.id))
        .collect();
    coco.annotations = annotations;
    coco
}

/// Why an annotation's stated hub and rim ellipses cannot be one drogue's, if they cannot.
fn impossible_ellipses(a: &crate::CocoAnnotation) -> Option<String> {
    let pair = a.ellipses.as_ref()?;
    match (pair.inner.to_ellipse(), pair.outer.to_ellipse()) {
        (Ok(hub), Ok(rim)) => drogue_geometry::impossible_pair(&hub, &rim)
            .map(|why| format!("its ellipses are impossible: {why}")),
        (Err(e), _) => Some(format!("field `ellipses.inner`: {e}")),
        (_, Err(e)) => Some(format!("field `ellipses.outer`: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_tokens_become_null_outside_strings_only() {
        let (text, n) =
            non_finite_to_null(r#"{"a": NaN, "b": [-Infinity, Infinity], "c": "NaN \" NaN"}"#);
        assert_eq!(text, r#"{"a": null, "b": [null, null], "c": "NaN \" NaN"}"#);
        assert_eq!(n, 3);
    }

    #[test]
    fn boxes_outside_their_image_or_without_size_cannot_be_scored() {
        assert_eq!(box_problem([10.0, 10.0, 40.0, 40.0], 64, 64), None);
        // Partly outside is a drogue at the frame's edge: kept.
        assert_eq!(box_problem([-20.0, 50.0, 40.0, 40.0], 64, 64), None);
        for bbox in [
            [5000.0, 5000.0, 40.0, 40.0],
            [-50.0, 0.0, 40.0, 40.0],
            [0.0, 0.0, 0.0, 0.0],
            [1.0, 1.0, -4.0, 4.0],
            [f64::NAN, 1.0, 4.0, 4.0],
        ] {
            assert!(box_problem(bbox, 64, 64).is_some(), "{bbox:?}");
        }
    }
}
