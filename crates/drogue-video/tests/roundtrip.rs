//! Videos written by `VideoWriter` read back by `VideoReader`, whole, cut short, damaged,
//! and as raw streams.

use std::path::{Path, PathBuf};

use drogue_video::{VideoError, VideoReader, VideoWriter};
use image::RgbImage;

/// Frame `k`: a dark disc of radius 40 px at x = 100 + 6k on a checkered ground.
fn frame(k: u32, (w, h): (u32, u32)) -> RgbImage {
    let cx = 100.0 + 6.0 * k as f32;
    RgbImage::from_fn(w, h, |x, y| {
        let r = ((x as f32 - cx).powi(2) + (y as f32 - h as f32 / 2.0).powi(2)).sqrt();
        let ground = 140 + ((x / 20 + y / 20) % 2) as u8 * 50;
        let v = if r < 40.0 { 20 } else { ground };
        image::Rgb([v, v / 2 + 60, v])
    })
}

fn write(path: &Path, frames: u32, fps: f64) {
    let mut writer = VideoWriter::create(path, fps).unwrap_or_else(|e| panic!("{e}"));
    for k in 0..frames {
        writer
            .push(&frame(k, (320, 240)))
            .unwrap_or_else(|e| panic!("{e}"));
    }
    assert_eq!(
        writer.finish().unwrap_or_else(|e| panic!("{e}")),
        u64::from(frames)
    );
}

/// The x of the darkest column's centre of mass: where the disc is.
fn disc_x(grey: &image::GrayImage) -> f64 {
    let (mut sum, mut n) = (0.0, 0.0);
    for (x, _, p) in grey.enumerate_pixels() {
        if p.0[0] < 60 {
            sum += f64::from(x);
            n += 1.0;
        }
    }
    sum / n
}

fn temp() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("clip.mp4");
    (dir, path)
}

#[test]
fn a_written_video_reads_back_with_its_frames_times_and_pixels() {
    let (_dir, path) = temp();
    write(&path, 20, 25.0);
    let mut reader = VideoReader::open(&path)
        .unwrap_or_else(|e| panic!("{e}"))
        .with_colour(true);
    let info = reader.info().clone();
    assert_eq!(info.size, Some((320, 240)));
    assert_eq!(info.frames, Some(20));
    assert!((info.fps.unwrap_or(0.0) - 25.0).abs() < 1e-6, "{info:?}");
    assert!(
        (info.duration.unwrap_or(0.0) - 0.8).abs() < 1e-6,
        "{info:?}"
    );
    assert!(info.notes.is_empty(), "{:?}", info.notes);
    let frames: Vec<_> = reader.by_ref().collect();
    assert_eq!(frames.len(), 20);
    assert!(reader.summary().is_complete(), "{:?}", reader.summary());
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(f.index, k as u64);
        assert!((f.time - k as f64 / 25.0).abs() < 1e-9, "{}", f.time);
        // The disc where it was drawn, to a fraction of a pixel.
        let x = disc_x(&f.grey);
        assert!((x - (100.0 + 6.0 * k as f64)).abs() < 0.5, "frame {k}: {x}");
        // Grey and colour close to the drawn frame (lossy, but not by much).
        let drawn = frame(k as u32, (320, 240));
        let want = image::DynamicImage::ImageRgb8(drawn.clone()).to_luma8();
        let grey_error = f
            .grey
            .pixels()
            .zip(want.pixels())
            .map(|(a, b)| (f64::from(a.0[0]) - f64::from(b.0[0])).abs())
            .sum::<f64>()
            / (320.0 * 240.0);
        assert!(grey_error < 4.0, "frame {k}: mean grey error {grey_error}");
        let colour = f.colour.as_ref().unwrap_or_else(|| panic!("no colour"));
        let green_error = colour
            .pixels()
            .zip(drawn.pixels())
            .map(|(a, b)| (f64::from(a.0[1]) - f64::from(b.0[1])).abs())
            .sum::<f64>()
            / (320.0 * 240.0);
        assert!(
            green_error < 5.0,
            "frame {k}: mean green error {green_error}"
        );
    }
}

#[test]
fn a_video_cut_off_before_its_index_is_decoded_as_far_as_it_goes() {
    let (dir, path) = temp();
    write(&path, 30, 30.0);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    // The index is written last: cut the file in the middle of its media data.
    let cut = dir.path().join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap_or_else(|e| panic!("{e}"));
    let mut reader = VideoReader::open(&cut)
        .unwrap_or_else(|e| panic!("{e}"))
        .with_fallback_fps(10.0);
    assert!(
        reader.info().notes[0].contains("no index"),
        "{:?}",
        reader.info()
    );
    let frames: Vec<_> = reader.by_ref().collect();
    let s = reader.summary();
    assert!(
        frames.len() > 5 && frames.len() < 30,
        "{} frames",
        frames.len()
    );
    assert!(!s.is_complete());
    assert!(
        s.stopped.as_deref().is_some_and(|w| w.contains("ends")),
        "{s:?}"
    );
    assert!(
        (frames[4].time - 0.4).abs() < 1e-9,
        "timed at the fallback rate"
    );
    // The frames that came are the right ones.
    for f in &frames {
        let x = disc_x(&f.grey);
        assert!(
            (x - (100.0 + 6.0 * f.index as f64)).abs() < 0.5,
            "frame {}: {x}",
            f.index
        );
    }
}

