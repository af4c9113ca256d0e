//! Helpers shared by the unit tests.

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

use crate::config::ModelConfig;
use crate::fixed::{Format, Overflow, Rounding};
use crate::stages::aniso::AnisoOut;
use crate::stages::lod::LodOut;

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

/// A format for the property tests of the quantizers' fast paths: `int_bits`, `frac_bits`
/// (cut so that the two stay a valid format's at most 62), the rounding by index (truncate,
/// half-up, half-even) and wrap or saturate.
pub(crate) fn test_format(
    int_bits: u32,
    frac_bits: u32,
    signed: bool,
    rounding: usize,
    wrap: bool,
) -> Format {
    const MODES: [Rounding; 3] = [Rounding::Truncate, Rounding::HalfUp, Rounding::HalfEven];
    Format::new(int_bits, frac_bits.min(62 - int_bits.min(62)), signed)
        .with_rounding(MODES[rounding])
        .with_overflow(if wrap {
            Overflow::Wrap
        } else {
            Overflow::Saturate
        })
}

/// Footprints for the fetch tests, as (u, v, selection) in the model's raw formats: centres from
/// half a map before it to a map after (so that wrapping and clamping take part), the finer
/// level in 0..levels with any level weight at `lod_frac_bits`, 1 to 16 probes, and half steps
/// below 1/8 of the map.
pub(crate) fn footprint_cases(
    model: &ModelConfig,
    levels: u32,
    lod_frac_bits: u32,
) -> impl Strategy<Value = (i64, i64, AnisoOut<i64>)> {
    let uv = 2i64 << model.interp.uv.frac_bits;
    let step = 1i64 << model.filter.probe_step.frac_bits.saturating_sub(3);
    (
        -uv / 2..uv,
        -uv / 2..uv,
        0..levels,
        0i64..(1 << lod_frac_bits),
        1u32..=16,
        -step..step,
        -step..step,
    )
        .prop_map(|(u, v, level, frac, probes, h0, h1)| {
            let sel = AnisoOut {
                lod: LodOut {
                    lambda: 0,
                    level,
                    frac,
                },
                probes,
                half_step: [h0, h1],
            };
            (u, v, sel)
        })
}
