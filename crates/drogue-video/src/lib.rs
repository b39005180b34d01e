//! Video files in and out (issue 26): flight-test recordings are MP4 files with H.264
//! video, or raw H.264 streams, not folders of frames.
//!
//! - [`VideoReader`] decodes an MP4 file's first H.264 track (or a raw Annex-B `.h264`
//!   stream) into grey frames — and colour ones on request — with their presentation
//!   times, one at a time: a recording of any length streams in constant memory. A
//!   truncated or damaged file is decoded as far as it goes and [`VideoReader::summary`]
//!   states the rest; an MP4 file cut off before its index (`moov`, which most recorders
//!   write last) is read from its media data alone.
//! - [`VideoWriter`] encodes RGB frames into an MP4 file, written under a temporary name and
//!   renamed when finished, so that an interrupted run leaves no half-written video.
//!
//! The codec is Cisco's OpenH264 (the `openh264` crate, BSD-2, built from source with the
//! C++ compiler cargo finds; no system package), the container the `mp4` crate.
//!
//! ```
//! use drogue_video::{VideoReader, VideoWriter};
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("clip.mp4");
//! let mut writer = VideoWriter::create(&path, 30.0).unwrap();
//! for k in 0..10u32 {
//!     let frame = image::RgbImage::from_fn(64, 48, |x, _| image::Rgb([(x * 4 + k) as u8; 3]));
//!     writer.push(&frame).unwrap();
//! }
//! assert_eq!(writer.finish().unwrap(), 10);
//! let mut reader = VideoReader::open(&path).unwrap();
//! assert_eq!(reader.info().frames, Some(10));
//! let frames: Vec<_> = reader.by_ref().collect();
//! assert_eq!(frames.len(), 10);
//! assert!((frames[3].time - 0.1).abs() < 1e-9);
//! assert_eq!(frames[0].grey.dimensions(), (64, 48));
//! assert!(reader.summary().is_complete());
//! ```

mod container;
mod error;
mod guard;
mod reader;
mod writer;

pub use error::{Result, VideoError};
pub use reader::{DecodeSummary, VideoFrame, VideoInfo, VideoReader};
pub use writer::{DEFAULT_BITS_PER_PIXEL, VideoWriter};

/// The file name extensions read as video (any case): MP4 and QuickTime containers, and raw
/// H.264 Annex-B streams.
pub const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "m4v", "mov", "h264", "264", "avc"];

/// Whether `path` names a video file by its extension ([`VIDEO_EXTENSIONS`]).
///
/// ```
/// use std::path::Path;
/// assert!(drogue_video::is_video(Path::new("flight/approach.MP4")));
/// assert!(!drogue_video::is_video(Path::new("frames/0001.png")));
/// ```
pub fn is_video(path: &std::path::Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| VIDEO_EXTENSIONS.iter().any(|v| e.eq_ignore_ascii_case(v)))
}
