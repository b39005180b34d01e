//! `--config FILE` and `--print-config`: the expert settings of finding and tracking the
//! drogue (`drogue_pipeline::FindConfig`), shared by `detect`, `measure` and `track`.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use drogue_pipeline::FindConfig;

/// The settings file of the commands that find the drogue.
#[derive(Debug, Clone, Default, Args)]
pub struct ConfigArgs {
    /// Expert settings of measuring, finding and tracking the drogue: a JSON file naming
    /// only what it changes, e.g. {"measurement": {"threshold_px": 12, "fit": {"ransac":
    /// {}}}} (the fusion threshold t of eq. 12–14 and the ellipse fit) or {"refinement":
    /// {"passes": [2, 2, 2]}} (each refiner stage's passes). All of them, with their
    /// defaults: --print-config; docs/DETECTION.md, "Settings".
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// Print the settings in force (the defaults with --config's changes) as JSON, and
    /// stop.
    #[arg(long)]
    pub print_config: bool,
}

impl ConfigArgs {
    /// The settings: the file's, or the defaults.
    pub fn load(&self) -> Result<FindConfig> {
        Ok(match &self.config {
            Some(path) => FindConfig::load(path)?,
            None => FindConfig::default(),
        })
    }
}
