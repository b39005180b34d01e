//! Calls into the `mp4` crate that may panic on a damaged file, caught without the panic's
//! message reaching the user's terminal (the reader reports the damage itself).

use std::cell::Cell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Once;

thread_local! {
    /// Whether this thread is inside [`catch_quietly`].
    static QUIET: Cell<bool> = const { Cell::new(false) };
}

static HOOK: Once = Once::new();

/// Runs `work`, catching a panic; while it runs, this thread's panics are not printed.
/// The process's panic hook is wrapped once (the hook that was there runs for every other
/// panic, on every other thread, as before).
pub(crate) fn catch_quietly<T>(work: impl FnOnce() -> T) -> std::thread::Result<T> {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let outer = QUIET.with(|q| q.replace(true));
    let result = catch_unwind(AssertUnwindSafe(work));
    QUIET.with(|q| q.set(outer));
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_caught_panic_is_an_error_and_the_flag_is_restored() {
        let caught = catch_quietly(|| -> u32 { panic!("damaged") });
        assert!(caught.is_err());
        assert_eq!(catch_quietly(|| 7).ok(), Some(7));
        assert!(!QUIET.with(Cell::get), "outside, panics print again");
    }
}