#[test]
fn damaged_media_data_is_decoded_around_and_counted() {
    let (dir, path) = temp();
    // Three seconds: key frames at 0 and 2 s.
    write(&path, 90, 30.0);
    let mut bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    // Overwrite a stretch in the middle of the media data (not its length fields alone).
    let mid = bytes.len() / 2;
    for b in &mut bytes[mid..mid + 400] {
        *b = 0x5a;
    }
    let bad = dir.path().join("damaged.mp4");
    std::fs::write(&bad, &bytes).unwrap_or_else(|e| panic!("{e}"));
    let mut reader = VideoReader::open(&bad).unwrap_or_else(|e| panic!("{e}"));
    let frames: Vec<_> = reader.by_ref().collect();
    let s = reader.summary().clone();
    // Never a crash; the frames up to the damage and from the next key frame (at 2 s) come
    // through, with their own numbers and times, and the summary is honest.
    assert!(frames.len() >= 40, "{s:?}");
    assert_eq!(s.decoded, frames.len() as u64);
    let last = frames.last().map_or(0, |f| f.index);
    assert_eq!(last, 89, "{s:?}");
    for f in &frames {
        assert!((f.time - f.index as f64 / 30.0).abs() < 1e-9);
        let x = disc_x(&f.grey);
        // (Frames before the damage; the decoder's concealment may pass a damaged frame
        // on, near but not exact.)
        if x.is_finite() && f.index < 10 {
            assert!(
                (x - (100.0 + 6.0 * f.index as f64)).abs() < 0.5,
                "frame {}: {x}",
                f.index
            );
        }
    }
    assert_eq!(s.expected, Some(90));
    assert!(s.damaged_packets > 0 && !s.is_complete(), "{s:?}");
}

#[test]
fn a_raw_h264_stream_reads_at_the_fallback_rate() {
    use openh264::encoder::Encoder;
    use openh264::formats::{RgbSliceU8, YUVBuffer};
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("clip.h264");
    let mut encoder = Encoder::new().unwrap_or_else(|e| panic!("{e}"));
    let mut stream = Vec::new();
    for k in 0..12 {
        let f = frame(k, (160, 120));
        let yuv = YUVBuffer::from_rgb8_source(RgbSliceU8::new(f.as_raw(), (160, 120)));
        let encoded = encoder.encode(&yuv).unwrap_or_else(|e| panic!("{e}"));
        encoded.write_vec(&mut stream);
    }
    std::fs::write(&path, &stream).unwrap_or_else(|e| panic!("{e}"));
    let mut reader = VideoReader::open(&path)
        .unwrap_or_else(|e| panic!("{e}"))
        .with_fallback_fps(12.0);
    assert_eq!(reader.info().container, "H.264 stream");
    assert_eq!(reader.info().frames, None);
    let frames: Vec<_> = reader.by_ref().collect();
    assert_eq!(frames.len(), 12);
    assert!((frames[6].time - 0.5).abs() < 1e-9);
    assert_eq!(reader.info().size, Some((160, 120)));
    assert!(reader.summary().is_complete(), "{:?}", reader.summary());
}

#[test]
fn files_that_are_not_videos_are_refused_with_the_reason() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let text = dir.path().join("notes.mp4");
    std::fs::write(&text, "these are notes, not a video").unwrap_or_else(|e| panic!("{e}"));
    let e = VideoReader::open(&text).unwrap_err();
    assert!(matches!(e, VideoError::Container { .. }), "{e}");
    assert!(
        e.to_string().contains("notes.mp4: not a readable video"),
        "{e}"
    );
    let empty = dir.path().join("empty.mp4");
    std::fs::write(&empty, "").unwrap_or_else(|e| panic!("{e}"));
    assert!(VideoReader::open(&empty).is_err());
    let missing = VideoReader::open(&dir.path().join("missing.mp4")).unwrap_err();
    assert!(matches!(missing, VideoError::Io { .. }), "{missing}");
    // An MP4 box structure with neither index nor media data.
    let mut boxes = 16u32.to_be_bytes().to_vec();
    boxes.extend_from_slice(b"ftypisom\0\0\0\0");
    let hollow = dir.path().join("hollow.mp4");
    std::fs::write(&hollow, &boxes).unwrap_or_else(|e| panic!("{e}"));
    let e = VideoReader::open(&hollow).unwrap_err().to_string();
    assert!(e.contains("neither an index"), "{e}");
}

