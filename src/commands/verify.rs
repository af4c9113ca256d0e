//! `texsim verify IMAGE --trace TRACE -m MODEL [--per-stage DIR] [--bounds exact|spec]`: checks
//! an image made by another implementation of the model against the model (`docs/rtl.md`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use texsim_models::config::ModelConfig;
use texsim_pipeline::tap::{tapped_replay, Window};
use texsim_pipeline::{fixed_replay, float_replay, Frame, Stages};

use crate::replay::TraceJob;
use crate::vectors::{Checker, StageCheck};

/// What an image is checked against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bounds {
    /// The model's image, bit for bit.
    Exact,
    /// The precision the API specifications allow (`docs/rtl.md`, "Spec bounds").
    Spec,
}

pub struct VerifyOptions {
    pub image: PathBuf,
    pub trace: PathBuf,
    pub model: ModelConfig,
    pub per_stage: Option<PathBuf>,
    pub pixels: Option<Window>,
    pub max: Option<u64>,
    pub bounds: Bounds,
    /// Where else to look for the trace's texture files (`--texture-dir`).
    pub texture_dirs: Vec<PathBuf>,
}

/// A pixel where the image and the model differ.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PixelDiff {
    pub x: u32,
    pub y: u32,
    pub image: [u8; 4],
    /// The model's pixel, or (spec bounds) the accepted range's low and high ends.
    pub model: [u8; 4],
    pub high: Option<[u8; 4]>,
}

pub struct Verdict {
    pub pixels: u64,
    pub differing: u64,
    /// The first differing pixels, in scanline order (up to ten).
    pub first: Vec<PixelDiff>,
    pub stages: Option<Vec<StageCheck>>,
}

impl Verdict {
    pub fn passed(&self) -> bool {
        self.differing == 0
            && self.stages.as_ref().is_none_or(|s| {
                s.iter()
                    .all(|c| c.mismatches == 0 && c.missing == 0 && !c.extra)
            })
    }
}

/// How many differing pixels the verdict names.
const NAMED: usize = 10;

fn load_image(opts: &VerifyOptions, width: u32, height: u32) -> Result<Vec<u8>> {
    let img = crate::images::decode_image_file(&opts.image, |w, h| {
        if (w, h) != (width, height) {
            anyhow::bail!("the image is {w}x{h}, the trace's frame {width}x{height}");
        }
        Ok(())
    })
    .with_context(|| format!("cannot read image {}", opts.image.display()))?;
    Ok(img.to_rgba8().into_raw())
}

fn image_of(job: &TraceJob, stages: &Stages, reference: bool) -> Result<Frame> {
    let mut p = if reference {
        float_replay(stages, &job.scene)?
    } else {
        fixed_replay(stages, &job.scene)?
    };
    job.run(p.as_mut())?;
    Ok(p.finish().frame)
}

/// The accepted range per pixel channel: exactly the model's, or (spec) the range the spec's
/// precision allows.
fn accepted(job: &TraceJob, model: &ModelConfig, bounds: Bounds) -> Result<(Vec<u8>, Vec<u8>)> {
    let h = &job.header;
    let build = |m: &ModelConfig| Stages::new(m, h.width, h.height).context("building the model");
    let own = image_of(job, &build(model)?, false)?.bytes();
    if bounds == Bounds::Exact {
        return Ok((own.clone(), own));
    }
    let (mut lo, mut hi) = (own.clone(), own);
    let mut widen = |f: &Frame| {
        for (i, v) in f.bytes().into_iter().enumerate() {
            lo[i] = lo[i].min(v);
            hi[i] = hi[i].max(v);
        }
    };
    widen(&image_of(job, &build(model)?, true)?);
    for rounding in ["truncate", "half-up", "half-even"] {
        let m = model.with_overrides(&spec_minimum(rounding))?;
        widen(&image_of(job, &build(&m)?, false)?);
    }
    // One level for the conversion to the 8-bit output.
    for i in 0..lo.len() {
        lo[i] = lo[i].saturating_sub(SPEC_OUTPUT_LEVELS);
        hi[i] = hi[i].saturating_add(SPEC_OUTPUT_LEVELS);
    }
    Ok((lo, hi))
}

/// Vulkan's minimum filtering precisions (`subTexelPrecisionBits` and `mipmapPrecisionBits`
/// at least 4; D3D11 asks for more, so an image within Vulkan's is what both allow at least),
/// with the rounding `rounding` at both.
fn spec_minimum(rounding: &str) -> Vec<String> {
    vec![
        format!("sampler.texel_coord.frac_bits={SPEC_SUBTEXEL_BITS}"),
        format!("sampler.texel_coord.rounding=\"{rounding}\""),
        format!("lod.lambda.frac_bits={SPEC_MIPMAP_BITS}"),
        format!("lod.lambda.rounding=\"{rounding}\""),
    ]
}

/// Vulkan's minimum `subTexelPrecisionBits`.
pub const SPEC_SUBTEXEL_BITS: u32 = 4;
/// Vulkan's minimum `mipmapPrecisionBits`.
pub const SPEC_MIPMAP_BITS: u32 = 4;
/// Levels allowed for the conversion to UNORM8 on top of the filtering range.
pub const SPEC_OUTPUT_LEVELS: u8 = 1;

