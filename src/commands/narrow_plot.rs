//! The plot `texsim narrow` writes beside its model file (`OUT-keys.png` and `.svg`): per
//! narrowed key, the gate equivalents it saves alone at its least passing width (left), and
//! the bits it gives up alone and in the joint model (right). The same numbers as the printed
//! table; `docs/cost-model.md` ("Finding the narrowest model") says how to read them.

use std::path::{Path, PathBuf};

use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::narrow::{KeyResult, NarrowSummary};
use super::sweep::draw::{boxed, render, DrawResult};
use super::sweep::plot::{font, FONT};

const ALONE: RGBColor = RGBColor(31, 119, 180);
const JOINT: RGBColor = RGBColor(255, 127, 14);

/// The keys in the order drawn (top to bottom): most gates saved alone first, then by name.
pub fn plotted_keys(s: &NarrowSummary) -> Vec<&KeyResult> {
    let mut keys: Vec<&KeyResult> = s
        .per_key
        .iter()
        .filter(|k| k.narrowed_bits < k.base_bits)
        .collect();
    keys.sort_by(|a, b| {
        b.gates_saved
            .total_cmp(&a.gates_saved)
            .then(a.key.cmp(&b.key))
    });
    keys
}

/// The files of the plot of `output` (`N.toml` → `N-keys.png`, `N-keys.svg`).
pub fn plot_base(output: &Path) -> PathBuf {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "narrow".into());
    output.with_file_name(format!("{stem}-keys"))
}

/// Write the plot; an error (no font) leaves no file behind.
pub fn write_plot(s: &NarrowSummary, output: &Path) -> Result<Vec<PathBuf>> {
    if font().is_none() {
        anyhow::bail!("no TrueType font found for the plot (set TEXSIM_FONT to a .ttf file)");
    }
    let keys = plotted_keys(s);
    if keys.is_empty() {
        anyhow::bail!("no key narrowed below its base width: nothing to plot");
    }
    let h = 110 + 24 * keys.len() as u32;
    render(
        &plot_base(output),
        |a| draw(a, s, &keys),
        |a| draw(a, s, &keys),
        (1300, h),
    )
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &NarrowSummary,
    keys: &[&KeyResult],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(boxed)?;
    let saved = 100.0 * (s.base_gates - s.narrow_gates) / s.base_gates.max(1.0);
    let title = format!(
        "{} within {} dB of {}: {:.2} M GE → {:.2} M GE jointly ({saved:.0} % saved)",
        s.base,
        s.tolerance_db,
        s.against,
        s.base_gates / 1e6,
        s.narrow_gates / 1e6
    );
    let root = root.titled(&title, (FONT, 18)).map_err(boxed)?;
    let (left, right) = root.split_horizontally(860);
    let n = keys.len() as f64;
    let name_of = |y: &f64| {
        let i = (n - 1.0 - y).round();
        if (y - y.round()).abs() < 1e-6 && i >= 0.0 && (i as usize) < keys.len() {
            keys[i as usize].key.clone()
        } else {
            String::new()
        }
    };
    // Row i (top = 0) is drawn at y = n − 1 − i.
    let y_of = |i: usize| n - 1.0 - i as f64;
    let max_ge = keys.iter().map(|k| k.gates_saved).fold(1.0, f64::max) / 1e3;
    let mut chart = ChartBuilder::on(&left)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(300)
        .build_cartesian_2d(0.0..max_ge * 1.08, -0.6..n - 0.4)
        .map_err(boxed)?;
    chart
        .configure_mesh()
        .x_desc("gate equivalents saved by the key alone (thousands)")
        .y_labels(keys.len() * 2 + 1)
        .y_label_formatter(&name_of)
        .label_style((FONT, 12))
        .light_line_style(WHITE)
        .disable_y_mesh()
        .draw()
        .map_err(boxed)?;
    chart
        .draw_series(keys.iter().enumerate().map(|(i, k)| {
            let y = y_of(i);
            Rectangle::new(
                [(0.0, y - 0.35), (k.gates_saved / 1e3, y + 0.35)],
                ALONE.filled(),
            )
        }))
        .map_err(boxed)?;
    let max_bits = keys
        .iter()
        .map(|k| (k.base_bits - k.narrowed_bits) as f64)
        .fold(1.0, f64::max);
    let mut bits = ChartBuilder::on(&right)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(10)
        .build_cartesian_2d(0.0..max_bits * 1.1, -0.6..n - 0.4)
        .map_err(boxed)?;
    bits.configure_mesh()
        .x_desc("bits saved")
        .y_labels(0)
        .label_style((FONT, 12))
        .light_line_style(WHITE)
        .disable_y_mesh()
        .draw()
        .map_err(boxed)?;
    bits.draw_series(keys.iter().enumerate().map(|(i, k)| {
        let y = y_of(i);
        let b = (k.base_bits - k.narrowed_bits) as f64;
        Rectangle::new([(0.0, y + 0.02), (b, y + 0.38)], ALONE.filled())
    }))
    .map_err(boxed)?
    .label("alone")
    .legend(|(x, y)| Rectangle::new([(x - 6, y - 5), (x + 6, y + 5)], ALONE.filled()));
    bits.draw_series(keys.iter().enumerate().map(|(i, k)| {
        let y = y_of(i);
        let joint = s.joint.get(&k.key).copied().unwrap_or(k.base_bits);
        let b = (k.base_bits - joint) as f64;
        Rectangle::new([(0.0, y - 0.38), (b, y - 0.02)], JOINT.filled())
    }))
    .map_err(boxed)?
    .label("joint")
    .legend(|(x, y)| Rectangle::new([(x - 6, y - 5), (x + 6, y + 5)], JOINT.filled()));
    bits.configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FONT, 12))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(boxed)?;
    root.present().map_err(boxed)?;
    Ok(())
}
