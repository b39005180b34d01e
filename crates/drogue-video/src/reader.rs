//! Decoding a video file into frames, one at a time.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use image::{GrayImage, RgbImage};
use openh264::decoder::{DecodedYUV, Decoder};
use openh264::formats::YUVSource;

use crate::container::{Patched, TopBox, check_index, length_prefixed_to_annex_b, top_boxes};
use crate::error::{Result, VideoError};
use crate::guard::catch_quietly;

/// What is known of a video before it is decoded.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoInfo {
    /// The file.
    pub path: PathBuf,
    /// How it is stored, in words (`"MP4, H.264"`, `"H.264 stream"`, …).
    pub container: String,
    /// Frame size in pixels as the container states it (a raw stream states none).
    pub size: Option<(u32, u32)>,
    /// Frames in the file's index (none for a raw stream or a file without its index).
    pub frames: Option<u64>,
    /// Mean frame rate from the index, frames per second.
    pub fps: Option<f64>,
    /// Duration from the index, seconds.
    pub duration: Option<f64>,
    /// What the reader had to assume (a truncated file, a missing index, …).
    pub notes: Vec<String>,
}

impl VideoInfo {
    /// One line for a person: container, size, frames, rate and duration where known.
    ///
    /// ```
    /// let info = drogue_video::VideoInfo {
    ///     path: "a.mp4".into(),
    ///     container: "MP4, H.264".into(),
    ///     size: Some((1280, 960)),
    ///     frames: Some(1800),
    ///     fps: Some(30.0),
    ///     duration: Some(60.0),
    ///     notes: vec![],
    /// };
    /// assert_eq!(info.describe(), "MP4, H.264, 1280 × 960, 1800 frames at 30.00 frames/s, 60.00 s");
    /// ```
    pub fn describe(&self) -> String {
        let mut parts = vec![self.container.clone()];
        if let Some((w, h)) = self.size {
            parts.push(format!("{w} × {h}"));
        }
        match (self.frames, self.fps) {
            (Some(n), Some(f)) => parts.push(format!("{n} frames at {f:.2} frames/s")),
            (Some(n), None) => parts.push(format!("{n} frames")),
            (None, Some(f)) => parts.push(format!("{f:.2} frames/s")),
            (None, None) => parts.push("frame count unknown until decoded".into()),
        }
        if let Some(d) = self.duration {
            parts.push(format!("{d:.2} s"));
        }
        parts.join(", ")
    }
}

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    /// Its place in presentation order, from 0 (a picture the decoder lost keeps its
    /// number: the next frame's is one more).
    pub index: u64,
    /// Its presentation time in seconds from the first frame's: from the container, or
    /// `index / fps` for a stream without times.
    pub time: f64,
    /// Its luma, expanded from H.264's video range (16–235) to 0–255.
    pub grey: GrayImage,
    /// In colour (BT.601), where the reader was asked for it ([`VideoReader::with_colour`]).
    pub colour: Option<RgbImage>,
}

/// How far a video was decoded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecodeSummary {
    /// Frames decoded.
    pub decoded: u64,
    /// Frames the index lists, where there is one.
    pub expected: Option<u64>,
    /// Packets the decoder refused (their frames skipped or concealed).
    pub damaged_packets: u64,
    /// Why decoding stopped before the end, where it did.
    pub stopped: Option<String>,
}

impl DecodeSummary {
    /// Every frame of the index decoded, no packet refused, nothing stopped early.
    pub fn is_complete(&self) -> bool {
        self.stopped.is_none()
            && self.damaged_packets == 0
            && self.expected.is_none_or(|n| n == self.decoded)
    }

    /// One line for a person.
    ///
    /// ```
    /// let s = drogue_video::DecodeSummary {
    ///     decoded: 912,
    ///     expected: Some(1800),
    ///     damaged_packets: 0,
    ///     stopped: Some("sample 913 lies past the end of the file".into()),
    /// };
    /// assert_eq!(s.describe(), "decoded 912 of 1800 frames; stopped: sample 913 lies past the end of the file");
    /// ```
    pub fn describe(&self) -> String {
        let mut s = match self.expected {
            Some(n) => format!("decoded {} of {n} frames", self.decoded),
            None => format!("decoded {} frames", self.decoded),
        };
        if self.damaged_packets > 0 {
            s.push_str(&format!(
                "; {} damaged packet(s) refused by the decoder (their frames are missing)",
                self.damaged_packets
            ));
        }
        if let Some(why) = &self.stopped {
            s.push_str(&format!("; stopped: {why}"));
        }
        s
    }
}

