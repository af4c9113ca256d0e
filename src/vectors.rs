//! Per-stage test vectors (`docs/rtl.md`): the [`Recorder`] writes, for each chosen stage, its
//! fixed input words, its expected output words and where each item came from, as the tapped
//! fixed model (`texsim_pipeline::tap`) calls the stage's kernel; the [`Checker`] reads such
//! files back (the model's own, or another implementation's dumps), re-evaluates the stage's
//! kernel on each decoded input and compares the output word.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Lines, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;
use texsim_models::config::ModelConfig;
use texsim_models::signals::Saturations;
use texsim_models::stages::sampler::NoReads;
use texsim_models::stages::words::{Layout, WordError};
use texsim_models::stages::{Fx, Io, Rom, Scratch, Stage};
use texsim_pipeline::tap::{Place, Tap, Window, UNITS};

use crate::testbench::{command_file, has_verilog_unit, StageBench};

/// The files of a stage in a vectors directory.
pub fn stage_files(dir: &Path, unit: &str) -> [PathBuf; 3] {
    [
        dir.join(format!("{unit}.in.hex")),
        dir.join(format!("{unit}.out.hex")),
        dir.join(format!("{unit}.items.txt")),
    ]
}

/// The description file's name in a vectors directory.
pub const DESCRIPTION: &str = "vectors.json";
/// The resolved model's file name in a vectors directory.
pub const MODEL_FILE: &str = "model.toml";

/// Check a `--stage` list: known units, each once.
pub fn check_units(units: &[String]) -> Result<()> {
    for (i, u) in units.iter().enumerate() {
        if !UNITS.contains(&u.as_str()) {
            anyhow::bail!("--stage {u}: no such stage (stages: {})", UNITS.join(", "));
        }
        if units[..i].contains(u) {
            anyhow::bail!("--stage {u}: named twice");
        }
    }
    if units.is_empty() {
        anyhow::bail!("--stage: name at least one stage ({})", UNITS.join(", "));
    }
    Ok(())
}

/// A stage's input and output layouts.
#[derive(Clone, Debug, Serialize)]
pub struct StageLayouts {
    pub input: Layout,
    pub output: Layout,
}

impl StageLayouts {
    pub fn of<S: Stage>(s: &S, model: &ModelConfig) -> Result<Self, WordError> {
        Ok(StageLayouts {
            input: Layout::of(model, |f| s.input_fields(&mut Default::default(), f))?,
            output: Layout::of(model, |f| s.output_fields(&mut Default::default(), f))?,
        })
    }

    fn encode_input<S: Stage>(&self, s: &S, x: &Fx<S::In>, line: &mut String) -> Result<()> {
        let mut x = *x;
        self.input
            .encode(line, |f| s.input_fields(&mut x, f))
            .with_context(|| format!("stage {}: an input word", S::UNIT))
    }

    fn encode_output<S: Stage>(&self, s: &S, y: &Fx<S::Out>, line: &mut String) -> Result<()> {
        let mut y = *y;
        self.output
            .encode(line, |f| s.output_fields(&mut y, f))
            .with_context(|| format!("stage {}: an output word", S::UNIT))
    }
}

/// One line of an items file: `primitive quad_x quad_y pixel`, `-` where the stage works on a
/// whole primitive or quad.
fn place_line(at: &Place) -> String {
    let quad = at
        .quad
        .map_or("- -".to_string(), |(x, y)| format!("{x} {y}"));
    let pixel = at.pixel.map_or("-".to_string(), |k| k.to_string());
    format!("{} {quad} {pixel}\n", at.primitive)
}

/// A table the stage's unit reads (`Stage::roms`), written beside its vectors: one entry a
/// line, `$readmemh` layout, ⌈width/4⌉ hexadecimal digits.
#[derive(Debug, Serialize)]
pub struct RomDescription {
    pub name: &'static str,
    pub file: String,
    pub entries: usize,
    pub width: u32,
    pub frac_bits: u32,
}

/// A ROM's file name in a vectors directory.
pub fn rom_file(unit: &str, rom: &Rom) -> String {
    format!("{unit}.{}.hex", rom.name)
}

/// A ROM's file contents.
pub fn rom_text(rom: &Rom) -> String {
    let digits = rom.width.div_ceil(4) as usize;
    rom.entries
        .iter()
        .map(|e| format!("{e:0digits$x}\n"))
        .collect()
}

