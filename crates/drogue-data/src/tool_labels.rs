//! Hub and rim contours drawn in the labelling tools people use, read into the project's
//! COCO (annotations with `contours` or `ellipses`, what `drogue label` turns into the 48
//! landmarks): CVAT's "CVAT for images 1.1" XML, Label Studio's JSON export, and COCO
//! files whose hub and rim are `segmentation` polygons (CVAT's and others' "COCO 1.0").
//!
//! Which shape is which contour: its label (`hub`, `inner` or `opening`; `rim`, `outer`
//! or `canopy`, any case), or, for a shape labelled otherwise (say `drogue`), a CVAT
//! attribute named `contour` with one of those values. One drogue per image: an image
//! with one hub and one rim shape becomes one annotation. Coordinates: the tools measure
//! from the image's top-left *corner*, the project from the top-left pixel's *centre*
//! (DESIGN §2), so every point moves by −0.5 px.

use std::path::Path;

use serde_json::{Map, Value, json};

use crate::coco::{
    CocoAnnotation, CocoDataset, CocoImage, ContourPoints, EllipsePair, EllipseSpec,
};
use crate::error::{DataError, Result};

/// The tool a label file came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LabelFormat {
    /// CVAT, "CVAT for images 1.1" XML: `<image>` elements with `<ellipse>`, `<polygon>`,
    /// `<polyline>` or `<points>` shapes.
    Cvat,
    /// Label Studio's JSON export: tasks whose annotations' results are `ellipselabels`,
    /// `polygonlabels` or `keypointlabels` regions, in per cent of the image.
    LabelStudio,
    /// COCO with the hub and the rim as `segmentation` polygons of two categories.
    CocoPolygons,
}

impl LabelFormat {
    /// The format's name in messages.
    pub fn name(self) -> &'static str {
        match self {
            LabelFormat::Cvat => "CVAT for images 1.1 XML",
            LabelFormat::LabelStudio => "Label Studio JSON",
            LabelFormat::CocoPolygons => "COCO segmentation polygons",
        }
    }
}

/// A tool's label file read as the project's COCO.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolLabels {
    /// Where it came from.
    pub format: LabelFormat,
    /// The images with a drogue and one annotation each, with `contours` or (both contours
    /// drawn as ellipses) `ellipses`.
    pub dataset: CocoDataset,
    /// Images or shapes left out, and why (an image without both contours, a shape with
    /// too few points, a label that is neither contour).
    pub skipped: Vec<String>,
}

/// Which contour a shape is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Hub,
    Rim,
}

fn role(name: &str) -> Option<Role> {
    match name.trim().to_ascii_lowercase().as_str() {
        "hub" | "inner" | "opening" => Some(Role::Hub),
        "rim" | "outer" | "canopy" => Some(Role::Rim),
        _ => None,
    }
}

/// One contour as drawn.
#[derive(Debug, Clone, PartialEq)]
enum Shape {
    Ellipse(EllipseSpec),
    Points(Vec<[f64; 2]>),
}

impl Shape {
    /// An ellipse from its centre, its radii along its own x and y axes and its rotation
    /// (degrees, clockwise on screen: from +u towards +v), in the tool's corner-based pixels.
    fn ellipse(cx: f64, cy: f64, rx: f64, ry: f64, rotation_deg: f64) -> Self {
        let (semi_major, semi_minor, angle_deg) = if rx >= ry {
            (rx, ry, rotation_deg)
        } else {
            (ry, rx, rotation_deg + 90.0)
        };
        Shape::Ellipse(EllipseSpec {
            centre: [cx - 0.5, cy - 0.5],
            semi_major,
            semi_minor,
            angle_deg,
        })
    }

    fn points(corner_based: impl IntoIterator<Item = [f64; 2]>) -> Self {
        Shape::Points(
            corner_based
                .into_iter()
                .map(|[u, v]| [u - 0.5, v - 0.5])
                .collect(),
        )
    }

