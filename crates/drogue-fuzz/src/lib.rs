//! A small mutational fuzzer that runs on stable Rust: every parser and loader a user can
//! feed ([`Target`]) is run on inputs mutated from a seed corpus, and an input that makes
//! one panic (or abort, or run away) is kept in the corpus, which `cargo test` replays.
//!
//! Loaders read files, so each input is written to a scratch folder first; a folder
//! target (a model folder) gets the input as one file beside valid others.

use std::path::{Path, PathBuf};

use rand::{Rng, RngExt};

/// A parser or loader under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// A landmark JSON lines file (`drogue measure --landmarks`).
    Landmarks,
    /// A box JSON lines file (`drogue measure --boxes`).
    Boxes,
    /// A camera JSON file.
    CameraJson,
    /// A ROS `camera_info` YAML file.
    CameraYaml,
    /// A drogue geometry JSON file.
    Geometry,
    /// A COCO dataset's `annotations.json` (with one valid image beside it).
    Coco,
    /// A landmark model folder's `config.json` (beside valid weights).
    ModelConfig,
    /// A landmark model folder's `model.safetensors` (beside a valid config).
    ModelWeights,
    /// A detector folder's `detector.json` (beside valid weights).
    DetectorConfig,
    /// A detector folder's `model.safetensors` (beside a valid config).
    DetectorWeights,
    /// The finder's settings (`--config`).
    Settings,
    /// An image file (PNG or JPEG), decoded and cut to the network's input.
    Image,
    /// A labelling tool's export (CVAT XML, Label Studio JSON, COCO polygons) read by
    /// `drogue label`, each drogue's contours fitted.
    ToolLabels,
    /// A video file (MP4 or raw H.264) as `--data` takes it, opened and decoded.
    Video,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 14] = [
        Target::Landmarks,
        Target::Boxes,
        Target::CameraJson,
        Target::CameraYaml,
        Target::Geometry,
        Target::Coco,
        Target::ModelConfig,
        Target::ModelWeights,
        Target::DetectorConfig,
        Target::DetectorWeights,
        Target::Settings,
        Target::Image,
        Target::ToolLabels,
        Target::Video,
    ];

    /// The name of its corpus folder.
    pub fn name(self) -> &'static str {
        match self {
            Target::Landmarks => "landmarks",
            Target::Boxes => "boxes",
            Target::CameraJson => "camera_json",
            Target::CameraYaml => "camera_yaml",
            Target::Geometry => "geometry",
            Target::Coco => "coco",
            Target::ModelConfig => "model_config",
            Target::ModelWeights => "model_weights",
            Target::DetectorConfig => "detector_config",
            Target::DetectorWeights => "detector_weights",
            Target::Settings => "settings",
            Target::Image => "image",
            Target::ToolLabels => "tool_labels",
            Target::Video => "video",
        }
    }

    /// The target of a corpus folder's name.
    pub fn from_name(name: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// The committed corpus: one folder per target, seeds and the inputs found.
pub fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus")
}

/// A small valid landmark model folder and detector folder, made once per scratch folder,
/// that the folder targets put their input beside.
#[derive(Debug)]
pub struct Scratch {
    dir: tempfile::TempDir,
}

impl Scratch {
    /// A scratch folder with the valid files the folder targets need.
    pub fn new() -> anyhow::Result<Self> {
        let dir = tempfile::tempdir()?;
        // A small network: its weights file is a seed that every mutation copies.
        let preset = drogue_landmarks::NetConfig::preset(drogue_landmarks::Arch::Sc2);
        let net = drogue_landmarks::Network::new(drogue_landmarks::NetConfig {
            hidden: 8,
            convs: preset
                .convs
                .iter()
                .map(|c| drogue_landmarks::ConvSpec { channels: 4, ..*c })
                .collect(),
            ..preset
        })?;
        drogue_landmarks::save_model(&net, &dir.path().join("model_good"))?;
        let det = drogue_detect::Detector::new(drogue_detect::DetectorConfig {
            channels: [4, 4, 4, 4],
            ..Default::default()
        })?;
        det.save(&dir.path().join("detector_good"))?;
        image::GrayImage::from_pixel(64, 48, image::Luma([128]))
            .save(dir.path().join("frame.png"))?;
        Ok(Self { dir })
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// One of the scratch's valid files (`model_good/config.json`, `frame.png`, …).
    pub fn file(&self, name: &str) -> PathBuf {
        self.path(name)
    }

    /// A folder `name` holding copies of `from`'s files, with `file` replaced by `bytes`.
    fn folder_with(&self, from: &str, file: &str, bytes: &[u8]) -> anyhow::Result<PathBuf> {
        let to = self.path("case");
        if to.exists() {
            std::fs::remove_dir_all(&to)?;
        }
        std::fs::create_dir_all(&to)?;
        for entry in std::fs::read_dir(self.path(from))? {
            let entry = entry?;
            std::fs::copy(entry.path(), to.join(entry.file_name()))?;
        }
        std::fs::write(to.join(file), bytes)?;
        Ok(to)
    }
}

/// What a loader made of an input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Read (or, for line files, read with every line accepted or reported on its own).
    Accepted,
    /// Refused with an error.
    Refused,
}