#[test]
fn the_writer_refuses_bad_frames_and_leaves_no_partial_file() {
    let (dir, path) = temp();
    assert!(VideoWriter::create(&path, 0.0).is_err());
    assert!(VideoWriter::create(&path, f64::NAN).is_err());
    let mut writer = VideoWriter::create(&path, 30.0).unwrap_or_else(|e| panic!("{e}"));
    writer
        .push(&frame(0, (321, 241)))
        .unwrap_or_else(|e| panic!("{e}"));
    let e = writer.push(&frame(1, (200, 100))).unwrap_err().to_string();
    assert!(e.contains("every frame of a video has one size"), "{e}");
    // Dropped unfinished: nothing under the name, no temporary file left.
    drop(writer);
    assert!(!path.exists());
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .map(|d| d.filter_map(|e| e.ok()).collect())
        .unwrap_or_default();
    assert!(left.is_empty(), "{left:?}");
    // No frame: an error, no file.
    let e = VideoWriter::create(&path, 30.0)
        .and_then(VideoWriter::finish)
        .unwrap_err();
    assert!(e.to_string().contains("no frame"), "{e}");
    assert!(!path.exists());
    // An odd size is cropped to even sides.
    let mut writer = VideoWriter::create(&path, 30.0).unwrap_or_else(|e| panic!("{e}"));
    writer
        .push(&frame(0, (321, 241)))
        .unwrap_or_else(|e| panic!("{e}"));
    writer.finish().unwrap_or_else(|e| panic!("{e}"));
    let reader = VideoReader::open(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(reader.info().size, Some((320, 240)));
}

/// `data` with the four bytes at `at + offset` (where `at` is the first `tag`) set to `value`.
fn patch_after(data: &mut [u8], tag: &[u8; 4], offset: usize, value: u32) {
    let at = data
        .windows(4)
        .position(|w| w == tag)
        .unwrap_or_else(|| panic!("no {tag:?} box"));
    data[at + offset..at + offset + 4].copy_from_slice(&value.to_be_bytes());
}

#[test]
fn counts_in_the_index_are_bounded_by_what_the_file_holds() {
    let (dir, path) = temp();
    write(&path, 6, 30.0);
    let valid = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    // `stsz`: version and flags, then the sample size and the count. A fixed size of 1000
    // bytes for 0xFFFFFFF0 samples made the reader allocate 32 GiB and abort.
    let mut sizes = valid.clone();
    patch_after(&mut sizes, b"stsz", 8, 1000);
    patch_after(&mut sizes, b"stsz", 12, 0xFFFF_FFF0);
    let damaged = dir.path().join("stsz.mp4");
    std::fs::write(&damaged, &sizes).unwrap_or_else(|e| panic!("{e}"));
    let mut reader = VideoReader::open(&damaged).unwrap_or_else(|e| panic!("{e}"));
    let note = reader.info().notes.join(" ");
    assert!(note.contains("more than the file's"), "{note}");
    assert!(reader.info().frames.unwrap_or(u64::MAX) <= valid.len() as u64 / 1000);
    assert!(reader.by_ref().count() <= 6);
    // `stts`: version and flags, the entry count, then the first entry's sample count. One
    // of 0xFFFFFFFF made the `mp4` crate panic while reading a sample.
    let mut times = valid.clone();
    patch_after(&mut times, b"stts", 12, 0xFFFF_FFFF);
    let damaged = dir.path().join("stts.mp4");
    std::fs::write(&damaged, &times).unwrap_or_else(|e| panic!("{e}"));
    let e = VideoReader::open(&damaged).unwrap_err().to_string();
    assert!(
        e.contains("stts.mp4") && e.contains("time table (`stts`)"),
        "{e}"
    );
}

#[cfg(unix)]
#[test]
fn only_regular_files_are_read_as_video() {
    let e = VideoReader::open(Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
}

#[test]
fn the_frames_size_is_told_where_the_container_states_another() {
    let (dir, path) = temp();
    write(&path, 3, 30.0);
    let mut bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{e}"));
    // The `avc1` sample entry's width, 24 bytes into its fields (the entry inside `stsd`,
    // not the brand of that name in `ftyp`).
    let stsd = bytes
        .windows(4)
        .position(|w| w == b"stsd")
        .unwrap_or_else(|| panic!("no stsd"));
    let at = stsd
        + bytes[stsd..]
            .windows(4)
            .position(|w| w == b"avc1")
            .unwrap_or_else(|| panic!("no avc1"));
    bytes[at + 28..at + 30].copy_from_slice(&999u16.to_be_bytes());
    let lying = dir.path().join("lying.mp4");
    std::fs::write(&lying, &bytes).unwrap_or_else(|e| panic!("{e}"));
    let mut reader = VideoReader::open(&lying).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(reader.info().size, Some((999, 240)));
    assert_eq!(reader.by_ref().count(), 3);
    assert_eq!(reader.info().size, Some((320, 240)));
    let notes = reader.info().notes.join(" ");
    assert!(
        notes.contains("320 × 240 pixels, not the 999 × 240"),
        "{notes}"
    );
}
