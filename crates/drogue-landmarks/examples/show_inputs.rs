//! Write a sheet of augmented network inputs with their target landmarks drawn, to check the
//! data pipeline by eye.
//!
//! ```text
//! cargo run --release -p drogue-landmarks --example show_inputs -- DATASET OUT.png [COUNT]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rand::SeedableRng;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (drogues, _) = drogue_landmarks::load_labelled(std::path::Path::new(&args[1])).unwrap();
    let count: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(32);
    let size = 64u32;
    let columns = 8u32;
    let rows = (count as u32).div_ceil(columns);
    let mut sheet = image::RgbImage::new(columns * size * 2, rows * size * 2);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for (k, d) in drogues.iter().take(count).enumerate() {
        let p = drogue_landmarks::prepare(
            d,
            size as usize,
            &drogue_landmarks::Augmentation::default(),
            &mut rng,
        )
        .unwrap();
        let (ox, oy) = (
            (k as u32 % columns) * size * 2,
            (k as u32 / columns) * size * 2,
        );
        for y in 0..size * 2 {
            for x in 0..size * 2 {
                let v = (p.pixels[((y / 2) * size + x / 2) as usize] * 255.0) as u8;
                sheet.put_pixel(ox + x, oy + y, image::Rgb([v, v, v]));
            }
        }
        for (i, c) in p.targets.chunks(2).enumerate() {
            let (x, y) = (
                (c[0] * size as f32 * 2.0) as i64,
                (c[1] * size as f32 * 2.0) as i64,
            );
            let colour = if i == 0 || i == 16 {
                [255, 230, 0]
            } else if i < 16 {
                [0, 200, 255]
            } else {
                [255, 60, 200]
            };
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (px, py) = (x + dx, y + dy);
                if px >= 0 && py >= 0 && px < (size * 2) as i64 && py < (size * 2) as i64 {
                    sheet.put_pixel(ox + px as u32, oy + py as u32, image::Rgb(colour));
                }
            }
        }
    }
    sheet.save(&args[2]).unwrap();
}
