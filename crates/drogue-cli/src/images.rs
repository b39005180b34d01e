//! Reading a user's image: PNG, JPEG and the other formats the image crate decodes, as
//! grey, within the decoder's memory limit, with a message that says the bound.

use std::path::Path;

use image::GrayImage;

/// The decoder's memory limit (the image crate's default), bytes.
const DECODE_LIMIT: u64 = 512 * 1024 * 1024;

/// `path` decoded and converted to grey; the error (which the caller prefixes with the
/// path) says why, and for an image too large to decode, the bound.
///
/// ```text
/// cannot read the image: Memory limit exceeded (images are decoded within
/// 512 MiB: up to about 23000 × 23000 grey or 13000 × 13000 RGB pixels)
/// ```
pub fn open_grey(path: &Path) -> Result<GrayImage, String> {
    open(path).map(|i| i.to_luma8())
}

/// `path` decoded as it is stored (grey or colour), the error as [`open_grey`]'s.
pub fn open(path: &Path) -> Result<image::DynamicImage, String> {
    drogue_data::check_image_file(path)?;
    image::open(path).map_err(why)
}

/// Why an image cannot be read, with the bound where it is too large.
fn why(error: image::ImageError) -> String {
    match error {
        e @ image::ImageError::Limits(_) => {
            let side = |bytes_per_pixel: f64| {
                let s = (DECODE_LIMIT as f64 / bytes_per_pixel).sqrt();
                (s / 1000.0).floor() * 1000.0
            };
            format!(
                "cannot read the image: {e} (images are decoded within {} MiB: up to about \
                 {:.0} × {:.0} grey or {:.0} × {:.0} RGB pixels)",
                DECODE_LIMIT / (1024 * 1024),
                side(1.0),
                side(1.0),
                side(3.0),
                side(3.0),
            )
        }
        e => format!("cannot read the image: {e}"),
    }
}

/// A warning on standard error for each record the dataset in `dir` left out.
pub fn warn_left_out(dir: &Path, dataset: &drogue_data::Dataset) {
    for record in &dataset.left_out {
        eprintln!(
            "warning: {}: {record}",
            dir.join(drogue_data::ANNOTATIONS_FILE).display()
        );
    }
}

/// The `--data` folder `dir`: its `annotations.json`, or, without one, its PNG and JPEG
/// files as frames in natural order of their names (a note on standard error says so and
/// counts the other files skipped). `skipped` is `None` for an annotated dataset.
pub fn open_data(dir: &Path) -> anyhow::Result<drogue_data::OpenedData> {
    use anyhow::Context;
    if dir.is_file() {
        anyhow::bail!(
            "{}: is a file, but neither a dataset folder nor a video this build reads ({}): convert another video first, e.g. `ffmpeg -i IN -c:v libx264 -bf 0 OUT.mp4`",
            dir.display(),
            crate::sequence::VIDEO_EXTENSIONS
                .iter()
                .map(|e| format!(".{e}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let opened = drogue_data::Dataset::open_data(dir)
        .with_context(|| format!("reading the data folder {}", dir.display()))?;
    warn_left_out(dir, &opened.dataset);
    if let Some(skipped) = &opened.skipped {
        let others = match skipped.len() {
            0 => String::new(),
            n => format!(
                "; {n} other file(s) skipped ({}{})",
                skipped
                    .iter()
                    .take(3)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
                if n > 3 { ", …" } else { "" }
            ),
        };
        eprintln!(
            "note: {} has no {}: its {} image file(s) are read as frames in the order of their names, without annotations or cameras{others}",
            dir.display(),
            drogue_data::ANNOTATIONS_FILE,
            opened.dataset.coco.images.len()
        );
    }
    Ok(opened)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unreadable_image_says_why_and_a_too_large_one_gets_the_bound() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"not a png").unwrap_or_else(|e| panic!("{e}"));
        let e = open_grey(&bad).unwrap_err();
        assert!(e.starts_with("cannot read the image"), "{e}");
        // An image whose decoding would pass the limit.
        let limits = image::ImageError::Limits(image::error::LimitError::from_kind(
            image::error::LimitErrorKind::InsufficientMemory,
        ));
        let e = why(limits);
        assert!(
            e.contains("512 MiB") && e.contains("23000 × 23000 grey"),
            "{e}"
        );
    }
}
