//! `texsim vectors TRACE -m MODEL --stage STAGE[,…] -o DIR [--pixels X0,Y0,X1,Y1] [--max N]`:
//! per-stage test vectors for an RTL testbench (`docs/rtl.md`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use texsim_models::config::ModelConfig;
use texsim_pipeline::tap::{tapped_replay, Window, UNITS};
use texsim_pipeline::Stages;

use crate::atomic::Outputs;
use crate::commands::json_bytes;
use crate::replay::TraceJob;
use crate::vectors::{
    check_units, stage_files, Description, Recorder, StageSink, DESCRIPTION, MODEL_FILE,
};

pub struct VectorsOptions {
    pub trace: PathBuf,
    pub model: ModelConfig,
    pub stages: Vec<String>,
    pub out: PathBuf,
    pub pixels: Option<Window>,
    pub max: Option<u64>,
    /// Where else to look for the trace's texture files (`--texture-dir`).
    pub texture_dirs: Vec<PathBuf>,
}

/// Parse `X0,Y0,X1,Y1` (inclusive corners).
pub fn parse_window(s: &str) -> Result<Window> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| p.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--pixels {s}: expected X0,Y0,X1,Y1 (four unsigned integers)"))?;
    let [x0, y0, x1, y1] = v[..] else {
        anyhow::bail!("--pixels {s}: expected X0,Y0,X1,Y1 (four unsigned integers)");
    };
    if x0 > x1 || y0 > y1 {
        anyhow::bail!("--pixels {s}: X0 must be <= X1 and Y0 <= Y1");
    }
    Ok(Window { x0, y0, x1, y1 })
}

/// The unit names, as the pipeline spells them.
fn units(names: &[String]) -> Vec<&'static str> {
    names
        .iter()
        .filter_map(|n| UNITS.iter().find(|u| **u == n.as_str()).copied())
        .collect()
}

/// Write the vectors; all files or none.
pub fn vectors(opts: &VectorsOptions) -> Result<Description> {
    check_units(&opts.stages)?;
    if opts.max == Some(0) {
        anyhow::bail!("--max 0: at least one item per stage");
    }
    if opts.out.as_os_str() == "-" {
        anyhow::bail!("-o -: the vectors are a directory of files, not one stream");
    }
    let mut outs = Outputs::new();
    let units = units(&opts.stages);
    let mut ids = Vec::new();
    for unit in &units {
        let [i, o, at] = stage_files(&opts.out, unit);
        ids.push((
            *unit,
            outs.add("-o", &i, &[])?,
            outs.add("-o", &o, &[])?,
            outs.add("-o", &at, &[])?,
        ));
    }
    let desc_id = outs.add("-o", &opts.out.join(DESCRIPTION), &[])?;
    let model_id = outs.add("-o", &opts.out.join(MODEL_FILE), &[])?;
    let job = TraceJob::open_with(&opts.trace, &opts.texture_dirs)?;
    let h = &job.header;
    let stages = Stages::new(&opts.model, h.width, h.height).context("building the model")?;
    let mut sinks = Vec::new();
    for (unit, i, o, at) in ids {
        sinks.push(StageSink {
            unit,
            input: outs.stream(i)?,
            output: outs.stream(o)?,
            items: outs.stream(at)?,
        });
    }
    outs.write_bytes(model_id, opts.model.to_toml().as_bytes())?;
    let recorder = Recorder::new(&opts.model, sinks, opts.max);
    let mut run = tapped_replay(&stages, &job.scene, recorder, opts.pixels)?;
    job.run(run.as_mut())?;
    let (desc, files) = run
        .finish()
        .finish(&trace_name(&opts.trace), opts.pixels, opts.max)?;
    // The tables the units read and the testbench command files are known once a unit ran;
    // staged like every other file.
    for (name, text) in files {
        let id = outs.add("-o", &opts.out.join(name), &[])?;
        outs.write_bytes(id, text.as_bytes())?;
    }
    outs.write_bytes(desc_id, &json_bytes(&desc)?)?;
    outs.commit()?;
    Ok(desc)
}

fn trace_name(p: &Path) -> String {
    p.display().to_string()
}
