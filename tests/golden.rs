//! Golden-image regression: the committed references under tests/golden/ must match, and a
//! deliberately broken stage must make the check fail and name that stage.

use std::path::PathBuf;

use texsim::commands::golden::{check, check_with, CaseStatus, GoldenOptions};
use texsim_models::fixed::Rounding;

fn golden_dir() -> PathBuf {
    crate::common::repo().join("tests/golden")
}

fn options(out: &std::path::Path, cases: &[&str]) -> GoldenOptions {
    let mut o = GoldenOptions::new(golden_dir());
    o.out_dir = out.to_path_buf();
    o.cases = cases.iter().map(|s| s.to_string()).collect();
    o
}

#[test]
fn committed_references_match() {
    let out = tempfile::tempdir().unwrap();
    let start = std::time::Instant::now();
    let r = check(&options(out.path(), &[])).unwrap();
    let text = r.render();
    println!("{text}");
    assert!(r.cases.len() >= 6, "{text}");
    assert!(
        r.passed(),
        "golden check failed; if the change is deliberate run `cargo run -- golden bless` and commit tests/golden/\n{text}"
    );
    // Nothing is written when everything matches.
    assert_eq!(std::fs::read_dir(out.path()).unwrap().count(), 0);
    println!("golden check took {:.2} s", start.elapsed().as_secs_f64());
}

#[test]
fn a_changed_sampler_rounding_fails_and_names_the_sampler() {
    let out = tempfile::tempdir().unwrap();
    let case = "checker-plane-d3d11";
    let r = check_with(&options(out.path(), &[case]), &|_, m| {
        m.sampler.texel_coord.rounding = Rounding::Truncate;
    })
    .unwrap();
    let text = r.render();
    println!("{text}");
    assert!(!r.passed(), "{text}");
    let c = &r.cases[0];
    assert_eq!(c.status, CaseStatus::Fail, "{text}");
    assert_eq!(c.first_stage.as_deref(), Some("sampler"), "{text}");
    assert!(text.contains("first stage that moved: sampler"), "{text}");
    assert!(
        text.contains("image:") && text.contains("pixels differ"),
        "{text}"
    );
    // The evidence is written where the options say, not over the references.
    for f in [
        format!("{case}.png"),
        format!("{case}-diff.png"),
        format!("{case}.json"),
    ] {
        assert!(out.path().join(&f).exists(), "{f} missing\n{text}");
    }
}

#[test]
fn a_changed_output_rounding_fails_and_names_the_output_stage() {
    let out = tempfile::tempdir().unwrap();
    let r = check_with(
        &options(out.path(), &["puzzle-d3d11-footprint"]),
        &|_, m| {
            m.output.rounding = Rounding::Truncate;
        },
    )
    .unwrap();
    let text = r.render();
    println!("{text}");
    assert!(!r.passed(), "{text}");
    assert_eq!(r.cases[0].first_stage.as_deref(), Some("output"), "{text}");
    assert!(text.contains("first stage that moved: output"), "{text}");
}

#[test]
fn a_missing_reference_is_written_and_fails_asking_for_review() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("cases.toml"),
        format!(
            "[[case]]\nname = \"mini\"\ntrace = \"{}\"\nmodel = \"vulkan-core\"\n",
            crate::common::repo().join("traces/puzzle.trace").display()
        ),
    )
    .unwrap();
    let mut o = GoldenOptions::new(dir.path());
    o.out_dir = dir.path().join("out");
    let r = check(&o).unwrap();
    let text = r.render();
    assert_eq!(r.cases[0].status, CaseStatus::New, "{text}");
    assert!(!r.passed());
    assert!(text.contains("verify it and commit it"), "{text}");
    assert!(dir.path().join("mini.png").exists() && dir.path().join("mini.json").exists());
    // Now it passes.
    let r = check(&o).unwrap();
    assert!(r.passed(), "{}", r.render());
    // A stats key that moved is named with both values.
    let json = dir.path().join("mini.json");
    let t = std::fs::read_to_string(&json).unwrap();
    let t = t.replacen(
        "\"counters.setup.primitives\": 2",
        "\"counters.setup.primitives\": 3",
        1,
    );
    std::fs::write(&json, t).unwrap();
    let r = check(&o).unwrap();
    let text = r.render();
    assert!(!r.passed());
    assert!(text.contains("counters.setup.primitives 3 → 2"), "{text}");
}

#[test]
fn cli_golden_check_passes_and_bad_lists_are_errors() {
    let out = tempfile::tempdir().unwrap();
    let o = crate::common::texsim_command()
        .args(["golden", "check", "--case", "puzzle-d3d11-ext", "--dir"])
        .arg(golden_dir())
        .arg("--out")
        .arg(out.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("1 passed"), "{stdout}");
    let o = crate::common::texsim_command()
        .args(["golden", "check", "--case", "no-such-case", "--dir"])
        .arg(golden_dir())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-case"));
}
