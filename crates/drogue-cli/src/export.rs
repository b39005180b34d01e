//! `drogue export`: the landmark network in a standard format for other engines.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use drogue_nn::ParamSet;

/// Export the landmark network as ONNX, for other inference engines.
///
/// ONNX opset 13: input `image` [N, 1, S, S] (grey, 0–1,
/// the box resampled to the network's input side), output `landmarks` [N, K]: box-normalised
/// x, y pairs (equation 4), K = 96 (16 hub then 32 rim landmarks) for every architecture
/// but SC1 (32) and SC2 (64). The same weights as the model folder, named by its
/// checkpoint keys.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Write the ONNX model to this file.
    #[arg(long, value_name = "FILE")]
    onnx: PathBuf,

    /// The model folder [default: the shipped MPDCNN, models/mpdcnn, or $DROGUE_MODEL].
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,

    /// Replace an existing file.
    #[arg(long)]
    force: bool,
}

/// Run `drogue export`.
pub fn run(args: &ExportArgs) -> Result<ExitCode> {
    let model = args
        .model
        .clone()
        .unwrap_or_else(crate::eval::default_model);
    // The model folder's own files are the run's inputs.
    let inputs: Vec<PathBuf> = std::fs::read_dir(&model)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .collect();
    crate::output::refuse_input(&args.onnx, &inputs, "--onnx path")?;
    crate::output::replaceable(&args.onnx, args.force)?;
    let network = crate::eval::load_network(&model)?;
    let bytes = network.to_onnx();
    drogue_data::write_bytes_atomic(&args.onnx, &bytes)
        .with_context(|| format!("{}: cannot write", args.onnx.display()))?;
    eprintln!(
        "wrote {} ({}, {} parameters, {:.1} MB)",
        args.onnx.display(),
        network.config().arch.name(),
        network.parameter_count(),
        bytes.len() as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}