impl Outcome {
    fn of<T, E>(result: &Result<T, E>) -> Outcome {
        if result.is_ok() {
            Outcome::Accepted
        } else {
            Outcome::Refused
        }
    }
}

/// Run `target` on `bytes`. Errors are the loaders' business (a clear refusal is the
/// right answer to a bad input); only a panic, an abort or a hang is a finding. An error
/// setting up the scratch files is returned.
pub fn run(target: Target, bytes: &[u8], scratch: &Scratch) -> anyhow::Result<Outcome> {
    let file = |name: &str| -> anyhow::Result<PathBuf> {
        let p = scratch.path(name);
        std::fs::write(&p, bytes)?;
        Ok(p)
    };
    let outcome = match target {
        Target::Landmarks => {
            let p = file("lines.jsonl")?;
            let lines = drogue_data::landmark_lines(&p);
            let outcome = Outcome::of(&lines);
            if let Ok(lines) = lines {
                for frame in lines.take(10_000).flatten().flatten() {
                    let _ = drogue_geometry::measure(
                        &drogue_geometry::Camera::platform_default(),
                        &Default::default(),
                        &Default::default(),
                        &frame.landmarks,
                        &frame.bbox,
                    );
                }
            }
            outcome
        }
        Target::Boxes => Outcome::of(&drogue_data::read_box_lines(&file("boxes.jsonl")?)),
        Target::ToolLabels => {
            let labels = drogue_data::read_tool_labels(&file("labels")?);
            if let Ok(Some(l)) = &labels {
                for a in l.dataset.annotations.iter().take(100) {
                    if let Some(c) = &a.contours {
                        for points in [&c.inner, &c.outer] {
                            let p: Vec<_> = points
                                .iter()
                                .take(10_000)
                                .map(|q| drogue_geometry::nalgebra::Point2::new(q[0], q[1]))
                                .collect();
                            let _ = drogue_geometry::fit_ellipse(&p);
                        }
                    }
                    if let Some(e) = &a.ellipses {
                        let _ = (e.inner.to_ellipse(), e.outer.to_ellipse());
                    }
                }
            }
            Outcome::of(&labels)
        }
        Target::Video => {
            let reader = drogue_video::VideoReader::open(&file("clip.mp4")?);
            let outcome = Outcome::of(&reader);
            if let Ok(reader) = reader {
                let _ = reader.info().describe();
                let mut reader = reader.with_colour(true);
                for frame in reader.by_ref().take(300) {
                    let _ = frame.grey.dimensions();
                }
                let _ = reader.summary().describe();
            }
            outcome
        }
        Target::CameraJson => Outcome::of(&drogue_data::load_camera(&file("camera.json")?)),
        Target::CameraYaml => Outcome::of(&drogue_data::load_camera(&file("camera.yaml")?)),
        Target::Geometry => Outcome::of(&drogue_data::load_geometry(&file("drogue.json")?)),
        Target::Coco => {
            let root = scratch.path("dataset");
            std::fs::create_dir_all(root.join("images"))?;
            std::fs::copy(scratch.path("frame.png"), root.join("images/000000.png"))?;
            std::fs::write(root.join("annotations.json"), bytes)?;
            let dataset = drogue_data::Dataset::open(&root);
            let outcome = Outcome::of(&dataset);
            if let Ok(d) = dataset {
                let _ = d.coco.problems();
                let _ = d.coco.stated_geometry();
                for image in d.coco.images.iter().take(100) {
                    let _ = d.image_path(image);
                    if let Some(c) = &image.camera {
                        let _ = c.to_camera();
                    }
                }
                for a in d.coco.annotations.iter().take(100) {
                    let _ = a.bounding_box();
                    let _ = a.labelled_landmarks();
                    if let Some(e) = &a.ellipses {
                        let _ = (e.inner.to_ellipse(), e.outer.to_ellipse());
                    }
                }
            }
            outcome
        }
        Target::ModelConfig => {
            // Either kind of landmark model: `"arch": "lbf"` reaches the LBF loader.
            let dir = scratch.folder_with("model_good", "config.json", bytes)?;
            Outcome::of(&drogue_landmarks::LandmarkModel::load(&dir))
        }
        Target::ModelWeights => {
            let dir = scratch.folder_with("model_good", "model.safetensors", bytes)?;
            Outcome::of(&drogue_landmarks::load_model(&dir))
        }
        Target::DetectorConfig => {
            let dir = scratch.folder_with("detector_good", "detector.json", bytes)?;
            Outcome::of(&drogue_detect::Detector::load(&dir))
        }
        Target::DetectorWeights => {
            let dir = scratch.folder_with("detector_good", "model.safetensors", bytes)?;
            Outcome::of(&drogue_detect::Detector::load(&dir))
        }
        Target::Settings => match std::str::from_utf8(bytes) {
            Ok(text) => Outcome::of(&drogue_pipeline::FindConfig::from_json(text)),
            Err(_) => Outcome::Refused,
        },
        Target::Image => {
            // The decoders' own limits, then the crop every measurement makes.
            let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes));
            reader.limits(image::Limits::default());
            let decoded = reader
                .with_guessed_format()
                .map_err(anyhow::Error::from)
                .and_then(|r| r.decode().map_err(anyhow::Error::from));
            let outcome = Outcome::of(&decoded);
            if let Ok(img) = decoded {
                let grey = img.to_luma8();
                if let Ok(b) = drogue_geometry::BoundingBox::new(
                    0.0,
                    0.0,
                    f64::from(grey.width().max(1)),
                    f64::from(grey.height().max(1)),
                ) {
                    let _ = drogue_nn::box_input(&grey, &b, 64);
                }
            }
            outcome
        }
    };
    Ok(outcome)
}

