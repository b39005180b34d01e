//! `drogue-fuzz`: the fuzzing campaign. A supervisor runs a worker process (this binary
//! with `--worker`) under a memory limit; the worker mutates each target's corpus and runs
//! the target on every input, writing the input it is about to run to
//! `corpus/TARGET/.current` first. A panic is caught and its input saved; an abort (e.g. an
//! allocation the size of a corrupt header) or a hang kills the worker, and the supervisor
//! saves `.current` as the finding and starts a new worker.
//!
//! ```text
//! cargo run --release -p drogue-fuzz -- --minutes 60 [--target NAME] [--seed N]
//! ```
//! Prints per target the inputs run and the findings; findings go into the corpus, which
//! `cargo test -p drogue-fuzz` replays.
#![allow(clippy::print_stdout)]

use std::collections::HashMap;
use std::io::Write;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use drogue_fuzz::{Scratch, Target, corpus, corpus_dir, mutate, run};
use rand::{RngExt, SeedableRng};

/// Memory limit of a worker, KiB (an input that allocates past it is a finding).
const MEMORY_KIB: u64 = 4 * 1024 * 1024;
/// Longest an input may run before it counts as a hang.
const HANG: Duration = Duration::from_secs(20);
/// How often a worker reports its counts.
const REPORT: Duration = Duration::from_secs(10);
/// Largest input, bytes.
const MAX_LEN: usize = 64 * 1024;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let targets: Vec<Target> = match value("--target") {
        Some(name) => {
            vec![Target::from_name(&name).with_context(|| format!("no target `{name}`"))?]
        }
        None => Target::ALL.to_vec(),
    };
    let seed: u64 = value("--seed").map_or(Ok(1), |s| s.parse())?;
    if args.iter().any(|a| a == "--write-seeds") {
        return write_seeds();
    }
    if args.iter().any(|a| a == "--worker") {
        let seconds: u64 = value("--seconds").context("--seconds")?.parse()?;
        return worker(&targets, seed, Duration::from_secs(seconds));
    }
    let minutes: f64 = value("--minutes").map_or(Ok(1.0), |s| s.parse())?;
    supervise(&targets, seed, Duration::from_secs_f64(minutes * 60.0))
}

/// Run workers until `total` has passed, saving what kills one.
fn supervise(targets: &[Target], seed: u64, total: Duration) -> Result<()> {
    let exe = std::env::current_exe()?;
    let start = Instant::now();
    let mut round = 0u64;
    let mut runs: HashMap<String, u64> = HashMap::new();
    let mut findings: HashMap<String, u64> = HashMap::new();
    let mut accepted: HashMap<String, u64> = HashMap::new();
    while start.elapsed() < total {
        let left = total.saturating_sub(start.elapsed()).as_secs().max(1);
        let names: Vec<&str> = targets.iter().map(|t| t.name()).collect();
        let mut cmd = Command::new("sh");
        let mut line = format!(
            // (A worker stuck on an input — a loop that never ends — is killed past its own
            // deadline, and the input in `.current` saved as a finding.)
            "ulimit -v {MEMORY_KIB}; exec timeout -s KILL {} \"{}\" --worker --seconds {left} --seed {}",
            left + HANG.as_secs() + 10,
            exe.display(),
            seed.wrapping_add(round)
        );
        if targets.len() == 1 {
            line.push_str(&format!(" --target {}", names[0]));
        }
        cmd.arg("-c").arg(line).stdout(Stdio::piped());
        let child = cmd.spawn()?;
        let out = child.wait_with_output()?;
        for l in String::from_utf8_lossy(&out.stdout).lines() {
            // "runs TARGET N" and "finding TARGET FILE" lines from the worker.
            let parts: Vec<&str> = l.split_whitespace().collect();
            match parts.as_slice() {
                ["runs", t, n, a] => {
                    *runs.entry(t.to_string()).or_default() += n.parse::<u64>().unwrap_or(0);
                    *accepted.entry(t.to_string()).or_default() += a.parse::<u64>().unwrap_or(0);
                }
                ["finding", t, _] => *findings.entry(t.to_string()).or_default() += 1,
                _ => {}
            }
        }
        if !out.status.success() {
            // The worker died on the input in some target's `.current`.
            for t in targets {
                let current = corpus_dir().join(t.name()).join(".current");
                if let Ok(bytes) = std::fs::read(&current) {
                    let name = format!("abort-{:016x}", hash(&bytes));
                    std::fs::write(corpus_dir().join(t.name()).join(&name), &bytes)?;
                    println!("abort {} {name} ({})", t.name(), out.status);
                    *findings.entry(t.name().to_string()).or_default() += 1;
                }
                let _ = std::fs::remove_file(&current);
            }
        }
        round += 1;
    }
    println!(
        "\n{:<18} {:>12} {:>10} {:>10} {:>9}",
        "target", "inputs", "accepted", "refused", "findings"
    );
    for t in targets {
        let n = runs.get(t.name()).copied().unwrap_or(0);
        let a = accepted.get(t.name()).copied().unwrap_or(0);
        println!(
            "{:<18} {:>12} {:>10} {:>10} {:>9}",
            t.name(),
            n,
            a,
            n - a.min(n),
            findings.get(t.name()).copied().unwrap_or(0)
        );
    }
    println!(
        "{:.1} minutes, {round} worker(s)",
        start.elapsed().as_secs_f64() / 60.0
    );
    Ok(())
}

