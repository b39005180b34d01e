//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::Path;

use drogue_geometry::LandmarkScheme;
use drogue_landmarks::{LabelledDrogue, Split, load_labelled};
use drogue_synth::{DatasetSpec, Existing, Framing, SampleOptions, Scenario, write_dataset};

/// Render `count` grey `flight` crops of 48 × 48 px (seed `seed`) labelled in `scheme`
/// into `dir`.
pub fn dataset(dir: &Path, count: u64, seed: u64, scheme: LandmarkScheme) {
    let spec = DatasetSpec {
        scenario: Scenario::preset("flight").unwrap(),
        count,
        seed,
        options: SampleOptions {
            framing: Framing::Crop {
                size: 48,
                margin: 0.25,
            },
            grey: true,
            scheme,
            ..Default::default()
        },
        platform: None,
        drogue_free: false,
    };
    write_dataset(&spec, dir, Existing::Refuse, |_| {}).unwrap();
}

/// The labelled drogues of `dir`, split into training (train and validation splits) and
/// held-out (test split) ones.
pub fn split(dir: &Path) -> (Vec<LabelledDrogue>, Vec<LabelledDrogue>) {
    let (drogues, _) = load_labelled(dir).unwrap();
    drogues
        .into_iter()
        .partition(|d| Split::of(d.image_id) != Split::Test)
}
