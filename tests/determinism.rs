//! The same trace and model give the same image and stats bytes on every run and for every
//! thread count (replay runs trace chunks in parallel; in timing mode the cycle model replays
//! the chunks' logged work in trace order, `pipeline/src/timing/deferred.rs`).

/// Replay through the CLI with `threads` threads; returns (PNG bytes, stats JSON without the
/// wall time).
fn replay(threads: usize, trace: &str, extra: &[&str], dir: &std::path::Path) -> (Vec<u8>, String) {
    let png = dir.join(format!("{threads}.png"));
    let stats = dir.join(format!("{threads}.json"));
    let out = crate::common::texsim_command()
        .args([
            "--threads",
            &threads.to_string(),
            "replay",
            crate::common::repo().join(trace).to_str().unwrap(),
            "-o",
            png.to_str().unwrap(),
            "--stats",
            stats.to_str().unwrap(),
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("wall_seconds");
    (std::fs::read(&png).unwrap(), json.to_string())
}

#[test]
fn same_bytes_for_1_2_and_8_threads_and_repeated_runs() {
    let dir = tempfile::tempdir().unwrap();
    for (trace, extra) in [
        ("traces/rotated-plane.trace", vec!["--no-timing"]),
        // 7 775 shaded primitives: their setup runs in parallel too.
        ("traces/earth.trace", vec!["--no-timing"]),
        (
            "traces/checker-plane.trace",
            vec!["--no-timing", "--filter", "footprint", "--max-probes", "16"],
        ),
        (
            "traces/puzzle.trace",
            vec!["--filter", "ext", "--max-probes", "16"],
        ), // timing mode
        // Timing mode with every effect unit, an L2, two texture units and banked L1s: the
        // cycle model's queues, arbiter and banks see the same calls on every thread count.
        (
            "traces/moon-lake.trace",
            vec![
                "--filter",
                "footprint",
                "--max-probes",
                "16",
                "--set",
                "timing.l2={ size_bytes = 131072, ways = 8, latency_cycles = 40 }",
                "--set",
                "timing.units=2",
                "--set",
                "timing.l1.banks=4",
            ],
        ),
    ] {
        let reference = replay(1, trace, &extra, dir.path());
        for threads in [2, 8, 1] {
            let got = replay(threads, trace, &extra, dir.path());
            assert!(
                got.0 == reference.0,
                "{trace} {extra:?}: image differs with {threads} threads"
            );
            assert_eq!(
                got.1, reference.1,
                "{trace} {extra:?}: stats differ with {threads} threads"
            );
        }
    }
}