/// The samples' sizes as the index gives them: one for all, or one each.
enum SampleSizes {
    Fixed(u32),
    Table(Vec<u32>),
}

/// The most samples an index is read for: 77 hours at 60 frames/s.
const MAX_SAMPLES: u32 = 1 << 24;

/// Where the H.264 packets come from.
enum Packets {
    /// An MP4 track read through its index, sample by sample.
    Mp4 {
        reader: Box<mp4::Mp4Reader<Patched<BufReader<File>>>>,
        track: u32,
        next: u32,
        count: u32,
        /// The bytes of each sample's NAL length field.
        length_size: usize,
        /// The samples' sizes (from `stsz`), checked before each is read.
        sizes: SampleSizes,
        file_len: u64,
    },
    /// Length-prefixed NAL units read straight from an MP4 file's media data (no index).
    MediaData { file: BufReader<File>, left: u64 },
    /// A raw Annex-B stream, split at its start codes.
    AnnexB { data: Vec<u8>, at: usize },
}

/// A video file decoded frame by frame, in presentation order ([`Iterator`] of
/// [`VideoFrame`]); when the iterator ends, [`VideoReader::summary`] says whether every
/// frame was read and, if not, why.
pub struct VideoReader {
    info: VideoInfo,
    packets: Packets,
    decoder: Decoder,
    /// Presentation times of the index's samples, sorted, seconds from the first.
    times: Vec<f64>,
    fallback_fps: f64,
    colour: bool,
    pending: VecDeque<VideoFrame>,
    summary: DecodeSummary,
    finished: bool,
    /// The packet being fed (Annex B), reused.
    buffer: Vec<u8>,
    /// Parameter sets (SPS, PPS) to feed before the first packet.
    preamble: Vec<u8>,
    /// Pictures whose packets the decoder refused.
    lost: u64,
}

impl std::fmt::Debug for VideoReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoReader")
            .field("info", &self.info)
            .field("summary", &self.summary)
            .finish_non_exhaustive()
    }
}

/// The largest index (`moov` box) read: a 60-minute recording's is a few MiB.
const MAX_INDEX_BYTES: u64 = 256 << 20;

/// The frame rate assumed for a stream that carries no times.
pub const DEFAULT_FPS: f64 = 30.0;

impl VideoReader {
    /// Opens `path`: an MP4 (or QuickTime) file's first H.264 video track, or a raw H.264
    /// Annex-B stream, recognised by content. A stream without times is timed at 30 frames/s
    /// ([`VideoReader::with_fallback_fps`] to change it).
    pub fn open(path: &Path) -> Result<Self> {
        let io = |source| VideoError::Io {
            path: path.to_path_buf(),
            source,
        };
        // Only a regular file: a FIFO would block the open, a device never end.
        let kind = std::fs::metadata(path).map_err(io)?;
        if !kind.is_file() {
            return Err(VideoError::Container {
                path: path.to_path_buf(),
                why: "it is not a regular file (a device, a pipe or a socket): a video is read only from a file".into(),
            });
        }
        let mut file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut head = [0u8; 4];
        let n = file.read(&mut head).map_err(io)?;
        let annex_b = n == 4 && (head == [0, 0, 0, 1] || head[..3] == [0, 0, 1]);
        if annex_b {
            let mut data = Vec::new();
            file.seek(SeekFrom::Start(0)).map_err(io)?;
            file.read_to_end(&mut data).map_err(io)?;
            let info = VideoInfo {
                path: path.to_path_buf(),
                container: "H.264 stream".into(),
                size: None,
                frames: None,
                fps: None,
                duration: None,
                notes: vec![],
            };
            return Self::new(
                info,
                Packets::AnnexB { data, at: 0 },
                Vec::new(),
                Vec::new(),
            );
        }
        let boxes = top_boxes(&mut file, len).map_err(io)?;
        let known = |b: &TopBox| {
            matches!(
                &b.kind,
                b"ftyp" | b"moov" | b"mdat" | b"free" | b"skip" | b"wide" | b"moof" | b"uuid"
            )
        };
        if !boxes.first().is_some_and(known) {
            return Err(VideoError::Container {
                path: path.to_path_buf(),
                why: "neither an MP4 / QuickTime file (no `ftyp`, `moov` or `mdat` box) nor an H.264 stream (no start code)".into(),
            });
        }
        let moov = boxes
            .iter()
            .find(|b| &b.kind == b"moov" && !b.truncated(len));
        match moov {
            Some(_) => Self::open_indexed(path, file, len, &boxes),
            None => Self::open_media_data(path, file, len, &boxes),
        }
    }

