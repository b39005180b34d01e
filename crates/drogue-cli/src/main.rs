//! `drogue`: monocular drogue position measurement for probe-and-drogue aerial refuelling.

/// `println!` that hands a failed write back with `?` instead of panicking: standard output
/// closed by its reader (`drogue … | head -1`) ends the run quietly in [`main`].
macro_rules! outln {
    () => {{
        use std::io::Write as _;
        writeln!(std::io::stdout())?
    }};
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)?
    }};
}

mod bench;
mod bench_video;
mod config;
mod detect;
mod eval;
mod experiment;
mod export;
mod finder;
mod images;
mod label;
mod landmarks;
mod measure;
mod models;
mod output;
mod sequence;
mod show;
mod synth;
mod track;
mod track_report;
mod train;
mod train_detector;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Monocular drogue position measurement for probe-and-drogue autonomous aerial refuelling.
///
/// From the drogue's 48 landmarks (16 on the black hub, 32 on the canopy rim) the system
/// fits an ellipse to each contour, computes each circle's 3-D pose, combines the two
/// through the drogue's known geometry and reports the drogue's position and axis in the
/// camera frame (X right, Y down, Z forward, metres).
#[derive(Debug, Parser)]
///
/// Without a subcommand, runs the main job: the platform experiment (Table IV) with the
/// shipped model, writing its report to target/drogue/report.
#[command(name = "drogue", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    Measure(measure::MeasureArgs),
    Synth(synth::SynthArgs),
    Show(show::ShowArgs),
    Label(label::LabelArgs),
    Train(train::TrainArgs),
    Eval(eval::EvalArgs),
    #[command(subcommand)]
    Experiment(experiment::Experiment),
    Export(export::ExportArgs),
    Bench(bench::BenchArgs),
    Detect(detect::DetectArgs),
    TrainDetector(train_detector::TrainDetectorArgs),
    Track(track::TrackArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => experiment::platform(
            &experiment::PlatformArgs {
                data: None,
                seed: 1,
                model: None,
                threshold: 10.0,
                coaxial_offset_weight: drogue_geometry::COAXIAL_OFFSET_WEIGHT,
                report: None,
                force: false,
                json: false,
            },
            true,
        ),
        Some(Command::Measure(args)) => measure::run(&args),
        Some(Command::Synth(args)) => synth::run(&args),
        Some(Command::Show(args)) => show::run(&args),
        Some(Command::Label(args)) => label::run(&args),
        Some(Command::Train(args)) => train::run(&args),
        Some(Command::Eval(args)) => eval::run(&args),
        Some(Command::Experiment(e)) => experiment::run(&e),
        Some(Command::Export(args)) => export::run(&args),
        Some(Command::Bench(args)) => bench::run(&args),
        Some(Command::Detect(args)) => detect::run(&args),
        Some(Command::TrainDetector(args)) => train_detector::train(&args),
        Some(Command::Track(args)) => track::run(&args),
    };
    match result {
        Ok(code) => code,
        // A closed pipe (`drogue … | head`) is the reader's choice, not an error.
        Err(error)
            if error
                .chain()
                .filter_map(|e| e.downcast_ref::<std::io::Error>())
                .any(|e| e.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(error) => {
            eprintln!("error: {}", message(&error));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes joined by ": ", each cause left out where the text so far already
/// says it (the library errors name their OS error in their own message).
fn message(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_os_error_already_in_the_message_is_not_repeated() {
        let os = std::io::Error::from(std::io::ErrorKind::NotFound);
        let inner = anyhow::Error::new(drogue_data::DataError::Read {
            path: "a.json".into(),
            source: os,
        });
        let e = inner.context("reading the dataset");
        let m = super::message(&e);
        assert_eq!(m.matches("not found").count(), 1, "{m}");
        assert!(
            m.starts_with("reading the dataset: a.json: cannot read"),
            "{m}"
        );
    }
}
