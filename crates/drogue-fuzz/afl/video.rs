//! `drogue_video::VideoReader` on each input AFL++ gives (an MP4 file or a raw H.264
//! stream): opened, described, up to 300 frames decoded in colour, summarised, as
//! `drogue track --data FILE` reads a video.
//!
//! ```text
//! cargo afl build --release --manifest-path crates/drogue-fuzz/afl/Cargo.toml
//! cargo afl fuzz -i crates/drogue-fuzz/corpus/video -o target/afl-video \
//!     crates/drogue-fuzz/afl/target/release/video
//! ```

fn main() {
    // The reader takes a path, as a user's file is read: one scratch file per process.
    let path = std::env::temp_dir().join(format!("drogue-afl-{}.mp4", std::process::id()));
    afl::fuzz!(|data: &[u8]| {
        if std::fs::write(&path, data).is_err() {
            return;
        }
        if let Ok(reader) = drogue_video::VideoReader::open(&path) {
            let _ = reader.info().describe();
            let mut reader = reader.with_colour(true);
            for frame in reader.by_ref().take(300) {
                let _ = frame.grey.dimensions();
            }
            let _ = reader.summary().describe();
        }
    });
}