    /// An MP4 file with its index.
    fn open_indexed(path: &Path, file: File, len: u64, boxes: &[TopBox]) -> Result<Self> {
        let container = |why: String| VideoError::Container {
            path: path.to_path_buf(),
            why,
        };
        let mut notes = Vec::new();
        let mut file = file;
        // What the `mp4` crate is shown: the top-level boxes up to the first that is not a
        // box (a size less than its header would make it seek back and read the same
        // header for ever), and a cut-off last box only where it is the media data (a
        // recording stopped mid-write with its index first); another box cut off, and
        // anything past it, is left out.
        let cut = boxes.iter().find(|b| b.truncated(len));
        let whole: Vec<&TopBox> = boxes.iter().filter(|b| !b.truncated(len)).collect();
        let whole_end = whole.last().map_or(0, |b| b.offset + b.size);
        let (view_end, patch) = match cut {
            Some(c) if &c.kind == b"mdat" => (len, Some(c)),
            Some(c) => {
                notes.push(format!(
                    "its last box, `{}`, is cut off and is not read",
                    String::from_utf8_lossy(&c.kind)
                ));
                (c.offset, None)
            }
            None => (whole_end, None),
        };
        if view_end < len && cut.is_none() {
            notes.push(format!(
                "its last {} bytes are not MP4 boxes and are not read",
                len - view_end
            ));
        }
        // Every index the crate reads, checked before it reads it (a box of size 0 inside
        // would keep it reading the same header for ever).
        for index_box in whole
            .iter()
            .filter(|b| matches!(&b.kind, b"moov" | b"moof"))
        {
            let name = String::from_utf8_lossy(&index_box.kind).into_owned();
            if index_box.size > MAX_INDEX_BYTES {
                return Err(container(format!(
                    "its index (`{name}`) is {} MiB, more than the {} MiB read",
                    index_box.size >> 20,
                    MAX_INDEX_BYTES >> 20
                )));
            }
            let mut index = vec![0u8; (index_box.size - index_box.header) as usize];
            file.seek(SeekFrom::Start(index_box.offset + index_box.header))
                .and_then(|_| file.read_exact(&mut index))
                .map_err(|source| VideoError::Io {
                    path: path.to_path_buf(),
                    source,
                })?;
            check_index(&index, &name)
                .map_err(|why| container(format!("its index is damaged: {why}")))?;
        }
        file.seek(SeekFrom::Start(0))
            .map_err(|source| VideoError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        let reader = BufReader::new(file);
        let patched = match patch {
            Some(cut) => {
                notes.push(format!(
                    "the file ends {} bytes early (its last box, `{}`, is cut off): frames are decoded as far as the data goes",
                    cut.offset + cut.size - len,
                    String::from_utf8_lossy(&cut.kind)
                ));
                Patched::with_size(reader, cut, len - cut.offset)
            }
            None => Patched::new(reader),
        };
        let mp4 = catch_quietly(|| mp4::Mp4Reader::read_header(patched, view_end))
            .map_err(|_| container("its index cannot be parsed".into()))?
            .map_err(|e| container(format!("its index cannot be parsed: {e}")))?;
        if mp4.is_fragmented() {
            return Err(container(
                "fragmented MP4 (`moof` boxes) is not read: remux it into a plain MP4 first (e.g. `ffmpeg -i IN -c copy OUT.mp4`)".into(),
            ));
        }
        let mut tracks: Vec<_> = mp4.tracks().values().collect();
        tracks.sort_by_key(|t| t.track_id());
        let video: Vec<_> = tracks
            .iter()
            .filter(|t| matches!(t.track_type(), Ok(mp4::TrackType::Video)))
            .collect();
        let Some(track) = video
            .iter()
            .find(|t| matches!(t.media_type(), Ok(mp4::MediaType::H264)))
        else {
            let why = if video.is_empty() {
                "the file has no video track".to_string()
            } else {
                let kinds: Vec<String> = video
                    .iter()
                    .map(|t| {
                        t.media_type()
                            .map_or_else(|_| "unknown".into(), |m| m.to_string())
                    })
                    .collect();
                format!(
                    "its video is {}, not H.264 (only H.264 is decoded: transcode it, e.g. `ffmpeg -i IN -c:v libx264 OUT.mp4`)",
                    kinds.join(", ")
                )
            };
            return Err(VideoError::Codec {
                path: path.to_path_buf(),
                why,
            });
        };
        let stbl = &track.trak.mdia.minf.stbl;
        let avcc = stbl.stsd.avc1.as_ref().map(|a| &a.avcc).ok_or_else(|| {
            container("its H.264 track has no decoder configuration (`avcC`)".into())
        })?;
        let length_size = usize::from(avcc.length_size_minus_one & 3) + 1;
        if length_size == 3 {
            return Err(container(
                "its NAL length field is 3 bytes, which H.264 does not allow".into(),
            ));
        }
        let mut preamble = Vec::new();
        for unit in avcc
            .sequence_parameter_sets
            .iter()
            .chain(&avcc.picture_parameter_sets)
        {
            preamble.extend_from_slice(&[0, 0, 0, 1]);
            preamble.extend_from_slice(&unit.bytes);
        }
        // Every count below is bounded by what the file can hold before anything is sized
        // from it: a sample of a fixed size takes that many bytes of the file, a table's
        // entries are inside the (bounded) index.
        let mut count = stbl.stsz.sample_count;
        let sizes = if stbl.stsz.sample_size > 0 {
            let fit = len / u64::from(stbl.stsz.sample_size);
            if u64::from(count) > fit {
                notes.push(format!(
                    "its index (`stsz`) claims {count} samples of {} bytes, more than the file's {len} bytes hold: only {fit} are read",
                    stbl.stsz.sample_size
                ));
                count = u32::try_from(fit).unwrap_or(u32::MAX);
            }
            SampleSizes::Fixed(stbl.stsz.sample_size)
        } else {
            SampleSizes::Table(stbl.stsz.sample_sizes.clone())
        };
        if let SampleSizes::Table(table) = &sizes {
            count = count.min(u32::try_from(table.len()).unwrap_or(u32::MAX));
        }
        if count > MAX_SAMPLES {
            return Err(container(format!(
                "its index claims {count} samples, more than the {MAX_SAMPLES} read (77 hours at 60 frames/s)"
            )));
        }
        // The `mp4` crate sums these tables' counts with a panic on overflow: refused here.
        fn overflows(mut counts: impl Iterator<Item = u32>) -> bool {
            counts.try_fold(1u32, |sum, n| sum.checked_add(n)).is_none()
        }
        if overflows(stbl.stts.entries.iter().map(|e| e.sample_count)) {
            return Err(container(
                "its time table (`stts`) counts more samples than an MP4 index can number".into(),
            ));
        }
        if let Some(ctts) = &stbl.ctts
            && overflows(ctts.entries.iter().map(|e| e.sample_count))
        {
            return Err(container(
                "its time-offset table (`ctts`) counts more samples than an MP4 index can number"
                    .into(),
            ));
        }
        // Presentation times from the decoding times (stts) and their offsets (ctts).
        let timescale = track.trak.mdia.mdhd.timescale;
        let mut times = Vec::with_capacity(count as usize);
        let mut decode_time = 0u64;
        for e in &stbl.stts.entries {
            for _ in 0..e.sample_count {
                if times.len() >= count as usize {
                    break;
                }
                times.push(decode_time as f64);
                decode_time = decode_time.saturating_add(u64::from(e.sample_delta));
            }
        }
        if times.len() < count as usize {
            notes.push(format!(
                "its index times {} of its {count} samples: the rest are not read",
                times.len()
            ));
            count = times.len() as u32;
        }
        if let Some(ctts) = &stbl.ctts {
            let offsets = ctts.entries.iter().flat_map(|e| {
                std::iter::repeat_n(f64::from(e.sample_offset), e.sample_count as usize)
            });
            for (t, o) in times.iter_mut().zip(offsets) {
                *t += o;
            }
        }
        let (frames, fps, duration) = if timescale > 0 && count > 0 {
            times.sort_by(f64::total_cmp);
            let first = times[0];
            for t in &mut times {
                *t = (*t - first) / f64::from(timescale);
            }
            let span = decode_time as f64 / f64::from(timescale);
            let fps = (span > 0.0).then(|| f64::from(count) / span);
            (Some(u64::from(count)), fps, Some(span))
        } else {
            if timescale == 0 {
                notes.push(
                    "its track's timescale is 0: frames are timed at the fallback rate".into(),
                );
            }
            times.clear();
            (Some(u64::from(count)), None, None)
        };
        let info = VideoInfo {
            path: path.to_path_buf(),
            container: "MP4, H.264".into(),
            size: Some((u32::from(track.width()), u32::from(track.height()))),
            frames,
            fps,
            duration,
            notes,
        };
        let track_id = track.track_id();
        let packets = Packets::Mp4 {
            reader: Box::new(mp4),
            track: track_id,
            next: 1,
            count,
            length_size,
            sizes,
            file_len: len,
        };
        Self::new(info, packets, times, preamble)
    }

    /// An MP4 file without its index: the media data's NAL units, in stored order.
    fn open_media_data(path: &Path, mut file: File, len: u64, boxes: &[TopBox]) -> Result<Self> {
        let Some(mdat) = boxes.iter().find(|b| &b.kind == b"mdat") else {
            return Err(VideoError::Container {
                path: path.to_path_buf(),
                why: "it has neither an index (`moov`) nor media data (`mdat`)".into(),
            });
        };
        // A writer that never came back to fill in the media data's size leaves it empty
        // (8 bytes), often followed by padding boxes: then the data runs to the end.
        let io = |source| VideoError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut start = mdat.offset + mdat.header;
        let end = if mdat.size == mdat.header {
            len
        } else {
            mdat.offset.saturating_add(mdat.size).min(len)
        };
        // Padding boxes (8 bytes, `wide`, `free` or `skip`) before the first unit.
        loop {
            let mut head = [0u8; 8];
            file.seek(SeekFrom::Start(start)).map_err(io)?;
            if start + 8 > len || file.read_exact(&mut head).is_err() {
                break;
            }
            let padding =
                head[..4] == [0, 0, 0, 8] && matches!(&head[4..], b"wide" | b"free" | b"skip");
            if !padding {
                break;
            }
            start += 8;
        }
        file.seek(SeekFrom::Start(start)).map_err(io)?;
        let info = VideoInfo {
            path: path.to_path_buf(),
            container: "MP4 without its index, H.264 assumed".into(),
            size: None,
            frames: None,
            fps: None,
            duration: None,
            notes: vec![
                "the file has no index (`moov`; a recording stopped before it was finished?): its frames are read from the media data in stored order and timed at the fallback rate; they decode only where the stream repeats its parameter sets".into(),
            ],
        };
        let packets = Packets::MediaData {
            file: BufReader::new(file),
            left: end.saturating_sub(start),
        };
        Self::new(info, packets, Vec::new(), Vec::new())
    }

    fn new(info: VideoInfo, packets: Packets, times: Vec<f64>, preamble: Vec<u8>) -> Result<Self> {
        let decoder = Decoder::new().map_err(|e| VideoError::Codec264 {
            path: info.path.clone(),
            why: e.to_string(),
        })?;
        let summary = DecodeSummary {
            expected: info.frames,
            ..DecodeSummary::default()
        };
        Ok(Self {
            info,
            packets,
            decoder,
            times,
            fallback_fps: DEFAULT_FPS,
            colour: false,
            pending: VecDeque::new(),
            summary,
            finished: false,
            buffer: Vec::new(),
            preamble,
            lost: 0,
        })
    }

    /// The frame rate for a stream without times (a raw stream, a file without its index).
    /// Rates that are not positive and finite are ignored.
    pub fn with_fallback_fps(mut self, fps: f64) -> Self {
        if fps.is_finite() && fps > 0.0 {
            self.fallback_fps = fps;
        }
        self
    }

    /// Also give each frame in colour ([`VideoFrame::colour`]).
    pub fn with_colour(mut self, colour: bool) -> Self {
        self.colour = colour;
        self
    }

    /// What the container says of the video.
    pub fn info(&self) -> &VideoInfo {
        &self.info
    }

    /// How far decoding has come: complete once the iterator has ended.
    pub fn summary(&self) -> &DecodeSummary {
        &self.summary
    }

    /// The next packet into `self.buffer` (Annex B); `Ok(false)` at the end, `Err(why)`
    /// where the rest cannot be read.
    fn next_packet(&mut self) -> std::result::Result<bool, String> {
        self.buffer.clear();
        if !self.preamble.is_empty() {
            std::mem::swap(&mut self.buffer, &mut self.preamble);
            return Ok(true);
        }
        match &mut self.packets {
            Packets::Mp4 {
                reader,
                track,
                next,
                count,
                length_size,
                sizes,
                file_len,
            } => {
                if *next > *count {
                    return Ok(false);
                }
                let id = *next;
                *next += 1;
                let size = match sizes {
                    SampleSizes::Fixed(size) => u64::from(*size),
                    SampleSizes::Table(table) => {
                        u64::from(table.get(id as usize - 1).copied().unwrap_or(0))
                    }
                };
                if size > *file_len {
                    return Err(format!(
                        "sample {id} claims {size} bytes, more than the whole file"
                    ));
                }
                let read = catch_quietly(|| reader.read_sample(*track, id));
                let sample = match read {
                    Ok(Ok(Some(s))) => s,
                    Ok(Ok(None)) => return Err(format!("sample {id} is not in the index")),
                    Ok(Err(e)) => {
                        return Err(format!(
                            "sample {id} cannot be read ({e}): the file ends before it"
                        ));
                    }
                    Err(_) => return Err(format!("sample {id}: the index is damaged")),
                };
                if length_prefixed_to_annex_b(&sample.bytes, *length_size, &mut self.buffer)
                    .is_none()
                {
                    // Damaged framing: this sample's picture is lost, the next may decode.
                    self.buffer.clear();
                    self.summary.damaged_packets += 1;
                    self.lost += 1;
                }
                Ok(true)
            }
            Packets::MediaData { file, left } => {
                if *left < 4 {
                    return Ok(false);
                }
                let mut head = [0u8; 4];
                file.read_exact(&mut head)
                    .map_err(|e| format!("the media data cannot be read: {e}"))?;
                let n = u64::from(u32::from_be_bytes(head));
                *left -= 4;
                if n == 0 || n > *left {
                    return Err(format!(
                        "a NAL unit of {n} bytes where {} are left: the media data ends or is damaged here",
                        *left
                    ));
                }
                self.buffer.extend_from_slice(&[0, 0, 0, 1]);
                let start = self.buffer.len();
                self.buffer.resize(start + n as usize, 0);
                file.read_exact(&mut self.buffer[start..])
                    .map_err(|e| format!("the media data cannot be read: {e}"))?;
                *left -= n;
                Ok(true)
            }
            Packets::AnnexB { data, at } => {
                let Some(unit) = openh264::nal_units(&data[*at..]).next() else {
                    return Ok(false);
                };
                // `unit` is a sub-slice of `data` from `at`.
                let offset = unit.as_ptr() as usize - data[*at..].as_ptr() as usize;
                *at += offset + unit.len();
                if unit.is_empty() {
                    return Ok(false);
                }
                self.buffer.extend_from_slice(unit);
                Ok(true)
            }
        }
    }
}

/// The luma plane (rows `stride` apart) on the full range into `grey` (rows `w` long).
/// Plain arithmetic, not a table, built for AVX2 too and chosen at run time: a table took
/// 0.6 ms of a 1280 × 960 frame's 4.6 ms.
#[multiversion::multiversion(targets("x86_64+avx2"))]
fn luma_to_grey(luma: &[u8], stride: usize, w: usize, grey: &mut [u8]) {
    for (out, row) in grey.chunks_exact_mut(w).zip(luma.chunks(stride)) {
        for (g, &y) in out.iter_mut().zip(row) {
            *g = video_to_full(y);
        }
    }
}

/// A luma value of H.264's video range (16–235) on the full range (0–255):
/// `round((y − 16) · 255 / 219)`, clamped, in 16-bit fixed point (equal for every value).
#[inline(always)]
fn video_to_full(y: u8) -> u8 {
    let v = u32::from(y.saturating_sub(16));
    ((v * 76_309 + 32_768) >> 16).min(255) as u8
}

/// Whether an Annex-B buffer holds a picture's slice (NAL types 1 to 5), not only
/// parameter sets or other side data.
fn has_slice(annex_b: &[u8]) -> bool {
    annex_b
        .windows(4)
        .any(|w| w[..3] == [0, 0, 1] && (1..=5).contains(&(w[3] & 0x1f)))
}

/// `yuv` as a frame, not yet numbered: grey, and in colour if asked.
fn to_frame(colour: bool, yuv: &DecodedYUV<'_>) -> Option<VideoFrame> {
    let (w, h) = yuv.dimensions();
    if w == 0 || h == 0 {
        return None;
    }
    let stride = yuv.strides().0;
    let luma = yuv.y();
    let mut grey = vec![0u8; w * h];
    if luma.len() < stride * (h - 1) + w {
        return None;
    }
    luma_to_grey(luma, stride, w, &mut grey);
    let grey = GrayImage::from_raw(w as u32, h as u32, grey)?;
    let colour = if colour {
        let mut rgb = vec![0u8; w * h * 3];
        yuv.write_rgb8(&mut rgb);
        RgbImage::from_raw(w as u32, h as u32, rgb)
    } else {
        None
    };
    // Numbered and timed by `number`, in output order.
    Some(VideoFrame {
        index: 0,
        time: 0.0,
        grey,
        colour,
    })
}

impl VideoReader {
    /// Moves the decoder's buffered frames into `pending`.
    fn flush(&mut self) {
        let frames: Vec<VideoFrame> = match self.decoder.flush_remaining() {
            Ok(yuvs) => yuvs
                .iter()
                .filter_map(|y| to_frame(self.colour, y))
                .collect(),
            Err(_) => Vec::new(),
        };
        for mut f in frames {
            self.number(&mut f);
            self.pending.push_back(f);
        }
    }

