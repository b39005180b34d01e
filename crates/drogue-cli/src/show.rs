//! `drogue show`: a dataset's labels drawn over its images, and a contact sheet.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Result, bail};
use clap::Args;
use drogue_data::Dataset;
use drogue_viz::{Overlay, contact_sheet, draw};

/// Draw each image's box, landmarks (hub cyan, rim magenta, landmark 1 yellow, hidden ones
/// hollow) and both ellipses, and a contact sheet of them all.
///
/// Writes OUT/IMAGE for each image (its file name in the dataset) and the contact sheet
/// OUT/contact_sheet.png.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// The dataset folder (with annotations.json).
    dataset: PathBuf,

    /// Output folder; refused if it exists and is not empty unless --force.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,

    /// Draw at most this many images (the first ones).
    #[arg(long, default_value_t = 64)]
    limit: usize,

    /// Upscale factor of the drawings (small crops need 3–4).
    #[arg(
        long,
        default_value_t = 0,
        value_parser = clap::value_parser!(u32).range(0..=16),
        help = "Upscale factor of the drawings, at most 16 [default: 4 for images under 200 px, else 1]"
    )]
    zoom: u32,

    /// Columns of the contact sheet (1–64).
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=64))]
    columns: u32,

    /// Tile size of the contact sheet, pixels (16–1024).
    #[arg(long, default_value_t = 192, value_parser = clap::value_parser!(u32).range(16..=1024))]
    tile: u32,

    /// File name of the contact sheet inside OUT; its extension picks the format (.png, .jpg).
    #[arg(long, value_name = "NAME", default_value = "contact_sheet.png")]
    sheet: String,

    /// Write into a non-empty output folder (files of the same names are replaced).
    #[arg(long)]
    force: bool,
}

/// Run `drogue show`.
pub fn run(args: &ShowArgs) -> Result<ExitCode> {
    let dataset = Dataset::open(&args.dataset)?;
    crate::images::warn_left_out(&args.dataset, &dataset);
    let mut out_dir = crate::output::OutputDir::create(&args.out, args.force)?;
    let sheet_name = Path::new(&args.sheet);
    if sheet_name.components().count() != 1 {
        bail!(
            "--sheet {}: a file name inside --out, not a path",
            args.sheet
        );
    }
    for image in dataset.coco.images.iter().take(args.limit) {
        out_dir.protect(&dataset.image_path(image));
    }
    let by_image = dataset.coco.annotations_by_image();
    let mut tiles = Vec::new();
    // A record left out is not drawn: the exit status says so.
    let mut failures = dataset.left_out.len();
    for image in dataset.coco.images.iter().take(args.limit) {
        let path = dataset.image_path(image);
        let pixels = match crate::images::open(&path) {
            Ok(p) => p.to_rgb8(),
            Err(e) => {
                eprintln!("error: {}: {e}", path.display());
                failures += 1;
                continue;
            }
        };
        let mut overlay = Overlay::default();
        for a in by_image.get(&image.id).into_iter().flatten() {
            overlay.bbox = a.bounding_box().ok();
            if let Ok(l) = a.labelled_landmarks() {
                overlay.inner = l
                    .landmarks
                    .inner()
                    .iter()
                    .copied()
                    .zip(l.visibility[..16].iter().copied())
                    .collect();
                overlay.outer = l
                    .landmarks
                    .outer()
                    .iter()
                    .copied()
                    .zip(l.visibility[16..].iter().copied())
                    .collect();
            }
            if let Some(e) = &a.ellipses {
                overlay.inner_ellipse = e.inner.to_ellipse().ok();
                overlay.outer_ellipse = e.outer.to_ellipse().ok();
            }
        }
        let zoom = if args.zoom > 0 {
            args.zoom
        } else if pixels.width().max(pixels.height()) < 200 {
            4
        } else {
            1
        };
        let drawn = draw(&pixels, &overlay, zoom)?;
        let name = crate::output::OutputDir::inside_name(Path::new(&image.file_name));
        let out = out_dir.path(&name)?;
        if out != args.out.join(&image.file_name) {
            eprintln!("note: {} drawn as {}", image.file_name, out.display());
        }
        drogue_report::write_png(&drawn, &out)?;
        tiles.push(drawn);
    }
    let sheet_path = out_dir.path(sheet_name)?;
    drogue_report::write_png(&contact_sheet(&tiles, args.columns, args.tile), &sheet_path)?;
    eprintln!(
        "drew {} images into {} ({})",
        tiles.len(),
        args.out.display(),
        sheet_path.display()
    );
    Ok(if failures == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
