//! Helpers shared by the unit tests.

use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

/// A property-test runner with `cases` cases from a fixed seed: the same inputs on every run and
/// machine, and the seed printed so that a failure names it. One runner per `run`: a runner
/// counts the cases it passed across runs, so a second `run` on it checks no case at all.
pub(crate) fn seeded_runner(seed: u8, cases: u32) -> TestRunner {
    eprintln!("proptest seed: [{seed}; 32]");
    TestRunner::new_with_rng(
        Config {
            cases,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}