/// Numbers that break parsers and size arithmetic.
const EXTREMES: [&str; 12] = [
    "0",
    "-1",
    "1e308",
    "-1e308",
    "NaN",
    "18446744073709551615",
    "4294967296",
    "1099511627776",
    "0.000001",
    "null",
    "[]",
    "{}",
];

/// One mutation of `input` (and, for splicing, `other`), at most `max_len` bytes: half the
/// time, where the input is JSON (or JSON lines), a change of its structure that keeps it
/// JSON ([`mutate_json`]), so that the loaders' checks past the parser are reached; else
/// a change of its bytes.
pub fn mutate(input: &[u8], other: &[u8], rng: &mut impl Rng, max_len: usize) -> Vec<u8> {
    if rng.random_range(0..2) == 0
        && let Some(mut out) = mutate_mp4_table(input, rng).or_else(|| mutate_nal_units(input, rng))
    {
        out.truncate(max_len);
        return out;
    }
    if rng.random_range(0..2) == 0
        && let Some(mut out) = mutate_json_text(input, rng)
    {
        out.truncate(max_len);
        return out;
    }
    mutate_bytes(input, other, rng, max_len)
}

/// The MP4 index boxes whose counts and sizes size what a reader allocates or loops over.
const MP4_TABLES: [&[u8; 4]; 12] = [
    b"stsz", b"stts", b"ctts", b"stsc", b"stco", b"co64", b"stss", b"mdhd", b"tkhd", b"mvhd",
    b"avcC", b"stsd",
];

/// Counts and sizes that break careless readers: zero, one, the largest, just below the
/// largest, and the sign bit.
const U32_EXTREMES: [u32; 7] = [
    0,
    1,
    0xFFFF_FFFF,
    0xFFFF_FFF0,
    0x7FFF_FFFF,
    0x8000_0000,
    0x10000,
];

