//! `drogue bench --video FILE`: a recording tracked as `drogue track` tracks it, on one
//! thread, with the decode and the tracking of every frame timed apart.

use std::path::Path;
#[cfg(feature = "video")]
use std::time::Instant;

use anyhow::{Result, bail};
#[cfg(feature = "video")]
use drogue_pipeline::{FinderWorkspace, Tracker};
#[cfg(feature = "video")]
use serde_json::json;

/// The CPU's model name (`/proc/cpuinfo`), where the system says it.
#[cfg(feature = "video")]
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// Tracks `video` with the shipped models (or `model`) on one thread and prints (or, with
/// `json`, writes as one JSON object) the frames per second with the decode, and the
/// median and 90th percentile of the decode and of the tracking per frame.
#[cfg(feature = "video")]
pub fn run(video: &Path, model: Option<&Path>, json_out: bool) -> Result<()> {
    let find = drogue_pipeline::FindConfig::default();
    let pipeline = crate::finder::finding_pipeline(model, &find)?;
    let finder = crate::finder::build_finder(
        pipeline,
        None,
        &crate::finder::RefinerArgs::default(),
        &find,
        crate::finder::Thresholds::Configured,
    )?;
    let mut reader = drogue_video::VideoReader::open(video)?;
    eprintln!("{}: {}", video.display(), reader.info().describe());
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut tracker = Tracker::new(find.tracker());
    let mut ws = FinderWorkspace::default();
    let (mut decode, mut track) = (Vec::new(), Vec::new());
    let mut statuses = std::collections::BTreeMap::<&str, usize>::new();
    let start = Instant::now();
    pool.install(|| {
        loop {
            let t0 = Instant::now();
            let Some(frame) = reader.next() else {
                break;
            };
            let t1 = Instant::now();
            let tracked = tracker.track(&finder, &frame.grey, frame.time, &mut ws);
            let t2 = Instant::now();
            decode.push((t1 - t0).as_secs_f64());
            track.push((t2 - t1).as_secs_f64());
            *statuses.entry(tracked.status.name()).or_default() += 1;
        }
    });
    let wall = start.elapsed().as_secs_f64();
    let frames = decode.len();
    if frames == 0 {
        bail!(
            "{}: no frame decoded ({})",
            video.display(),
            reader.summary().describe()
        );
    }
    let (total_decode, total_track) = (decode.iter().sum::<f64>(), track.iter().sum::<f64>());
    // Median and 90th percentile (`quantiles` gives median, p10, p90).
    let [d50, _, d90] = crate::bench::quantiles(&mut decode);
    let [t50, _, t90] = crate::bench::quantiles(&mut track);
    let (d, t) = ([d50, d90], [t50, t90]);
    let fps = frames as f64 / wall;
    let cpu = cpu_name();
    let summary = reader.summary();
    if json_out {
        outln!(
            "{}",
            json!({
                "video": video.display().to_string(),
                "cpu": cpu,
                "frames": frames,
                "frames_per_s": fps,
                "decode_ms": {"median": 1e3 * d[0], "p90": 1e3 * d[1], "mean": 1e3 * total_decode / frames as f64},
                "track_ms": {"median": 1e3 * t[0], "p90": 1e3 * t[1], "mean": 1e3 * total_track / frames as f64},
                "status": statuses,
                "decoding": summary.describe(),
            })
        );
    } else {
        outln!("{} on one thread of {cpu}:", video.display());
        outln!(
            "  {frames} frames in {wall:.2} s: {fps:.1} frames/s with the decode ({})",
            summary.describe()
        );
        outln!(
            "  decode per frame: median {:.2} ms, p90 {:.2} ms, mean {:.2} ms",
            1e3 * d[0],
            1e3 * d[1],
            1e3 * total_decode / frames as f64
        );
        outln!(
            "  tracking per frame: median {:.2} ms, p90 {:.2} ms, mean {:.2} ms",
            1e3 * t[0],
            1e3 * t[1],
            1e3 * total_track / frames as f64
        );
        let s: Vec<String> = statuses.iter().map(|(k, v)| format!("{k} {v}")).collect();
        outln!("  status: {}", s.join(", "));
    }
    Ok(())
}

#[cfg(not(feature = "video"))]
pub fn run(video: &Path, _model: Option<&Path>, _json_out: bool) -> Result<()> {
    bail!(
        "{}: this drogue was built without video support (build it with the default features, or `--features video`)",
        video.display()
    )
}
