//! Position error under Gaussian landmark noise, for every method the geometry crate has.
//!
//! ```text
//! cargo run --release -p drogue-geometry --example noise_study -- [SIGMA_PX] [POSES] [SEED] [COAXIAL_OFFSET_WEIGHT]
//! ```
//!
//! Random drogue poses (hub 2.5–25 m ahead, tilt up to 40°, the whole rim in a 1280×960
//! view, the paper's platform camera, the full-size drogue), exact `major-axis` landmarks
//! plus N(0, σ²) noise per coordinate, boxes from the exact rim. Prints the mean average
//! relative error (DESIGN §4) per method and per range band.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "../tests/support/mod.rs"]
mod support;

use drogue_geometry::{
    Camera, DrogueGeometry, MeasureConfig, PositionError, martinez, measure, yin,
};
use nalgebra::Vector3;
use rand::SeedableRng;

const METHODS: [&str; 7] = [
    "fused (paper, eq. 11)",
    "inner only (1O)",
    "outer only (1O')",
    "mean of 1O and 1O'",
    "closed form, mean",
    "Martinez [3]",
    "Yin [37]",
];

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let parse =
        |i: usize, default: f64| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default);
    let sigma = parse(0, 0.5);
    let poses = parse(1, 2000.0) as usize;
    let seed = parse(2, 3.0) as u64;
    let config = MeasureConfig {
        coaxial_offset_weight: parse(3, drogue_geometry::COAXIAL_OFFSET_WEIGHT),
        ..Default::default()
    };
    let camera = Camera::platform_default();
    let geometry = DrogueGeometry::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let bands = [(2.5, 8.0), (8.0, 16.0), (16.0, 25.0)];
    // sums[band][method], counts[band]
    let mut sums = vec![[0.0f64; METHODS.len()]; bands.len() + 1];
    let mut counts = vec![0usize; bands.len() + 1];
    let mut cases = std::collections::BTreeMap::<&str, usize>::new();
    let mut failed = 0;
    for _ in 0..poses {
        let (pose, image) = support::random_pose(&mut rng, &camera, &geometry, 40.0);
        let landmarks = support::noisy(&mut rng, &image.landmarks, sigma);
        let Ok(m) = measure(&camera, &geometry, &config, &landmarks, &image.bbox) else {
            failed += 1;
            continue;
        };
        let (Ok(ci), Ok(co)) = (&m.inner, &m.outer) else {
            failed += 1;
            continue;
        };
        *cases.entry(m.case.name()).or_default() += 1;
        let through_rim = co.pose.centre - co.pose.normal * geometry.depth();
        let closed = support::closed_form_mean(&camera, &geometry, &landmarks);
        let estimates: [Option<Vector3<f64>>; 7] = [
            Some(m.position),
            Some(ci.pose.centre),
            Some(through_rim),
            Some(0.5 * (ci.pose.centre + through_rim)),
            closed,
            martinez(&camera, &geometry, &co.fit.ellipse).ok(),
            yin(&camera, &geometry, &ci.fit.ellipse).ok(),
        ];
        if estimates.iter().any(Option::is_none) {
            failed += 1;
            continue;
        }
        let band = bands
            .iter()
            .position(|(lo, hi)| pose.position.z >= *lo && pose.position.z < *hi)
            .unwrap_or(0);
        for b in [band, bands.len()] {
            counts[b] += 1;
            for (k, e) in estimates.iter().enumerate() {
                if let Some(e) = e {
                    sums[b][k] += PositionError::new(e, &pose.position)
                        .map(|x| x.average_relative)
                        .unwrap_or(f64::NAN);
                }
            }
        }
    }
    println!(
        "Mean average relative position error (%), σ = {sigma} px, {poses} poses, seed {seed}"
    );
    print!("{:<24}", "method");
    for (lo, hi) in bands {
        print!(" {:>11}", format!("{lo}-{hi} m"));
    }
    println!(" {:>11}", "all");
    for (k, name) in METHODS.iter().enumerate() {
        print!("{name:<24}");
        for b in 0..=bands.len() {
            print!(" {:>11.4}", 100.0 * sums[b][k] / counts[b].max(1) as f64);
        }
        println!();
    }
    print!("{:<24}", "frames");
    for c in &counts {
        print!(" {c:>11}");
    }
    println!();
    println!("fusion cases: {cases:?}; frames not measured: {failed}");
}