/// The description of one stage's vectors.
#[derive(Debug, Serialize)]
pub struct StageDescription {
    pub stage: &'static str,
    /// `primitive`, `quad` or `fragment`.
    pub per: &'static str,
    pub items: u64,
    pub input_file: String,
    pub output_file: String,
    pub items_file: String,
    pub input: Layout,
    pub output: Layout,
    /// The tables the unit reads, if any (an sRGB target's encoder thresholds).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub roms: Vec<RomDescription>,
    /// The context a testbench holds as its state (a texture's size), when every item had
    /// the same.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub context: Option<BTreeMap<&'static str, u64>>,
    /// The items had different contexts (several textures).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub context_varies: bool,
    /// The Icarus Verilog command file of the stage's unit in `rtl/` (`crate::testbench`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub testbench: Option<String>,
    /// Why a stage with a Verilog unit has no command file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub testbench_missing: Option<String>,
}

/// The description file of a vectors directory.
#[derive(Debug, Serialize)]
pub struct Description {
    pub trace: String,
    pub model: String,
    pub model_file: &'static str,
    /// X0, Y0, X1, Y1 of the quads evaluated, if not all.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixels: Option<[u32; 4]>,
    pub max_items: Option<u64>,
    pub stages: Vec<StageDescription>,
}

/// Where a recorded stage's lines go.
pub struct StageSink {
    pub unit: &'static str,
    pub input: File,
    pub output: File,
    pub items: File,
}

struct Recording {
    unit: &'static str,
    count: u64,
    per: &'static str,
    layouts: Option<StageLayouts>,
    roms: Vec<Rom>,
    /// The first item's context, as the stage lists it.
    context: Option<Vec<(&'static str, u64)>>,
    context_varies: bool,
    files: [BufWriter<File>; 3],
}

/// The tap that writes test vectors.
pub struct Recorder<'m> {
    model: &'m ModelConfig,
    max: u64,
    stages: Vec<Recording>,
    line: String,
    error: Option<anyhow::Error>,
}

impl<'m> Recorder<'m> {
    /// `max`: items per stage at most.
    pub fn new(model: &'m ModelConfig, sinks: Vec<StageSink>, max: Option<u64>) -> Self {
        let stages = sinks
            .into_iter()
            .map(|s| Recording {
                unit: s.unit,
                count: 0,
                per: "",
                layouts: None,
                roms: Vec::new(),
                context: None,
                context_varies: false,
                files: [s.input, s.output, s.items].map(BufWriter::new),
            })
            .collect();
        Recorder {
            model,
            max: max.unwrap_or(u64::MAX),
            stages,
            line: String::new(),
            error: None,
        }
    }

    fn record<S: Stage>(
        &mut self,
        i: usize,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<S::In>,
        y: &Fx<S::Out>,
        at: Place,
    ) -> Result<()> {
        let r = &mut self.stages[i];
        if r.layouts.is_none() {
            r.layouts = Some(
                StageLayouts::of(s, self.model).with_context(|| format!("stage {}", S::UNIT))?,
            );
            r.per = at.per();
            r.roms = s.roms();
        }
        let context = s.context(ctx);
        if !context.is_empty() {
            match &r.context {
                None => r.context = Some(context),
                Some(c) => r.context_varies |= *c != context,
            }
        }
        let layouts = r.layouts.as_ref().expect("set above");
        let line = &mut self.line;
        line.clear();
        layouts.encode_input(s, x, line)?;
        line.push('\n');
        r.files[0].write_all(line.as_bytes())?;
        line.clear();
        layouts.encode_output(s, y, line)?;
        line.push('\n');
        r.files[1].write_all(line.as_bytes())?;
        r.files[2].write_all(place_line(&at).as_bytes())?;
        r.count += 1;
        Ok(())
    }