/// An MP4 file with one 32-bit field of an index table (a sample count, a size, an entry
/// count, a time scale; within the first 32 bytes after the box's type) set to an extreme
/// value or to a random one; `None` when `input` holds none of those boxes. Random bytes
/// seldom hit these fields, and they are what a reader sizes its memory and loops from.
fn mutate_mp4_table(input: &[u8], rng: &mut impl Rng) -> Option<Vec<u8>> {
    if input.get(4..8) != Some(b"ftyp") && input.get(4..8) != Some(b"moov") {
        return None;
    }
    let found: Vec<usize> = input
        .windows(4)
        .enumerate()
        .filter(|(_, w)| MP4_TABLES.iter().any(|t| *w == &t[..]))
        .map(|(i, _)| i)
        .collect();
    let &at = found.get(rng.random_range(0..found.len().max(1)))?;
    // One of the (up to) eight fields after the type that lie inside the file.
    let room = ((input.len() - at - 4) / 4).min(8);
    if room == 0 {
        return None;
    }
    let field = at + 4 + 4 * rng.random_range(0..room);
    let value = if rng.random_range(0..4) == 0 {
        rng.random()
    } else {
        U32_EXTREMES[rng.random_range(0..U32_EXTREMES.len())]
    };
    let mut out = input.to_vec();
    out.get_mut(field..field + 4)?
        .copy_from_slice(&value.to_be_bytes());
    Some(out)
}

/// A raw H.264 stream with its NAL units (split at start codes) dropped, repeated, swapped
/// or cut short, one of them; `None` when `input` is not one.
fn mutate_nal_units(input: &[u8], rng: &mut impl Rng) -> Option<Vec<u8>> {
    if !input.starts_with(&[0, 0, 0, 1]) {
        return None;
    }
    let starts: Vec<usize> = input
        .windows(4)
        .enumerate()
        .filter(|(_, w)| *w == [0, 0, 0, 1])
        .map(|(i, _)| i)
        .collect();
    let mut units: Vec<&[u8]> = starts
        .iter()
        .zip(starts.iter().skip(1).chain([&input.len()]))
        .map(|(&a, &b)| &input[a..b])
        .collect();
    let k = rng.random_range(0..units.len());
    match rng.random_range(0..4) {
        0 if units.len() > 1 => {
            units.remove(k);
        }
        1 => {
            let unit = units[k];
            for _ in 0..rng.random_range(1..8) {
                units.insert(k, unit);
            }
        }
        2 if units.len() > 1 => {
            let j = rng.random_range(0..units.len());
            units.swap(k, j);
        }
        _ => {
            let unit = units[k];
            units[k] = &unit[..rng.random_range(4..=unit.len().max(4)).min(unit.len())];
        }
    }
    Some(units.concat())
}

/// A safetensors file with its JSON header changed by [`mutate_json`] (shapes, offsets,
/// dtypes, metadata) and its length field rewritten to match, the tensor bytes kept;
/// `None` when `input` is not one.
fn mutate_safetensors_header(input: &[u8], rng: &mut impl Rng) -> Option<Vec<u8>> {
    let len = usize::try_from(u64::from_le_bytes(input.get(..8)?.try_into().ok()?)).ok()?;
    let header = input.get(8..8usize.checked_add(len)?)?;
    let mut value: serde_json::Value = serde_json::from_slice(header).ok()?;
    mutate_json(&mut value, rng);
    let new = serde_json::to_vec(&value).ok()?;
    let mut out = (new.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&new);
    out.extend_from_slice(&input[8 + len..]);
    Some(out)
}

/// The input with one JSON value (the whole text, one line of JSON lines, or a
/// safetensors file's header) changed by [`mutate_json`]; `None` when no part of it is
/// JSON.
fn mutate_json_text(input: &[u8], rng: &mut impl Rng) -> Option<Vec<u8>> {
    if let Some(out) = mutate_safetensors_header(input, rng) {
        return Some(out);
    }
    let text = std::str::from_utf8(input).ok()?;
    if let Ok(mut value) = serde_json::from_str::<serde_json::Value>(text) {
        mutate_json(&mut value, rng);
        return serde_json::to_vec_pretty(&value).ok();
    }
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let parsed: Vec<usize> = (0..lines.len())
        .filter(|&i| serde_json::from_str::<serde_json::Value>(&lines[i]).is_ok())
        .collect();
    let &i = parsed.get(rng.random_range(0..parsed.len().max(1)))?;
    let mut value: serde_json::Value = serde_json::from_str(&lines[i]).ok()?;
    mutate_json(&mut value, rng);
    lines[i] = serde_json::to_string(&value).ok()?;
    Some(lines.join("\n").into_bytes())
}

/// Values that break loaders past the parser: extremes, other types, emptiness.
fn json_extreme(rng: &mut impl Rng) -> serde_json::Value {
    use serde_json::{Value, json};
    match rng.random_range(0..16) {
        0 => json!(0),
        1 => json!(-1),
        2 => json!(1e308),
        3 => json!(-1e308),
        4 => json!(u64::MAX),
        5 => json!(i64::MIN),
        6 => json!(1_000_000_000_000u64),
        7 => json!(4_294_967_296u64),
        8 => json!(1e-300),
        9 => Value::Null,
        10 => json!([]),
        11 => json!({}),
        12 => json!(""),
        13 => json!(true),
        14 => json!("NaN"),
        _ => json!(0.5),
    }
}