fn hash(bytes: &[u8]) -> u64 {
    // FNV-1a: a stable name for a finding.
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Mutate and run every target in turn until `time` has passed.
fn worker(targets: &[Target], seed: u64, time: Duration) -> Result<()> {
    let scratch = Scratch::new()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut pools: Vec<Vec<Vec<u8>>> = targets
        .iter()
        .map(|t| corpus(*t).into_iter().map(|(_, b)| b).collect())
        .collect();
    if pools.iter().any(Vec::is_empty) {
        bail!("every target needs a seed in {}", corpus_dir().display());
    }
    // A panic is a finding, not the end of the worker; its message is not needed on stderr.
    std::panic::set_hook(Box::new(|_| {}));
    let start = Instant::now();
    let mut counts = vec![0u64; targets.len()];
    let mut accepted = vec![0u64; targets.len()];
    let mut last_report = Instant::now();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    'outer: while start.elapsed() < time {
        for (k, t) in targets.iter().enumerate() {
            let pool = &pools[k];
            let base = &pool[rng.random_range(0..pool.len())];
            let other = &pool[rng.random_range(0..pool.len())];
            // Weights files are larger than text inputs: room to grow past the seed.
            let input = mutate(base, other, &mut rng, MAX_LEN.max(base.len() + 4096));
            let current = corpus_dir().join(t.name()).join(".current");
            std::fs::write(&current, &input)?;
            let began = Instant::now();
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run(*t, &input, &scratch)
            }));
            let _ = std::fs::remove_file(&current);
            counts[k] += 1;
            // An error setting up the scratch files is the harness's, not the target's.
            if let Ok(Ok(drogue_fuzz::Outcome::Accepted)) = outcome {
                accepted[k] += 1;
            }
            if let Ok(Err(e)) = &outcome {
                bail!("scratch files for {}: {e:#}", t.name());
            }
            if outcome.is_err() {
                let name = format!("panic-{:016x}", hash(&input));
                std::fs::write(corpus_dir().join(t.name()).join(&name), &input)?;
                writeln!(out, "finding {} {name}", t.name())?;
            } else if began.elapsed() > HANG {
                let name = format!("slow-{:016x}", hash(&input));
                std::fs::write(corpus_dir().join(t.name()).join(&name), &input)?;
                writeln!(out, "finding {} {name}", t.name())?;
            }
            // Keep a few mutants as parents: the search goes deeper than one step.
            if rng.random_range(0..64) == 0 && pools[k].len() < 256 {
                pools[k].push(input);
            }
            if last_report.elapsed() > REPORT {
                // Counts so far, so that a worker that dies later still counts its inputs.
                report(&mut out, targets, &mut counts, &mut accepted)?;
                last_report = Instant::now();
            }
            if start.elapsed() >= time {
                break 'outer;
            }
        }
    }
    report(&mut out, targets, &mut counts, &mut accepted)
}

