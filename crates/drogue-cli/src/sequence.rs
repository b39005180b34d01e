//! The frames of a sequence, one at a time, from whatever `--data` names: a dataset folder
//! (its `annotations.json`, with truth and cameras), a plain folder of frames, or a video
//! file (MP4 or raw H.264, with the `video` feature). Each frame is decoded when it is
//! asked for: a recording of any length streams.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use drogue_geometry::Camera;
use drogue_geometry::nalgebra::Vector3;
use image::{GrayImage, RgbImage};

/// One frame's pixels.
pub struct Pixels {
    /// Grey, as the pipeline takes it.
    pub grey: GrayImage,
    /// In colour, where the sequence was opened for drawing.
    pub colour: Option<RgbImage>,
}

/// One frame of a sequence.
pub struct SequenceFrame {
    /// The frame's number: the dataset's `frame`, or its place in the sequence.
    pub index: u64,
    /// Its time in seconds: the dataset's `timestamp`, the video's, or `index / fps`.
    pub time: f64,
    /// The dataset's image id (none for a video).
    pub image_id: Option<u64>,
    /// The file's name, or for a video `NAME#INDEX`.
    pub name: String,
    /// A file stem for what is drawn of the frame: the file's, or `VIDEO_INDEX`.
    pub stem: String,
    /// Its camera: the image's own, else the default.
    pub camera: Camera,
    /// The drogue's true position where the dataset knows it.
    pub truth: Option<Vector3<f64>>,
    /// The decoded frame, or why it cannot be read.
    pub pixels: std::result::Result<Pixels, String>,
}

enum Source {
    Images {
        dataset: Box<drogue_data::Dataset>,
        /// Indices into the dataset's images, in time order.
        order: Vec<usize>,
        /// The drogue's true position by image id.
        truths: std::collections::HashMap<u64, Vector3<f64>>,
        next: usize,
        fps: f64,
    },
    #[cfg(feature = "video")]
    Video {
        reader: Box<drogue_video::VideoReader>,
        name: String,
    },
}

/// A sequence opened from `--data`.
pub struct Sequence {
    source: Source,
    data: PathBuf,
    default_camera: Camera,
    colour: bool,
}

/// The extensions read as video: `drogue_video::VIDEO_EXTENSIONS`, repeated here so that a
/// build without the `video` feature still names a video it cannot read (a test keeps the
/// two lists equal).
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "m4v", "mov", "h264", "264", "avc"];

/// Whether `path` names a video file (by its extension), whether or not this build reads
/// video.
pub fn is_video(path: &Path) -> bool {
    path.is_file()
        && path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| VIDEO_EXTENSIONS.iter().any(|v| e.eq_ignore_ascii_case(v)))
}

impl Sequence {
    /// Opens `data`: a video file, or a dataset or frame folder; frames without their own
    /// time are timed at `fps`, frames without their own camera get `default_camera`;
    /// `colour` also decodes each frame in colour. Notes on standard error say what the
    /// video holds, or how a frame folder was read.
    pub fn open(data: &Path, fps: f64, default_camera: Camera, colour: bool) -> Result<Self> {
        let source = if is_video(data) {
            Self::open_video(data, fps, colour)?
        } else {
            let dataset = crate::images::open_data(data)?.dataset;
            if dataset.coco.images.is_empty() {
                bail!("{}: the sequence has no images", data.display());
            }
            let untimed = dataset
                .coco
                .images
                .iter()
                .filter(|i| i.timestamp.is_none())
                .count();
            if untimed > 0 {
                eprintln!(
                    "note: {untimed} image(s) without a timestamp: their time is frame / {fps} fps"
                );
            }
            // Time order: by frame index, else by file name.
            let images = &dataset.coco.images;
            let mut order: Vec<usize> = (0..images.len()).collect();
            order.sort_by(|&a, &b| {
                images[a]
                    .frame
                    .cmp(&images[b].frame)
                    .then_with(|| images[a].file_name.cmp(&images[b].file_name))
            });
            let truths = dataset
                .coco
                .annotations_by_image()
                .into_iter()
                .filter_map(|(id, a)| {
                    let d = a.first()?.drogue.as_ref()?;
                    Some((id, d.position_vector()))
                })
                .collect();
            Source::Images {
                dataset: Box::new(dataset),
                order,
                truths,
                next: 0,
                fps,
            }
        };
        Ok(Self {
            source,
            data: data.to_path_buf(),
            default_camera,
            colour,
        })
    }

    #[cfg(feature = "video")]
    fn open_video(data: &Path, fps: f64, colour: bool) -> Result<Source> {
        let reader = drogue_video::VideoReader::open(data)?
            .with_fallback_fps(fps)
            .with_colour(colour);
        let info = reader.info();
        eprintln!("note: {}: {}", data.display(), info.describe());
        for n in &info.notes {
            eprintln!("note: {}: {n}", data.display());
        }
        let name = data
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Ok(Source::Video {
            reader: Box::new(reader),
            name,
        })
    }