pub fn verify(opts: &VerifyOptions) -> Result<Verdict> {
    let job = TraceJob::open_with(&opts.trace, &opts.texture_dirs)?;
    let (w, h) = (job.header.width, job.header.height);
    let image = load_image(opts, w, h)?;
    let (lo, hi) = accepted(&job, &opts.model, opts.bounds)?;
    let mut differing = 0;
    let mut first = Vec::new();
    for (p, px) in image.chunks_exact(4).enumerate() {
        let range = p * 4..p * 4 + 4;
        let out = px
            .iter()
            .zip(&lo[range.clone()])
            .zip(&hi[range.clone()])
            .any(|((v, l), h)| v < l || v > h);
        if !out {
            continue;
        }
        differing += 1;
        if first.len() < NAMED {
            let at = |b: &[u8]| -> [u8; 4] { b[range.clone()].try_into().expect("four channels") };
            first.push(PixelDiff {
                x: p as u32 % w,
                y: p as u32 / w,
                image: px.try_into().expect("four channels"),
                model: at(&lo),
                high: (opts.bounds == Bounds::Spec).then(|| at(&hi)),
            });
        }
    }
    let stages = match &opts.per_stage {
        None => None,
        Some(dir) => {
            let h = &job.header;
            let st = Stages::new(&opts.model, h.width, h.height).context("building the model")?;
            let (pixels, max) = selection(opts, dir)?;
            let checker = Checker::new(&opts.model, dir, max)?;
            let mut run = tapped_replay(&st, &job.scene, checker, pixels)?;
            job.run(run.as_mut())?;
            Some(run.finish().finish()?)
        }
    };
    Ok(Verdict {
        pixels: w as u64 * h as u64,
        differing,
        first,
        stages,
    })
}

/// The window and the item cap of the dumps: as given, or else as the `vectors.json` beside
/// them says (dumps made by `texsim vectors`, or by a testbench that copied its description).
fn selection(opts: &VerifyOptions, dir: &std::path::Path) -> Result<(Option<Window>, Option<u64>)> {
    let path = dir.join(crate::vectors::DESCRIPTION);
    if opts.pixels.is_some() || opts.max.is_some() || !path.is_file() {
        return Ok((opts.pixels, opts.max));
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let desc: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    let pixels = match desc["pixels"].as_array() {
        Some(p) => {
            let v: Vec<u32> = p
                .iter()
                .filter_map(|x| x.as_u64().and_then(|x| u32::try_from(x).ok()))
                .collect();
            let [x0, y0, x1, y1] = v[..] else {
                anyhow::bail!("{}: `pixels` is not four pixel coordinates", path.display());
            };
            Some(Window { x0, y0, x1, y1 })
        }
        None => None,
    };
    Ok((pixels, desc["max_items"].as_u64()))
}

/// The verdict as text.
pub fn render(v: &Verdict, bounds: Bounds) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let what = match bounds {
        Bounds::Exact => "bit for bit",
        Bounds::Spec => "within the spec's precision",
    };
    if v.differing == 0 {
        let _ = writeln!(s, "image: all {} pixels match the model {what}", v.pixels);
    } else {
        let _ = writeln!(
            s,
            "image: {} of {} pixels differ from the model ({what}); the first:",
            v.differing, v.pixels
        );
        for d in &v.first {
            let _ = match d.high {
                None => writeln!(
                    s,
                    "  pixel ({}, {}): image {:?}, model {:?}",
                    d.x, d.y, d.image, d.model
                ),
                Some(hi) => writeln!(
                    s,
                    "  pixel ({}, {}): image {:?}, accepted {:?} ..= {:?}",
                    d.x, d.y, d.image, d.model, hi
                ),
            };
        }
    }
    let Some(stages) = &v.stages else {
        return s;
    };
    for c in stages {
        let mut line = format!(
            "stage {:<10} {:>8} items, {} differ",
            c.stage, c.items, c.mismatches
        );
        if c.missing > 0 {
            let _ = write!(line, "; the dumps end {} items early", c.missing);
        }
        if c.extra {
            line.push_str("; the dumps hold more items than the model made");
        }
        let _ = writeln!(s, "{line}");
    }
    match Checker::first_difference(stages) {
        None => {
            let _ = writeln!(
                s,
                "per stage: every dumped output matches the model's kernel on the dumped input"
            );
        }
        Some(m) => {
            let _ = writeln!(
                s,
                "first stage that differs: {} (line {}, {}){}",
                m.stage,
                m.line,
                m.at,
                if m.input_differs {
                    "; its dumped input also differs from the model's own"
                } else {
                    ""
                }
            );
            let _ = writeln!(s, "  input:");
            for f in &m.input {
                let _ = writeln!(s, "    {f}");
            }
            let _ = writeln!(s, "  output (dumped | model):");
            for (d, o) in m.dumped.iter().zip(&m.model) {
                let mark = if d == o { " " } else { "*" };
                let _ = writeln!(s, "  {mark} {d} | {o}");
            }
        }
    }
    s
}