    /// The contour as points: an ellipse sampled every 5° (exact points of it).
    fn to_points(&self) -> Vec<[f64; 2]> {
        match self {
            Shape::Points(p) => p.clone(),
            Shape::Ellipse(e) => {
                let (s, c) = e.angle_deg.to_radians().sin_cos();
                (0..72)
                    .map(|k| {
                        let t = f64::from(k) * std::f64::consts::TAU / 72.0;
                        let (x, y) = (e.semi_major * t.cos(), e.semi_minor * t.sin());
                        [e.centre[0] + c * x - s * y, e.centre[1] + s * x + c * y]
                    })
                    .collect()
            }
        }
    }
}

/// The shapes of one image.
#[derive(Debug, Default)]
struct ImageShapes {
    file_name: String,
    width: u32,
    height: u32,
    hub: Vec<Shape>,
    rim: Vec<Shape>,
}

/// Build the dataset from each image's shapes: one annotation where there is exactly one
/// hub and one rim.
fn assemble(format: LabelFormat, images: Vec<ImageShapes>, mut skipped: Vec<String>) -> ToolLabels {
    let mut dataset = CocoDataset::new(json!({ "converted_from": format.name() }));
    for image in images {
        let (hub, rim) = match (image.hub.as_slice(), image.rim.as_slice()) {
            ([hub], [rim]) => (hub, rim),
            (hubs, rims) => {
                skipped.push(format!(
                    "{}: {} hub and {} rim shape(s); one of each is one drogue",
                    image.file_name,
                    hubs.len(),
                    rims.len()
                ));
                continue;
            }
        };
        let (ellipses, contours) = match (hub, rim) {
            (Shape::Ellipse(inner), Shape::Ellipse(outer)) => (
                Some(EllipsePair {
                    inner: *inner,
                    outer: *outer,
                }),
                None,
            ),
            _ => (
                None,
                Some(ContourPoints {
                    inner: hub.to_points(),
                    outer: rim.to_points(),
                }),
            ),
        };
        // Only the images with a drogue: an unlabelled one says nothing to train on.
        let id = dataset.images.len() as u64 + 1;
        dataset.images.push(CocoImage {
            id,
            file_name: image.file_name.clone(),
            width: image.width,
            height: image.height,
            camera: None,
            timestamp: None,
            frame: None,
            extra: Map::new(),
        });
        dataset.annotations.push(CocoAnnotation {
            id: dataset.annotations.len() as u64 + 1,
            image_id: id,
            category_id: 1,
            bbox: [0.0; 4],
            area: 0.0,
            iscrowd: 0,
            num_keypoints: 0,
            keypoints: Vec::new(),
            drogue: None,
            ellipses,
            contours,
            conditions: None,
            extra: Map::new(),
        });
    }
    ToolLabels {
        format,
        dataset,
        skipped,
    }
}

/// `x1,y1;x2,y2;…` (CVAT's points attribute).
fn cvat_points(text: &str) -> std::result::Result<Vec<[f64; 2]>, String> {
    text.split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let xy: Vec<&str> = p.split(',').collect();
            match xy.as_slice() {
                [x, y] => match (x.trim().parse::<f64>(), y.trim().parse::<f64>()) {
                    (Ok(x), Ok(y)) if x.is_finite() && y.is_finite() => Ok([x, y]),
                    _ => Err(format!("`{p}` is not two numbers")),
                },
                _ => Err(format!("`{p}` is not x,y")),
            }
        })
        .collect()
}