    #[cfg(not(feature = "video"))]
    fn open_video(data: &Path, _fps: f64, _colour: bool) -> Result<Source> {
        bail!(
            "{}: this drogue was built without video support (build it with the default features, or `--features video`)",
            data.display()
        )
    }

    /// The dataset, where `--data` is a folder (for its stated geometry).
    pub fn dataset(&self) -> Option<&drogue_data::Dataset> {
        match &self.source {
            Source::Images { dataset, .. } => Some(dataset),
            #[cfg(feature = "video")]
            Source::Video { .. } => None,
        }
    }

    /// The frames' files (none for a video): outputs never land on them.
    pub fn frame_files(&self) -> Vec<PathBuf> {
        match &self.source {
            Source::Images { dataset, .. } => dataset
                .coco
                .images
                .iter()
                .map(|i| dataset.image_path(i))
                .collect(),
            #[cfg(feature = "video")]
            Source::Video { .. } => Vec::new(),
        }
    }

    /// The sequence's frame rate: the video's, else `fallback`.
    pub fn fps(&self, fallback: f64) -> f64 {
        match &self.source {
            Source::Images { .. } => fallback,
            #[cfg(feature = "video")]
            Source::Video { reader, .. } => reader.info().fps.unwrap_or(fallback),
        }
    }

    /// For a video, how far it was decoded: a line for a person, whether it was whole, and
    /// the figures for a JSON summary.
    pub fn decoding(&self) -> Option<(String, bool, serde_json::Value)> {
        match &self.source {
            Source::Images { .. } => None,
            #[cfg(feature = "video")]
            Source::Video { reader, .. } => {
                let (info, s) = (reader.info(), reader.summary());
                let json = serde_json::json!({
                    "file": self.data.display().to_string(),
                    "container": info.container,
                    "size": info.size.map(|(w, h)| [w, h]),
                    "frames_in_index": info.frames,
                    "fps": info.fps,
                    "duration_s": info.duration,
                    "decoded": s.decoded,
                    "damaged_packets": s.damaged_packets,
                    "stopped": s.stopped,
                    "complete": s.is_complete(),
                });
                Some((
                    format!("{}: {}", self.data.display(), s.describe()),
                    s.is_complete(),
                    json,
                ))
            }
        }
    }

    /// [`Sequence::decoding`], its line also printed on standard error: a note when the
    /// video was decoded whole, a warning when not.
    pub fn state_decoding(&self) -> Option<(String, bool, serde_json::Value)> {
        let decoding = self.decoding();
        if let Some((line, complete, _)) = &decoding {
            let kind = if *complete { "note" } else { "warning" };
            eprintln!("{kind}: {line}");
        }
        decoding
    }

    fn next_image(&mut self) -> Option<Result<SequenceFrame>> {
        // (Irrefutable in a build without video.)
        #[allow(irrefutable_let_patterns)]
        let Source::Images {
            dataset,
            order,
            truths,
            next,
            fps,
        } = &mut self.source
        else {
            return None;
        };
        let k = *next;
        let image = &dataset.coco.images[*order.get(k)?];
        *next += 1;
        let index = image.frame.unwrap_or(k as u64);
        let camera = match crate::measure::image_camera(&self.data, image, &self.default_camera) {
            Ok(c) => c,
            Err(e) => return Some(Err(e)),
        };
        let truth = truths.get(&image.id).copied();
        let path = dataset.image_path(image);
        let colour = self.colour;
        let pixels = crate::images::open(&path)
            .map(|decoded| Pixels {
                grey: decoded.to_luma8(),
                colour: colour.then(|| decoded.to_rgb8()),
            })
            .map_err(|e| format!("{}: {e}", path.display()));
        Some(Ok(SequenceFrame {
            index,
            time: image.timestamp.unwrap_or(index as f64 / *fps),
            image_id: Some(image.id),
            name: image.file_name.clone(),
            stem: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default(),
            camera,
            truth,
            pixels,
        }))
    }
}

impl Iterator for Sequence {
    type Item = Result<SequenceFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.source {
            Source::Images { .. } => self.next_image(),
            #[cfg(feature = "video")]
            Source::Video { reader, name } => {
                let frame = reader.next()?;
                let stem = Path::new(name.as_str())
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default();
                Some(Ok(SequenceFrame {
                    index: frame.index,
                    time: frame.time,
                    image_id: None,
                    name: format!("{name}#{}", frame.index),
                    stem: format!("{stem}_{:06}", frame.index),
                    camera: self.default_camera,
                    truth: None,
                    pixels: Ok(Pixels {
                        grey: frame.grey,
                        colour: frame.colour,
                    }),
                }))
            }
        }
    }
}

#[cfg(all(test, feature = "video"))]
mod tests {
    #[test]
    fn the_video_extensions_are_the_video_crates() {
        assert_eq!(super::VIDEO_EXTENSIONS, drogue_video::VIDEO_EXTENSIONS);
    }
}
