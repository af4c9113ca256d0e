//! Drawing the sweep's figures with plotters, on the bitmap (PNG) and SVG backends.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::plot::{range, RefLine, FONT};
use super::run::Row;

pub(crate) type DrawResult = Result<(), Box<dyn std::error::Error + Send + Sync>>;

pub(crate) fn boxed<E: std::error::Error + Send + Sync + 'static>(
    e: E,
) -> Box<dyn std::error::Error + Send + Sync> {
    Box::new(e)
}

/// A scatter of a metric against a cost (cycles, gates, storage, memory) with the Pareto front.
pub(super) struct Scatter<'a> {
    pub(super) title: String,
    pub(super) x_desc: &'a str,
    pub(super) y_desc: &'a str,
    pub(super) pts: Vec<(f64, f64, &'a Row)>,
    pub(super) front: Vec<usize>,
    pub(super) labels: Vec<String>,
    /// The colour group of each point (its filter, or the keys it varies) and the colours.
    pub(super) groups: Vec<String>,
    pub(super) colors: BTreeMap<String, RGBColor>,
    /// The groups in legend order.
    pub(super) order: Vec<String>,
    /// Horizontal lines: the floor and the tolerance.
    pub(super) lines: &'a [RefLine],
}

pub(super) fn draw_scatter<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &Scatter,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(boxed)?;
    let (x0, x1) = range(s.pts.iter().map(|p| p.0));
    let (y0, y1) = range(s.pts.iter().map(|p| p.1).chain(s.lines.iter().map(|l| l.y)));
    let mut chart = ChartBuilder::on(root)
        .caption(&s.title, (FONT, 20))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(boxed)?;
    chart
        .configure_mesh()
        .x_desc(s.x_desc)
        .y_desc(s.y_desc)
        .label_style((FONT, 13))
        .light_line_style(WHITE)
        .draw()
        .map_err(boxed)?;
    for l in s.lines {
        let color = l.color;
        let dashed = l.dashed;
        let ends = vec![(x0, l.y), (x1, l.y)];
        let series = if dashed {
            chart.draw_series(DashedLineSeries::new(ends, 8, 5, color.stroke_width(2)))
        } else {
            chart.draw_series(LineSeries::new(ends, color.stroke_width(2)))
        };
        series
            .map_err(boxed)?
            .label(l.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x - 8, y), (x + 8, y)], color.stroke_width(2))
            });
    }
    for label in &s.order {
        let color = s.colors.get(label).copied().unwrap_or(BLACK);
        let pts: Vec<(f64, f64)> = s
            .pts
            .iter()
            .zip(&s.groups)
            .filter(|(_, g)| *g == label)
            .map(|(p, _)| (p.0, p.1))
            .collect();
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
            .map_err(boxed)?
            .label(label.clone())
            .legend(move |(x, y)| Circle::new((x, y), 4, color.filled()));
    }
    let front: Vec<(f64, f64)> = s.front.iter().map(|&i| (s.pts[i].0, s.pts[i].1)).collect();
    chart
        .draw_series(LineSeries::new(front.clone(), BLACK.stroke_width(2)))
        .map_err(boxed)?
        .label("Pareto front")
        .legend(|(x, y)| PathElement::new(vec![(x - 8, y), (x + 8, y)], BLACK.stroke_width(2)));
    chart
        .draw_series(
            front
                .iter()
                .map(|&p| Circle::new(p, 7, BLACK.stroke_width(2))),
        )
        .map_err(boxed)?;
    // Label the front without overlaps: the best point of each filter first, then the rest
    // where there is room.
    let mut order: Vec<usize> = (0..front.len()).collect();
    let last_of_filter = |i: usize| {
        let f = &s.pts[s.front[i]].2.filter;
        i + 1 == front.len() || &s.pts[s.front[i + 1]].2.filter != f
    };
    order.sort_by_key(|&i| (!last_of_filter(i), std::cmp::Reverse(i)));
    let right = chart.plotting_area().get_pixel_range().0.end;
    let mut placed: Vec<(i32, i32, i32, i32)> = Vec::new();
    let mut shown = Vec::new();
    for i in order {
        let (px, py) = chart.backend_coord(&front[i]);
        let w = 6 * s.labels[i].chars().count() as i32;
        // Right of the point, or left of it where the plot ends.
        let dx = if px + 10 + w > right { -(w + 10) } else { 9 };
        let b = (px + dx - 1, py - 2, px + dx + w + 1, py + 12);
        if placed
            .iter()
            .all(|o| b.2 < o.0 || o.2 < b.0 || b.3 < o.1 || o.3 < b.1)
        {
            placed.push(b);
            shown.push((i, dx));
        }
    }
    chart
        .draw_series(shown.iter().map(|&(i, dx)| {
            EmptyElement::at(front[i])
                + Text::new(s.labels[i].clone(), (dx, 4), (FONT, 11).into_font())
        }))
        .map_err(boxed)?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .label_font((FONT, 13))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(boxed)?;
    root.present().map_err(boxed)?;
    Ok(())
}

/// A line of a metric-vs-key figure: its filter, its points (key value, row) sorted by the key,
/// its label (the filter and the other keys' values) and its colour.
pub(super) struct KeyLine<'a> {
    pub(super) filter: String,
    pub(super) pts: Vec<(f64, &'a Row)>,
    pub(super) label: String,
    pub(super) color: RGBColor,
}