fn read_cvat(path: &Path, text: &str) -> Result<ToolLabels> {
    let invalid = |field: &str, message: String| DataError::invalid(path, field, message);
    let doc = roxmltree::Document::parse(text).map_err(|e| invalid("", format!("not XML: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "annotations" {
        return Err(invalid(
            "",
            format!(
                "a CVAT file's root is <annotations>, not <{}>",
                root.tag_name().name()
            ),
        ));
    }
    let mut images = Vec::new();
    let mut skipped = Vec::new();
    for node in root.children().filter(|n| n.has_tag_name("image")) {
        let name = node.attribute("name").unwrap_or_default().to_string();
        let number = |attr: &str| -> Result<f64> {
            let v = node.attribute(attr).unwrap_or_default();
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    invalid(
                        &format!("image {name}: {attr}"),
                        format!("`{v}` is not a number"),
                    )
                })
        };
        let mut image = ImageShapes {
            file_name: name.clone(),
            width: number("width")? as u32,
            height: number("height")? as u32,
            ..Default::default()
        };
        for shape in node.children().filter(|n| n.is_element()) {
            let tag = shape.tag_name().name();
            let label = shape.attribute("label").unwrap_or_default();
            let attribute = shape
                .children()
                .filter(|a| a.has_tag_name("attribute") && a.attribute("name") == Some("contour"))
                .find_map(|a| a.text());
            let Some(r) = role(label).or_else(|| attribute.and_then(role)) else {
                skipped.push(format!(
                    "{name}: a <{tag}> labelled `{label}` is neither hub nor rim"
                ));
                continue;
            };
            let attr = |a: &str| -> std::result::Result<f64, String> {
                let v = shape.attribute(a).unwrap_or_default();
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or(format!("<{tag}> {a}: `{v}` is not a number"))
            };
            let parsed = match tag {
                "ellipse" => (|| {
                    Ok(Shape::ellipse(
                        attr("cx")?,
                        attr("cy")?,
                        attr("rx")?,
                        attr("ry")?,
                        shape
                            .attribute("rotation")
                            .map_or(Ok(0.0), |_| attr("rotation"))?,
                    ))
                })(),
                "polygon" | "polyline" | "points" => {
                    cvat_points(shape.attribute("points").unwrap_or_default()).map(Shape::points)
                }
                other => Err(format!("a <{other}> is not a contour shape")),
            };
            match parsed {
                Ok(s) => match r {
                    Role::Hub => image.hub.push(s),
                    Role::Rim => image.rim.push(s),
                },
                Err(e) => skipped.push(format!("{name}: {e}")),
            }
        }
        images.push(image);
    }
    Ok(assemble(LabelFormat::Cvat, images, skipped))
}

fn read_label_studio(path: &Path, tasks: &[Value]) -> Result<ToolLabels> {
    let mut images = Vec::new();
    let mut skipped = Vec::new();
    for (t, task) in tasks.iter().enumerate() {
        let source = task["data"]["image"].as_str().unwrap_or_default();
        // An uploaded file's URL ends in its name.
        let name = source.rsplit('/').next().unwrap_or_default().to_string();
        if name.is_empty() {
            return Err(DataError::invalid(
                path,
                &format!("[{t}].data.image"),
                "a Label Studio task names its image in data.image",
            ));
        }
        let mut image = ImageShapes {
            file_name: name.clone(),
            ..Default::default()
        };
        // The first annotation of the task (a reviewed task may carry several).
        let results = task["annotations"][0]["result"]
            .as_array()
            .cloned()
            .unwrap_or_default();
        for r in &results {
            let kind = r["type"].as_str().unwrap_or_default();
            let v = &r["value"];
            let (w, h) = (
                r["original_width"].as_f64().unwrap_or(0.0),
                r["original_height"].as_f64().unwrap_or(0.0),
            );
            if !(w > 0.0 && h > 0.0) {
                skipped.push(format!(
                    "{name}: a {kind} region without original_width and original_height"
                ));
                continue;
            }
            (image.width, image.height) = (w as u32, h as u32);
            let labels = v[kind]
                .as_array()
                .and_then(|l| l.first())
                .and_then(Value::as_str);
            let Some(role) = labels.and_then(role) else {
                skipped.push(format!(
                    "{name}: a {kind} region labelled {} is neither hub nor rim",
                    labels.unwrap_or("nothing")
                ));
                continue;
            };
            let num = |x: &Value| x.as_f64().filter(|v| v.is_finite());
            let shape = match kind {
                // x, y: the centre; radii in per cent of the width and of the height.
                "ellipselabels" => match (
                    num(&v["x"]),
                    num(&v["y"]),
                    num(&v["radiusX"]),
                    num(&v["radiusY"]),
                ) {
                    (Some(x), Some(y), Some(rx), Some(ry)) => Some(Shape::ellipse(
                        x * w / 100.0,
                        y * h / 100.0,
                        rx * w / 100.0,
                        ry * h / 100.0,
                        num(&v["rotation"]).unwrap_or(0.0),
                    )),
                    _ => None,
                },
                "polygonlabels" => v["points"].as_array().and_then(|p| {
                    p.iter()
                        .map(|q| Some([num(&q[0])? * w / 100.0, num(&q[1])? * h / 100.0]))
                        .collect::<Option<Vec<_>>>()
                        .map(Shape::points)
                }),
                _ => {
                    skipped.push(format!("{name}: a {kind} region is not a contour shape"));
                    continue;
                }
            };
            match (shape, role) {
                (Some(s), Role::Hub) => image.hub.push(s),
                (Some(s), Role::Rim) => image.rim.push(s),
                (None, _) => skipped.push(format!("{name}: a {kind} region without its numbers")),
            }
        }
        images.push(image);
    }
    Ok(assemble(LabelFormat::LabelStudio, images, skipped))
}