/// Change one node of `value`, picked uniformly: replaced by an extreme or another type,
/// removed from its object or array, repeated within its array, scaled, or a field added.
pub fn mutate_json(value: &mut serde_json::Value, rng: &mut impl Rng) {
    fn count(v: &serde_json::Value) -> usize {
        1 + match v {
            serde_json::Value::Array(a) => a.iter().map(count).sum(),
            serde_json::Value::Object(o) => o.values().map(count).sum(),
            _ => 0,
        }
    }
    // The `k`-th node in pre-order, changed in place; a container's child may be removed
    // or repeated by its parent.
    fn visit(v: &mut serde_json::Value, k: &mut usize, rng: &mut impl Rng) -> bool {
        if *k == 0 {
            change(v, rng);
            return true;
        }
        *k -= 1;
        match v {
            serde_json::Value::Array(a) => {
                for i in 0..a.len() {
                    if *k == 0 && rng.random_range(0..3) == 0 {
                        if rng.random_range(0..2) == 0 {
                            a.remove(i);
                        } else {
                            let item = a[i].clone();
                            for _ in 0..rng.random_range(1..64) {
                                a.insert(i, item.clone());
                            }
                        }
                        return true;
                    }
                    if visit(&mut a[i], k, rng) {
                        return true;
                    }
                }
                false
            }
            serde_json::Value::Object(o) => {
                let keys: Vec<String> = o.keys().cloned().collect();
                for key in keys {
                    if *k == 0 && rng.random_range(0..3) == 0 {
                        o.remove(&key);
                        return true;
                    }
                    if let Some(child) = o.get_mut(&key)
                        && visit(child, k, rng)
                    {
                        return true;
                    }
                }
                false
            }
            _ => false,
        }
    }
    fn change(v: &mut serde_json::Value, rng: &mut impl Rng) {
        match (rng.random_range(0..4), &*v) {
            (0, serde_json::Value::Number(n)) => {
                let x = n.as_f64().unwrap_or(0.0);
                let scaled = x * [10.0, -1.0, 1e6, 1e-6, 0.5][rng.random_range(0..5)];
                *v = serde_json::json!(scaled);
            }
            (1, serde_json::Value::Object(_)) => {
                if let serde_json::Value::Object(o) = v {
                    o.insert("unexpected".into(), json_extreme(rng));
                }
            }
            _ => *v = json_extreme(rng),
        }
    }
    let n = count(value);
    let mut k = rng.random_range(0..n);
    visit(value, &mut k, rng);
}

/// One change of `input`'s bytes (and, for splicing, `other`'s), at most `max_len` bytes.
fn mutate_bytes(input: &[u8], other: &[u8], rng: &mut impl Rng, max_len: usize) -> Vec<u8> {
    let mut out = input.to_vec();
    let rounds = 1 + rng.random_range(0..4);
    for _ in 0..rounds {
        let len = out.len();
        match rng.random_range(0..8) {
            0 if len > 0 => {
                let i = rng.random_range(0..len);
                out[i] ^= 1 << rng.random_range(0..8);
            }
            1 if len > 0 => {
                let i = rng.random_range(0..len);
                out[i] = [
                    0u8, 0xff, b'"', b'{', b'}', b'[', b']', b',', b':', b'-', b'9', 0x80,
                ][rng.random_range(0..12)];
            }
            2 if len > 0 => {
                let a = rng.random_range(0..len);
                let b = (a + rng.random_range(0..64)).min(len);
                out.drain(a..b);
            }
            3 => {
                let i = rng.random_range(0..=len);
                let n = EXTREMES[rng.random_range(0..EXTREMES.len())];
                out.splice(i..i, n.bytes());
            }
            4 if len > 0 => {
                // A number replaced by an extreme one.
                let digits: Vec<usize> = (0..len).filter(|&i| out[i].is_ascii_digit()).collect();
                if let Some(&start) = digits.get(rng.random_range(0..digits.len().max(1))) {
                    let mut end = start;
                    while end < len && (out[end].is_ascii_digit() || out[end] == b'.') {
                        end += 1;
                    }
                    let n = EXTREMES[rng.random_range(0..EXTREMES.len())];
                    out.splice(start..end, n.bytes());
                }
            }
            5 if len > 0 => {
                out.truncate(rng.random_range(0..len));
            }
            6 if !other.is_empty() && len > 0 => {
                let a = rng.random_range(0..len);
                let b = rng.random_range(0..other.len());
                let n = rng.random_range(0..(other.len() - b).min(256) + 1);
                out.splice(a..a, other[b..b + n].iter().copied());
            }
            _ if len > 0 => {
                // A run repeated (deep nesting, long lines).
                let a = rng.random_range(0..len);
                let b = (a + rng.random_range(1..32)).min(len);
                let chunk = out[a..b].to_vec();
                for _ in 0..rng.random_range(1..16) {
                    out.splice(a..a, chunk.iter().copied());
                }
            }
            _ => out.push(rng.random()),
        }
    }
    out.truncate(max_len);
    out
}

