//! Every input of the committed corpus (the seeds and every finding of the campaigns, each
//! fixed since) runs through its target without a panic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use drogue_fuzz::{Scratch, Target, corpus, run};

#[test]
fn the_corpus_replays_without_a_panic() {
    let scratch = Scratch::new().unwrap();
    let mut replayed = 0;
    for target in Target::ALL {
        let inputs = corpus(target);
        assert!(!inputs.is_empty(), "no seed for {}", target.name());
        for (path, bytes) in inputs {
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run(target, &bytes, &scratch).unwrap();
            }));
            assert!(
                outcome.is_ok(),
                "{} panics on {}",
                target.name(),
                path.display()
            );
            replayed += 1;
        }
    }
    assert!(replayed >= Target::ALL.len());
}