    /// Gives `frame` the next index and its time.
    fn number(&mut self, frame: &mut VideoFrame) {
        let index = self.summary.decoded + self.lost;
        frame.index = index;
        frame.time = self
            .times
            .get(index as usize)
            .copied()
            .unwrap_or(index as f64 / self.fallback_fps);
        self.summary.decoded += 1;
        let decoded = frame.grey.dimensions();
        match self.info.size {
            None => self.info.size = Some(decoded),
            // The frames are what is measured: their size, not the container's, is told.
            Some(stated) if stated != decoded => {
                self.info.notes.push(format!(
                    "its frames are {} × {} pixels, not the {} × {} its container states",
                    decoded.0, decoded.1, stated.0, stated.1
                ));
                self.info.size = Some(decoded);
            }
            Some(_) => {}
        }
    }
}

impl Iterator for VideoReader {
    type Item = VideoFrame;

    fn next(&mut self) -> Option<VideoFrame> {
        loop {
            if let Some(f) = self.pending.pop_front() {
                return Some(f);
            }
            if self.finished {
                return None;
            }
            match self.next_packet() {
                Ok(true) if self.buffer.is_empty() => {}
                Ok(true) => {
                    let decoded = match self.decoder.decode(&self.buffer) {
                        Ok(Some(yuv)) => Ok(to_frame(self.colour, &yuv)),
                        Ok(None) => Ok(None),
                        Err(e) => Err(e),
                    };
                    match decoded {
                        Ok(Some(mut f)) => {
                            self.number(&mut f);
                            return Some(f);
                        }
                        Ok(None) => {}
                        Err(_) => {
                            self.summary.damaged_packets += 1;
                            // A picture lost: later frames keep their own numbers and times.
                            if has_slice(&self.buffer) {
                                self.lost += 1;
                            }
                        }
                    }
                }
                Ok(false) => {
                    self.flush();
                    self.finished = true;
                }
                Err(why) => {
                    self.summary.stopped = Some(why);
                    self.flush();
                    self.finished = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_range_luma_maps_onto_the_full_range_as_rounding_would() {
        for y in 0..=255u8 {
            let exact = ((f64::from(y) - 16.0) * 255.0 / 219.0)
                .round()
                .clamp(0.0, 255.0);
            assert_eq!(f64::from(video_to_full(y)), exact, "luma {y}");
        }
        assert_eq!((video_to_full(16), video_to_full(235)), (0, 255));
    }

    #[test]
    fn a_slice_is_told_from_parameter_sets() {
        // SPS (7) and PPS (8) only; then an IDR slice (5).
        let sets = [0, 0, 0, 1, 0x67, 1, 2, 0, 0, 0, 1, 0x68, 3];
        assert!(!has_slice(&sets));
        let mut with_slice = sets.to_vec();
        with_slice.extend_from_slice(&[0, 0, 1, 0x65, 9]);
        assert!(has_slice(&with_slice));
    }
}