    /// Flush the files and describe what was written, with the files still to write (name in
    /// the directory, contents): the ROMs and the testbench command files. A stage without
    /// items is an error.
    pub fn finish(
        self,
        trace: &str,
        pixels: Option<Window>,
        max: Option<u64>,
    ) -> Result<(Description, Vec<(String, String)>)> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let mut stages = Vec::new();
        let mut files = Vec::new();
        for mut r in self.stages {
            for f in &mut r.files {
                f.flush()?;
            }
            let Some(layouts) = r.layouts else {
                anyhow::bail!(
                    "stage `{}` was not run for any item: the model's filter, the scene's effects or the pixel window leave it out",
                    r.unit
                );
            };
            let [input_file, output_file, items_file] =
                stage_files(Path::new(""), r.unit).map(|p| p.display().to_string());
            let context: Option<BTreeMap<_, _>> = r
                .context
                .filter(|_| !r.context_varies)
                .map(|c| c.into_iter().collect());
            let (mut testbench, mut testbench_missing) = (None, None);
            if has_verilog_unit(r.unit) {
                let bench = StageBench {
                    unit: r.unit,
                    input: &layouts.input,
                    output: &layouts.output,
                    items: r.count,
                    roms: r
                        .roms
                        .iter()
                        .map(|rom| (rom.name, (rom_file(r.unit, rom), rom.frac_bits)))
                        .collect(),
                    context: context.as_ref(),
                };
                match command_file(&bench, self.model) {
                    Ok(text) => {
                        let name = format!("{}.iverilog", r.unit);
                        files.push((name.clone(), text));
                        testbench = Some(name);
                    }
                    Err(e) => testbench_missing = Some(format!("{e:#}")),
                }
            }
            stages.push(StageDescription {
                stage: r.unit,
                per: r.per,
                items: r.count,
                input_file,
                output_file,
                items_file,
                input: layouts.input,
                output: layouts.output,
                roms: r
                    .roms
                    .iter()
                    .map(|rom| RomDescription {
                        name: rom.name,
                        file: rom_file(r.unit, rom),
                        entries: rom.entries.len(),
                        width: rom.width,
                        frac_bits: rom.frac_bits,
                    })
                    .collect(),
                context,
                context_varies: r.context_varies,
                testbench,
                testbench_missing,
            });
            files.extend(
                r.roms
                    .iter()
                    .map(|rom| (rom_file(r.unit, rom), rom_text(rom))),
            );
        }
        let description = Description {
            trace: trace.to_string(),
            model: self.model.name.clone(),
            model_file: MODEL_FILE,
            pixels: pixels.map(|w| [w.x0, w.y0, w.x1, w.y1]),
            max_items: max,
            stages,
        };
        Ok((description, files))
    }
}

impl Tap for Recorder<'_> {
    fn wants(&self, unit: &str) -> bool {
        self.error.is_none()
            && self
                .stages
                .iter()
                .any(|r| r.unit == unit && r.count < self.max)
    }

    fn done(&self) -> bool {
        self.error.is_some() || self.stages.iter().all(|r| r.count >= self.max)
    }

    fn observe<S: Stage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<S::In>,
        y: &Fx<S::Out>,
        at: Place,
    ) {
        let Some(i) = self.stages.iter().position(|r| r.unit == S::UNIT) else {
            return;
        };
        if let Err(e) = self.record(i, s, ctx, x, y, at) {
            self.error = Some(e);
        }
    }
}

/// The first item at which a stage's dumped output differs from its kernel's output on the
/// dumped input.
#[derive(Clone, Debug)]
pub struct Mismatch {
    pub stage: &'static str,
    /// The item's line number (from 1) in the stage's files.
    pub line: u64,
    pub at: Place,
    /// When it was seen, in the model's order of stage calls (the earliest is the first stage
    /// that differs).
    pub order: u64,
    /// The dumped input, decoded.
    pub input: Vec<String>,
    /// The dumped output and the model's output, decoded.
    pub dumped: Vec<String>,
    pub model: Vec<String>,
    /// Whether the dumped input also differs from the model's own input there (a difference
    /// that came from an earlier stage).
    pub input_differs: bool,
}

/// A stage's check against its dumps.
#[derive(Debug)]
pub struct StageCheck {
    pub stage: &'static str,
    /// Items the model made and the dumps held.
    pub items: u64,
    /// Items whose output differed.
    pub mismatches: u64,
    /// Items the model made beyond the end of the dumps.
    pub missing: u64,
    /// Whether the dumps hold more items than the model made.
    pub extra: bool,
    pub first: Option<Mismatch>,
    layouts: Option<StageLayouts>,
    lines: Option<[Lines<BufReader<File>>; 2]>,
    paths: [PathBuf; 2],
}

/// The tap that re-evaluates stages on dumped inputs and compares the dumped outputs.
pub struct Checker<'m> {
    model: &'m ModelConfig,
    max: u64,
    pub stages: Vec<StageCheck>,
    calls: u64,
    sat: Saturations,
    scratch: Scratch,
    line: String,
    error: Option<anyhow::Error>,
}

impl<'m> Checker<'m> {
    /// Check the stages whose input and output dumps are in `dir` (`max`: as the vectors were
    /// made with).
    pub fn new(model: &'m ModelConfig, dir: &Path, max: Option<u64>) -> Result<Self> {
        let mut stages = Vec::new();
        for unit in UNITS {
            let [input, output, _] = stage_files(dir, unit);
            if !(input.exists() && output.exists()) {
                continue;
            }
            let open = |p: &Path| -> Result<Lines<BufReader<File>>> {
                crate::limits::check_regular(p)?;
                let f = File::open(p).with_context(|| format!("cannot read {}", p.display()))?;
                Ok(BufReader::new(f).lines())
            };
            let lines = [open(&input)?, open(&output)?];
            stages.push(StageCheck {
                stage: unit,
                items: 0,
                mismatches: 0,
                missing: 0,
                extra: false,
                first: None,
                layouts: None,
                lines: Some(lines),
                paths: [input, output],
            });
        }
        if stages.is_empty() {
            anyhow::bail!(
                "--per-stage {}: no stage's dumps (STAGE.in.hex and STAGE.out.hex) are there",
                dir.display()
            );
        }
        Ok(Checker {
            model,
            max: max.unwrap_or(u64::MAX),
            stages,
            calls: 0,
            sat: Saturations::default(),
            scratch: Scratch::default(),
            line: String::new(),
            error: None,
        })
    }