/// One panel of a metric-vs-key figure.
pub(super) struct KeyPanel<'a> {
    /// Drawn above the panel (the trace, in the figure of all traces).
    pub(super) title: Option<String>,
    pub(super) y_desc: &'a str,
    pub(super) metric: fn(&Row) -> f64,
    pub(super) lines: &'a [KeyLine<'a>],
}

pub(super) struct KeyFigure<'a> {
    pub(super) title: String,
    pub(super) key: &'a str,
    /// Each line its own legend entry (its label); otherwise one per filter and the labels
    /// written beside the lines' first points.
    pub(super) legend_per_line: bool,
    pub(super) log2_x: bool,
    /// The legend in the upper right (metrics that fall as the key grows: cycles).
    pub(super) legend_upper: bool,
    pub(super) panels: Vec<KeyPanel<'a>>,
}

pub(super) fn draw_key_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &KeyFigure,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(boxed)?;
    let root = root.titled(&f.title, (FONT, 20)).map_err(boxed)?;
    let areas = root.split_evenly((1, f.panels.len()));
    let xs = |x: f64| if f.log2_x { x.log2() } else { x };
    let (x0, x1) = {
        let (a, b) = range(
            f.panels
                .iter()
                .flat_map(|p| p.lines.iter())
                .flat_map(|l| l.pts.iter().map(|q| xs(q.0))),
        );
        (a.min(b - 0.5), b)
    };
    let log2_x = f.log2_x;
    let fmt_x = move |x: &f64| {
        if log2_x {
            // Powers of two only.
            if (x - x.round()).abs() < 1e-6 {
                format!("{}", 2f64.powf(x.round()))
            } else {
                String::new()
            }
        } else if (x - x.round()).abs() < 1e-9 {
            format!("{}", x.round())
        } else {
            format!("{x:.1}")
        }
    };
    for (area, panel) in areas.iter().zip(&f.panels) {
        let (y0, y1) = range(
            panel
                .lines
                .iter()
                .flat_map(|l| l.pts.iter().map(|q| (panel.metric)(q.1))),
        );
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60);
        if let Some(t) = &panel.title {
            builder.caption(t, (FONT, 16));
        }
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(boxed)?;
        chart
            .configure_mesh()
            .x_desc(f.key)
            .y_desc(panel.y_desc)
            .x_label_formatter(&fmt_x)
            .x_labels(if log2_x { 40 } else { 10 })
            .label_style((FONT, 13))
            .light_line_style(WHITE)
            .draw()
            .map_err(boxed)?;
        let mut labelled = std::collections::BTreeSet::new();
        let label_lines = panel.lines.len() <= 8 && !f.legend_per_line;
        let mut placed = Vec::new();
        for l in panel.lines {
            let color = l.color;
            let line: Vec<(f64, f64)> = l
                .pts
                .iter()
                .map(|(x, r)| (xs(*x), (panel.metric)(r)))
                .filter(|p| p.1.is_finite())
                .collect();
            let s = chart
                .draw_series(LineSeries::new(line.clone(), color.stroke_width(1)))
                .map_err(boxed)?;
            let entry = if f.legend_per_line {
                Some(l.label.clone())
            } else {
                labelled.insert(l.filter.clone()).then(|| l.filter.clone())
            };
            if let Some(entry) = entry {
                s.label(entry)
                    .legend(move |(x, y)| Circle::new((x, y), 4, color.filled()));
            }
            chart
                .draw_series(line.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(boxed)?;
            if let (true, Some(&p)) = (label_lines, line.first()) {
                let (px, py) = chart.backend_coord(&p);
                let b = (
                    px + 5,
                    py - 16,
                    px + 7 + 6 * l.label.chars().count() as i32,
                    py - 2,
                );
                if !placed.iter().all(|o: &(i32, i32, i32, i32)| {
                    b.2 < o.0 || o.2 < b.0 || b.3 < o.1 || o.3 < b.1
                }) {
                    continue;
                }
                placed.push(b);
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(p)
                            + Text::new(l.label.clone(), (6, -14), (FONT, 11).into_font()),
                    ))
                    .map_err(boxed)?;
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT, 12))
            .position(if f.legend_upper {
                SeriesLabelPosition::UpperRight
            } else {
                SeriesLabelPosition::LowerRight
            })
            .draw()
            .map_err(boxed)?;
    }
    root.present().map_err(boxed)?;
    Ok(())
}

/// Render one figure to PNG and SVG (atomically); returns the two paths.
pub(crate) fn render(
    base: &Path,
    draw_png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> DrawResult,
    draw_svg: impl Fn(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
    size: (u32, u32),
) -> Result<Vec<PathBuf>> {
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw_png(&root).map_err(|e| anyhow!("drawing {}: {e}", base.display()))?;
    }
    let img = image::RgbImage::from_raw(size.0, size.1, rgb)
        .ok_or_else(|| anyhow!("plot buffer has the wrong size"))?;
    let mut png = Cursor::new(Vec::new());
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut png,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    );
    img.write_with_encoder(enc)?;
    let png_path = base.with_extension("png");
    crate::atomic::write_atomic_bytes(&png_path, png.get_ref())?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_svg(&root).map_err(|e| anyhow!("drawing {}: {e}", base.display()))?;
    }
    let svg_path = base.with_extension("svg");
    crate::atomic::write_atomic_bytes(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}