/// Print the inputs run and accepted since the last report, per target, and reset them.
fn report(
    out: &mut impl Write,
    targets: &[Target],
    counts: &mut [u64],
    accepted: &mut [u64],
) -> Result<()> {
    for ((t, n), a) in targets
        .iter()
        .zip(counts.iter_mut())
        .zip(accepted.iter_mut())
    {
        writeln!(out, "runs {} {n} {a}", t.name())?;
        (*n, *a) = (0, 0);
    }
    out.flush()?;
    Ok(())
}

/// Seed the folder targets' corpora with the scratch's valid files (the others' seeds are
/// copies of `samples/` and small hand-written files).
fn write_seeds() -> Result<()> {
    let scratch = Scratch::new()?;
    for (target, file) in [
        (Target::ModelConfig, "model_good/config.json"),
        (Target::ModelWeights, "model_good/model.safetensors"),
        (Target::DetectorConfig, "detector_good/detector.json"),
        (Target::DetectorWeights, "detector_good/model.safetensors"),
        (Target::Image, "frame.png"),
    ] {
        let dir = corpus_dir().join(target.name());
        std::fs::create_dir_all(&dir)?;
        std::fs::copy(scratch.file(file), dir.join("seed"))?;
    }
    // A JPEG beside the PNG: the other decoder users feed.
    let gradient = image::GrayImage::from_fn(48, 32, |x, y| image::Luma([(x * 5 + y * 3) as u8]));
    gradient.save(
        corpus_dir()
            .join(Target::Image.name())
            .join("seed-jpeg.jpg"),
    )?;
    // Videos: a small MP4, the same cut before its index, and its frames as a raw stream.
    let video = corpus_dir().join(Target::Video.name());
    std::fs::create_dir_all(&video)?;
    let mp4 = video.join("seed-mp4");
    let mut writer = drogue_video::VideoWriter::create(&mp4, 10.0)?;
    for k in 0..6u32 {
        writer.push(&image::RgbImage::from_fn(48, 32, |x, y| {
            let v = if (x as i32 - 10 - 4 * k as i32).pow(2) + (y as i32 - 16).pow(2) < 64 {
                20
            } else {
                150 + (x % 8) as u8 * 5
            };
            image::Rgb([v, v, v])
        }))?;
    }
    writer.finish()?;
    let bytes = std::fs::read(&mp4)?;
    // ftyp (32 bytes), mdat's header and the padding box (16), then the samples.
    let media = &bytes[48..];
    std::fs::write(video.join("seed-cut"), &bytes[..48 + media.len() / 2])?;
    let mut raw = Vec::new();
    let mut rest = media;
    while rest.len() >= 4 {
        let n = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        if n == 0 || n + 4 > rest.len() {
            break;
        }
        raw.extend_from_slice(&[0, 0, 0, 1]);
        raw.extend_from_slice(&rest[4..4 + n]);
        rest = &rest[4 + n..];
    }
    std::fs::write(video.join("seed-h264"), raw)?;
    // Issue 38's index fields: a fixed sample size of 1000 bytes for 0xFFFFFFF0 samples
    // (a 32 GiB allocation before), and a time table counting 0xFFFFFFFF samples (a panic
    // in the `mp4` crate before).
    let patched = |tag: &[u8; 4], fields: &[(usize, u32)]| -> Option<Vec<u8>> {
        let at = bytes.windows(4).position(|w| w == tag)?;
        let mut out = bytes.clone();
        for &(offset, value) in fields {
            out.get_mut(at + offset..at + offset + 4)?
                .copy_from_slice(&value.to_be_bytes());
        }
        Some(out)
    };
    if let Some(stsz) = patched(b"stsz", &[(8, 1000), (12, 0xFFFF_FFF0)]) {
        std::fs::write(video.join("seed-stsz-count"), stsz)?;
    }
    if let Some(stts) = patched(b"stts", &[(12, 0xFFFF_FFFF)]) {
        std::fs::write(video.join("seed-stts-count"), stts)?;
    }
    let settings = corpus_dir().join(Target::Settings.name());
    std::fs::create_dir_all(&settings)?;
    std::fs::write(
        settings.join("seed-full"),
        drogue_pipeline::FindConfig::default().to_json(),
    )?;
    Ok(())
}