    /// The checks, after the run: whether each dump also ended with the model's items.
    pub fn finish(mut self) -> Result<Vec<StageCheck>> {
        if let Some(e) = self.error {
            return Err(e);
        }
        for c in &mut self.stages {
            if let Some([input, _]) = &mut c.lines {
                c.extra = input.next().is_some();
            }
        }
        Ok(self.stages)
    }

    /// The stage that differs first, in the model's order of stage calls.
    pub fn first_difference(checks: &[StageCheck]) -> Option<&Mismatch> {
        checks
            .iter()
            .filter_map(|c| c.first.as_ref())
            .min_by_key(|m| m.order)
    }

    fn check<S: Stage>(
        &mut self,
        i: usize,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<S::In>,
        at: Place,
    ) -> Result<()> {
        let c = &mut self.stages[i];
        if c.layouts.is_none() {
            c.layouts = Some(
                StageLayouts::of(s, self.model).with_context(|| format!("stage {}", S::UNIT))?,
            );
        }
        let layouts = c.layouts.as_ref().expect("set above");
        let Some(lines) = &mut c.lines else {
            c.missing += 1;
            return Ok(());
        };
        let (in_line, out_line) = match (lines[0].next(), lines[1].next()) {
            (Some(a), Some(b)) => (a?, b?),
            _ => {
                c.lines = None;
                c.missing += 1;
                return Ok(());
            }
        };
        c.items += 1;
        let line_no = c.items;
        let at_line = |p: &Path| format!("{} line {line_no}", p.display());
        let in_bits = layouts
            .input
            .parse(&in_line)
            .with_context(|| at_line(&c.paths[0]))?;
        let out_bits = layouts
            .output
            .parse(&out_line)
            .with_context(|| at_line(&c.paths[1]))?;
        // The stage's kernel on the dumped input.
        let mut x_dumped: Fx<S::In> = Default::default();
        layouts
            .input
            .decode(&in_bits, |f| s.input_fields(&mut x_dumped, f))
            .with_context(|| at_line(&c.paths[0]))?;
        let mut io = Io {
            sat: &mut self.sat,
            work: &mut NoReads,
            scratch: &mut self.scratch,
        };
        let y_model = s.fixed(ctx, &x_dumped, &mut io);
        let line = &mut self.line;
        line.clear();
        layouts.encode_output(s, &y_model, line)?;
        if line.as_str() == out_line.trim().to_ascii_lowercase() {
            return Ok(());
        }
        c.mismatches += 1;
        if c.first.is_none() {
            let model_bits = layouts.output.parse(line)?;
            line.clear();
            layouts.encode_input(s, x, line)?;
            let input_differs = line.as_str() != in_line.trim().to_ascii_lowercase();
            c.first = Some(Mismatch {
                stage: S::UNIT,
                line: line_no,
                at,
                order: self.calls,
                input: layouts.input.describe(&in_bits),
                dumped: layouts.output.describe(&out_bits),
                model: layouts.output.describe(&model_bits),
                input_differs,
            });
        }
        Ok(())
    }
}

impl Tap for Checker<'_> {
    fn wants(&self, unit: &str) -> bool {
        self.error.is_none()
            && self
                .stages
                .iter()
                .any(|c| c.stage == unit && c.items + c.missing < self.max)
    }

    fn done(&self) -> bool {
        self.error.is_some() || self.stages.iter().all(|c| c.items + c.missing >= self.max)
    }

    fn observe<S: Stage>(
        &mut self,
        s: &S,
        ctx: S::Ctx<'_>,
        x: &Fx<S::In>,
        y: &Fx<S::Out>,
        at: Place,
    ) {
        let Some(i) = self.stages.iter().position(|c| c.stage == S::UNIT) else {
            return;
        };
        self.calls += 1;
        // The model's own output `y` flows on; the dumped output is judged on the dumped input.
        let _ = y;
        if let Err(e) = self.check(i, s, ctx, x, at) {
            self.error = Some(e);
        }
    }
}