fn read_coco_polygons(path: &Path, coco: &Value) -> Result<ToolLabels> {
    let roles: std::collections::HashMap<u64, Role> = coco["categories"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|c| Some((c["id"].as_u64()?, role(c["name"].as_str()?)?)))
        .collect();
    let mut images = Vec::new();
    let mut index = std::collections::HashMap::new();
    for (k, i) in coco["images"].as_array().into_iter().flatten().enumerate() {
        let (Some(id), Some(name)) = (i["id"].as_u64(), i["file_name"].as_str()) else {
            return Err(DataError::invalid(
                path,
                &format!("images[{k}]"),
                "an image needs id and file_name",
            ));
        };
        index.insert(id, images.len());
        images.push(ImageShapes {
            file_name: name.to_string(),
            width: i["width"].as_u64().unwrap_or(0) as u32,
            height: i["height"].as_u64().unwrap_or(0) as u32,
            ..Default::default()
        });
    }
    let mut skipped = Vec::new();
    for (k, a) in coco["annotations"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        let image = a["image_id"]
            .as_u64()
            .and_then(|id| index.get(&id).copied());
        let Some(image) = image else {
            skipped.push(format!("annotations[{k}]: its image_id names no image"));
            continue;
        };
        let Some(role) = a["category_id"]
            .as_u64()
            .and_then(|c| roles.get(&c).copied())
        else {
            skipped.push(format!(
                "annotations[{k}]: its category is neither hub nor rim"
            ));
            continue;
        };
        // The polygon form (an RLE mask has no contour points to fit).
        let polygon = a["segmentation"][0].as_array().and_then(|flat| {
            let numbers: Option<Vec<f64>> = flat.iter().map(Value::as_f64).collect();
            let numbers = numbers?;
            (numbers.len() % 2 == 0)
                .then(|| numbers.chunks(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>())
        });
        match polygon {
            Some(p) => {
                let s = Shape::points(p);
                match role {
                    Role::Hub => images[image].hub.push(s),
                    Role::Rim => images[image].rim.push(s),
                }
            }
            None => skipped.push(format!(
                "annotations[{k}]: its segmentation is not a polygon [[x1, y1, x2, y2, …]]"
            )),
        }
    }
    Ok(assemble(LabelFormat::CocoPolygons, images, skipped))
}

/// Read `path` as a labelling tool's export, or `None` where it is the project's own COCO
/// (annotations with `contours` or `ellipses`, which `drogue label` reads as it is): CVAT
/// XML (by its first character `<`), Label Studio JSON (a list of tasks), COCO whose
/// categories include a hub and a rim (polygons in `segmentation`).
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("cvat.xml");
/// std::fs::write(&path, r#"<annotations><image id="0" name="a.png" width="640" height="480">
///   <ellipse label="hub" cx="320.5" cy="240.5" rx="20" ry="18" rotation="10"/>
///   <ellipse label="rim" cx="320.5" cy="240.5" rx="50" ry="45" rotation="10"/>
/// </image></annotations>"#).unwrap();
/// let labels = drogue_data::read_tool_labels(&path).unwrap().unwrap();
/// let e = labels.dataset.annotations[0].ellipses.unwrap();
/// assert_eq!(e.inner.centre, [320.0, 240.0]); // corner-based → centre-based pixels
/// assert_eq!((e.outer.semi_major, e.outer.angle_deg), (50.0, 10.0));
/// ```
pub fn read_tool_labels(path: &Path) -> Result<Option<ToolLabels>> {
    let text = std::fs::read_to_string(path).map_err(|source| DataError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    // A byte-order mark (Windows editors write one) is not content.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    if text.trim_start().starts_with('<') {
        return read_cvat(path, text).map(Some);
    }
    let value: Value = serde_json::from_str(text)
        .map_err(|e| DataError::invalid(path, "", format!("neither XML nor JSON: {e}")))?;
    match &value {
        Value::Array(tasks) => read_label_studio(path, tasks).map(Some),
        Value::Object(_) => {
            let categories = value["categories"].as_array().cloned().unwrap_or_default();
            let named = |r: Role| {
                categories
                    .iter()
                    .any(|c| c["name"].as_str().and_then(role) == Some(r))
            };
            if named(Role::Hub) && named(Role::Rim) {
                read_coco_polygons(path, &value).map(Some)
            } else {
                Ok(None)
            }
        }
        _ => Err(DataError::invalid(
            path,
            "",
            "expected a COCO object, a Label Studio task list or CVAT XML",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap_or_else(|e| panic!("{e}"));
        p
    }

    #[test]
    fn cvat_polygons_and_attributes_become_contours_and_odd_shapes_are_reported() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = write(
            dir.path(),
            "a.xml",
            r#"<?xml version="1.0" encoding="utf-8"?>
<annotations><version>1.1</version>
  <image id="0" name="f1.png" width="100" height="80">
    <polygon label="drogue" points="10.5,10.5;20.5,10.5;20.5,20.5;10.5,20.5">
      <attribute name="contour">hub</attribute>
    </polygon>
    <ellipse label="Rim" cx="15.5" cy="15.5" rx="8" ry="9" rotation="0"/>
    <box label="probe" xtl="0" ytl="0" xbr="5" ybr="5"/>
  </image>
  <image id="1" name="f2.png" width="100" height="80">
    <ellipse label="hub" cx="15" cy="15" rx="8" ry="oops"/>
  </image>
</annotations>"#,
        );
        let labels = read_tool_labels(&p)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("not read as CVAT"));
        assert_eq!(labels.format, LabelFormat::Cvat);
        assert_eq!(labels.dataset.images.len(), 1);
        assert_eq!(labels.dataset.annotations.len(), 1);
        let c = labels.dataset.annotations[0]
            .contours
            .clone()
            .unwrap_or_else(|| panic!("contours"));
        assert_eq!(c.inner[0], [10.0, 10.0]);
        // The rim's ellipse sampled: ry > rx, so the major axis is vertical.
        assert_eq!(c.outer.len(), 72);
        assert!(
            (c.outer[0][1] - (15.0 + 9.0)).abs() < 1e-9,
            "{:?}",
            c.outer[0]
        );
        let skipped = labels.skipped.join("\n");
        assert!(
            skipped.contains("`probe` is neither hub nor rim"),
            "{skipped}"
        );
        assert!(skipped.contains("ry: `oops` is not a number"), "{skipped}");
        assert!(skipped.contains("f2.png: 0 hub and 0 rim"), "{skipped}");
    }

    #[test]
    fn label_studio_percent_regions_become_pixels() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = write(
            dir.path(),
            "ls.json",
            r#"[{"id": 7, "data": {"image": "/data/upload/3/1a2b-frame_7.png"},
  "annotations": [{"result": [
    {"type": "ellipselabels", "original_width": 200, "original_height": 100,
     "value": {"x": 50, "y": 50, "radiusX": 10, "radiusY": 30, "rotation": 15, "ellipselabels": ["hub"]}},
    {"type": "polygonlabels", "original_width": 200, "original_height": 100,
     "value": {"points": [[25, 50], [50, 10], [75, 50], [50, 90], [30, 80]], "polygonlabels": ["rim"]}}]}]}]"#,
        );
        let labels = read_tool_labels(&p)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("not read as Label Studio"));
        assert_eq!(labels.format, LabelFormat::LabelStudio);
        assert_eq!(labels.dataset.images[0].file_name, "1a2b-frame_7.png");
        assert_eq!(
            (
                labels.dataset.images[0].width,
                labels.dataset.images[0].height
            ),
            (200, 100)
        );
        let c = labels.dataset.annotations[0]
            .contours
            .clone()
            .unwrap_or_else(|| panic!("contours"));
        assert_eq!(c.outer[0], [49.5, 49.5]);
        // Hub: radii 20 × 30 px, the 30 along the ellipse's own y: major axis at 105°.
        let (dx, dy) = (c.inner[0][0] - 99.5, c.inner[0][1] - 49.5);
        assert!((dx.hypot(dy) - 30.0).abs() < 1e-9);
        assert!((dy.atan2(dx).to_degrees() - 105.0).abs() < 1e-9);
    }

    #[test]
    fn coco_polygons_of_hub_and_rim_categories_and_the_projects_own_coco() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let p = write(
            dir.path(),
            "coco.json",
            r#"{"images": [{"id": 4, "file_name": "x.jpg", "width": 64, "height": 48}],
 "categories": [{"id": 1, "name": "hub"}, {"id": 2, "name": "rim"}],
 "annotations": [
  {"id": 1, "image_id": 4, "category_id": 1, "segmentation": [[1, 1, 5, 1, 5, 5, 1, 5, 0.5, 3]]},
  {"id": 2, "image_id": 4, "category_id": 2, "segmentation": [[0, 0, 9, 0, 9, 9, 0, 9, 0, 4]]},
  {"id": 3, "image_id": 9, "category_id": 2, "segmentation": [[0, 0]]},
  {"id": 4, "image_id": 4, "category_id": 1, "segmentation": {"counts": [], "size": [48, 64]}}]}"#,
        );
        let labels = read_tool_labels(&p)
            .unwrap_or_else(|e| panic!("{e}"))
            .unwrap_or_else(|| panic!("not read as COCO polygons"));
        assert_eq!(labels.format, LabelFormat::CocoPolygons);
        assert_eq!(labels.dataset.annotations.len(), 1);
        let skipped = labels.skipped.join("\n");
        assert!(
            skipped.contains("annotations[2]: its image_id names no image"),
            "{skipped}"
        );
        assert!(
            skipped.contains("annotations[3]: its segmentation is not a polygon"),
            "{skipped}"
        );
        // The project's own file is left to `drogue label` as it is.
        let own = write(
            dir.path(),
            "own.json",
            r#"{"images": [], "categories": [{"id": 1, "name": "drogue"}], "annotations": []}"#,
        );
        assert!(
            read_tool_labels(&own)
                .unwrap_or_else(|e| panic!("{e}"))
                .is_none()
        );
        let bad = write(dir.path(), "bad.json", "{not json");
        let e = read_tool_labels(&bad).unwrap_err().to_string();
        assert!(e.contains("neither XML nor JSON"), "{e}");
        let xml = write(dir.path(), "bad.xml", "<html></html>");
        let e = read_tool_labels(&xml).unwrap_err().to_string();
        assert!(e.contains("root is <annotations>"), "{e}");
    }

    #[test]
    fn a_byte_order_mark_is_not_content() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../samples/labels");
        for name in ["cvat.xml", "label_studio.json"] {
            let text =
                std::fs::read_to_string(samples.join(name)).unwrap_or_else(|e| panic!("{e}"));
            let marked = write(dir.path(), name, &format!("\u{feff}{text}"));
            let plain = read_tool_labels(&samples.join(name)).unwrap_or_else(|e| panic!("{e}"));
            let read = read_tool_labels(&marked).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(
                read.map(|t| t.dataset.annotations.len()),
                plain.map(|t| t.dataset.annotations.len()),
                "{name}"
            );
        }
    }
}
