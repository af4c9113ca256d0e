//! The testbench parameters of the stages that have a Verilog unit in `rtl/` (`docs/rtl.md`):
//! what `rtl/tb/tb_unit.v` needs to run the unit on a stage's vectors, from the vectors' word
//! layouts, the resolved model, the ROM files and the recorded context, written as an Icarus
//! Verilog command file (`STAGE.iverilog`: `+define+` and `+parameter+` lines, read with
//! `iverilog -c`). One place maps the model to the units' parameters, so a testbench is run with
//! `iverilog -g2005 -s tb -I rtl -c DIR/STAGE.iverilog -o sim rtl/*.v rtl/tb/tb_unit.v`. The
//! ROM files are named relative to the vectors directory (the simulation runs there), so the
//! directory can be moved or handed on whole.

use std::collections::BTreeMap;

use anyhow::{bail, Context, Result};
use texsim_models::config::{FilterKind, MinorAxis, ModelConfig};
use texsim_models::fixed::{grid_of_f64, Format, Overflow, Rounding};
use texsim_models::stages::output::OutputEncoding;
use texsim_models::stages::words::{Field, Layout};

/// What a command file is made from: one stage's recorded description.
pub struct StageBench<'a> {
    pub unit: &'a str,
    pub input: &'a Layout,
    pub output: &'a Layout,
    pub items: u64,
    /// ROM name → its file name in the vectors directory and its entries' fraction bits.
    pub roms: BTreeMap<&'a str, (String, u32)>,
    /// The context every item shared (`None`: it varied, or the stage records none).
    pub context: Option<&'a BTreeMap<&'static str, u64>>,
}

/// Whether a unit has a Verilog model in `rtl/`.
pub fn has_verilog_unit(unit: &str) -> bool {
    matches!(unit, "output" | "display" | "lod" | "aniso")
}

/// The rounding's code in the Verilog units.
fn rounding_code(r: Rounding) -> u32 {
    match r {
        Rounding::Truncate => 0,
        Rounding::HalfUp => 1,
        Rounding::HalfEven => 2,
    }
}

fn field<'l>(layout: &'l Layout, name: &str) -> Result<&'l Field> {
    layout
        .fields
        .iter()
        .find(|f| f.name == name)
        .with_context(|| format!("the word has no field `{name}`"))
}

/// A Verilog string literal of a path.
fn string(path: &str) -> Result<String> {
    if path.contains('"') || path.contains('\\') {
        bail!("the path {path} holds a quote or a backslash, which a Verilog string cannot");
    }
    Ok(format!("\"{path}\""))
}

fn saturating(formats: &[(&str, &Format)]) -> Result<()> {
    for (key, f) in formats {
        if f.overflow != Overflow::Saturate {
            bail!("{key} wraps on overflow; the Verilog units model saturating formats");
        }
    }
    Ok(())
}

/// The unit's testbench parameters, by name.
pub fn parameters(b: &StageBench, model: &ModelConfig) -> Result<Vec<(&'static str, String)>> {
    let mut p: Vec<(&'static str, String)> = vec![
        ("IN_W", b.input.width.to_string()),
        ("OUT_W", b.output.width.to_string()),
        ("N", b.items.to_string()),
    ];
    match b.unit {
        "output" | "display" => {
            let channel = b.input.fields.first().context("the word has no fields")?;
            let srgb = model.output.encoding == OutputEncoding::Srgb;
            p.extend([
                ("CH_W", channel.width.to_string()),
                ("F", channel.frac_bits.unwrap_or(0).to_string()),
                ("SIGNED", (channel.signed as u32).to_string()),
                ("ROUNDING", rounding_code(model.output.rounding).to_string()),
                ("ENCODING", (srgb as u32).to_string()),
            ]);
            if srgb {
                let (file, frac_bits) = b.roms.get("srgb").context("no sRGB ROM")?;
                p.push(("SRGB_F", frac_bits.to_string()));
                p.push(("SRGB_TABLE", string(file)?));
            }
        }
        "lod" | "aniso" => {
            let lod = &model.lod;
            saturating(&[
                ("lod.deriv_texels", &lod.deriv_texels),
                ("lod.deriv_sq", &lod.deriv_sq),
                ("lod.lambda", &lod.lambda),
            ])?;
            let ctx = b.context.context(
                "the items read textures of different sizes; a testbench holds one (use --pixels \
                 to choose a region of one material)",
            )?;
            let deriv = field(b.input, "dudx")?;
            let grid = |x: f64| grid_of_f64(&lod.lambda, x).unwrap_or(0).to_string();
            let fmt = |f: &Format| {
                [f.total_bits(), f.frac_bits, rounding_code(f.rounding)].map(|v| v.to_string())
            };
            let [t_w, t_f, t_r] = fmt(&lod.deriv_texels);
            let [sq_w, sq_f, sq_r] = fmt(&lod.deriv_sq);
            let [l_w, l_f, l_r] = fmt(&lod.lambda);
            let (log2, _) = b.roms.get("log2").context("no log2 ROM")?;
            p.extend([
                ("UV_W", field(b.input, "u")?.width.to_string()),
                ("D_W", deriv.width.to_string()),
                ("D_F", deriv.frac_bits.unwrap_or(0).to_string()),
                ("TEX_W", ctx["width"].to_string()),
                ("TEX_H", ctx["height"].to_string()),
                ("LEVELS", ctx["levels"].to_string()),
                ("T_W", t_w),
                ("T_F", t_f),
                ("T_R", t_r),
                ("SQ_W", sq_w),
                ("SQ_F", sq_f),
                ("SQ_R", sq_r),
                ("LUT_BITS", lod.log2.lut_bits.to_string()),
                ("INTERP", (lod.log2.interpolate as u32).to_string()),
                ("OUT_F", lod.log2.out_frac_bits.to_string()),
                ("L_W", l_w),
                ("L_F", l_f),
                ("L_R", l_r),
                ("BIAS", grid(lod.bias)),
                ("MIN_LOD", grid(lod.min_lod)),
                ("MAX_LOD", grid(lod.max_lod)),
                ("STEP_W", field(b.output, "half_step[0]")?.width.to_string()),
                ("LOG2_TABLE", string(log2)?),
            ]);
            if b.unit == "aniso" {
                let f = &model.filter;
                saturating(&[("filter.probe_step", &f.probe_step)])?;
                p.extend([
                    ("EXT", ((f.kind == FilterKind::Ext) as u32).to_string()),
                    (
                        "MINOR_SHORTER",
                        ((f.minor() == MinorAxis::Shorter) as u32).to_string(),
                    ),
                    ("MAX_PROBES", f.max_probes.to_string()),
                    ("STEP_F", f.probe_step.frac_bits.to_string()),
                    ("STEP_R", rounding_code(f.probe_step.rounding).to_string()),
                ]);
            }
        }
        other => bail!("stage {other} has no Verilog unit"),
    }
    Ok(p)
}

/// The command file: the unit's define and every parameter of the testbench `tb`.
pub fn command_file(b: &StageBench, model: &ModelConfig) -> Result<String> {
    let mut text = format!("+define+UNIT_{}\n", b.unit.to_uppercase());
    for (name, value) in parameters(b, model)? {
        text.push_str(&format!("+parameter+tb.{name}={value}\n"));
    }
    Ok(text)
}