/// The inputs of a target's corpus folder (seeds and findings), sorted by name.
pub fn corpus(target: Target) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = corpus_dir().join(target.name());
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.is_file()
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    files
        .into_iter()
        .filter_map(|p| std::fs::read(&p).ok().map(|b| (p, b)))
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn json_mutations_stay_json_and_change_the_input() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let seed = br#"{"fx": 1333.3, "fy": 1333.3, "cx": 639.5, "cy": 479.5, "distortion": [0, 0, 0, 0, 0]}"#;
        let original: serde_json::Value = serde_json::from_slice(seed).unwrap();
        let mut changed = 0;
        for _ in 0..200 {
            let out = mutate_json_text(seed, &mut rng).unwrap();
            let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
            changed += usize::from(v != original);
        }
        // A node replaced by an equal value (0 by 0) is the rare exception.
        assert!(changed > 180, "{changed} of 200 changed");
    }

    #[test]
    fn one_line_of_json_lines_is_changed_and_the_others_kept() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let seed = b"{\"a\": [1, 2]}\nnot json\n{\"b\": 3}";
        for _ in 0..50 {
            let out = String::from_utf8(mutate_json_text(seed, &mut rng).unwrap()).unwrap();
            let lines: Vec<&str> = out.lines().collect();
            assert_eq!(lines.len(), 3);
            assert_eq!(lines[1], "not json");
            let kept =
                usize::from(lines[0] == "{\"a\": [1, 2]}") + usize::from(lines[2] == "{\"b\": 3}");
            assert!(kept >= 1, "{out}");
        }
    }

    #[test]
    fn a_safetensors_header_is_changed_and_its_length_kept_true() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let seed = corpus(Target::ModelWeights).remove(0).1;
        let data_len = |b: &[u8]| {
            let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
            serde_json::from_slice::<serde_json::Value>(&b[8..8 + n]).unwrap();
            b.len() - 8 - n
        };
        for _ in 0..20 {
            let out = mutate_json_text(&seed, &mut rng).unwrap();
            // The header still parses at its stated length, and the tensor bytes follow.
            assert_eq!(data_len(&out), data_len(&seed));
        }
    }

    #[test]
    fn mutations_are_seeded_and_bounded() {
        let seed = corpus(Target::Landmarks).remove(0).1;
        let run = |s| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s);
            (0..20)
                .map(|_| mutate(&seed, &seed, &mut rng, 4096))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(9), run(9));
        assert_ne!(run(9), run(10));
        assert!(run(9).iter().all(|m| m.len() <= 4096));
    }

    #[test]
    fn video_mutations_change_one_index_field_or_the_units_of_a_stream() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let by_name = |name: &str| {
            corpus(Target::Video)
                .into_iter()
                .find(|(p, _)| p.ends_with(name))
                .unwrap()
                .1
        };
        let mp4 = by_name("seed-mp4");
        for _ in 0..50 {
            let out = mutate_mp4_table(&mp4, &mut rng).unwrap();
            assert_eq!(out.len(), mp4.len());
            let differ = out.iter().zip(&mp4).filter(|(a, b)| a != b).count();
            assert!(differ <= 4, "{differ} bytes changed");
        }
        let stream = by_name("seed-h264");
        assert!(mutate_mp4_table(&stream, &mut rng).is_none());
        let changed = (0..50)
            .filter(|_| mutate_nal_units(&stream, &mut rng).unwrap() != stream)
            .count();
        assert!(changed > 25, "{changed} of 50 changed");
        assert!(mutate_nal_units(&mp4, &mut rng).is_none());
    }
}
