//! Time plots of a run, one line per law, PNG (with the bundled DejaVu Sans) and SVG: an upper
//! panel with a quantity and its reference line, and the control error below. The cable
//! scenarios use the layout of the paper's Fig. 5 (radial position of cable and tool); the
//! others the task sensor's value against its desired value.

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// `(t s, upper value, reference line (NaN: none), signed error)` of one cycle, in the display
/// units of the [`Layout`].
pub type Point = (f64, f64, f64, f64);

/// One law's series.
pub struct Series {
    /// Law name.
    pub law: String,
    /// One point per cycle (or per bucket of cycles, see `sim::PlotKeeper`).
    pub points: Vec<Point>,
    /// Times of the cycles in which the plant saturated, s (marked under the error panel).
    pub saturated: Vec<f64>,
}

/// Captions and axis labels of the two panels.
pub struct Layout {
    /// Upper panel caption.
    pub upper: String,
    /// Upper panel axis label (with unit).
    pub upper_axis: String,
    /// Label of the reference line (drawn from the first series, black).
    pub reference: String,
    /// Label of each law's line in the upper panel, before the law's name.
    pub value: String,
    /// Error panel axis label (with unit).
    pub error_axis: String,
}

impl Layout {
    /// Fig. 5: radial position of the cable and of the tool, mm.
    pub fn radial() -> Self {
        Layout {
            upper: "radial position".into(),
            upper_axis: "radius (mm)".into(),
            reference: "cable (truth)".into(),
            value: "tool".into(),
            error_axis: "error (mm)".into(),
        }
    }

    /// The task sensor's true value against its desired value, in `unit`.
    pub fn sensed(unit: &str) -> Self {
        Layout {
            upper: "task sensor: true value and desired value".into(),
            upper_axis: format!("value ({unit})"),
            reference: "desired".into(),
            value: "true".into(),
            error_axis: format!("error ({unit})"),
        }
    }
}

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Twelve distinguishable colours (Okabe–Ito and Tol's); beyond them the lines are dashed.
fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 12] = [
        RGBColor(0, 114, 178),
        RGBColor(213, 94, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(230, 159, 0),
        RGBColor(86, 180, 233),
        RGBColor(120, 120, 120),
        RGBColor(170, 51, 119),
        RGBColor(68, 119, 170),
        RGBColor(153, 153, 51),
        RGBColor(136, 34, 85),
        RGBColor(51, 34, 136),
    ];
    C[i % C.len()]
}

/// Writes `stem.png` and `stem.svg` in `dir`.
/// The axes are scaled to the points after `from_s` (the start-up transient may leave them).
pub fn write(
    dir: &Path,
    stem: &str,
    title: &str,
    layout: &Layout,
    series: &[Series],
    from_s: f64,
) -> Result<()> {
    register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("bundled font could not be loaded"))?;
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, (1500, 800)).into_drawing_area();
        draw(&root, title, layout, series, from_s).with_context(|| png.display().to_string())?;
        root.present()
            .map_err(|e| anyhow!("{}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, (1500, 800)).into_drawing_area();
        draw(&root, title, layout, series, from_s).with_context(|| svg.display().to_string())?;
        root.present()
            .map_err(|e| anyhow!("{}: {e}", svg.display()))?;
    }
    Ok(())
}

/// RMS of a series' error from `from_s` on (infinite without a finite value).
fn rms_after(s: &Series, from_s: f64) -> f64 {
    let e: Vec<f64> = s
        .points
        .iter()
        .filter(|p| p.0 >= from_s && p.3.is_finite())
        .map(|p| p.3 * p.3)
        .collect();
    if e.is_empty() {
        f64::INFINITY
    } else {
        (e.iter().sum::<f64>() / e.len() as f64).sqrt()
    }
}

/// The range of `f` over every series from `from_s` on, padded by 5 % (−1…1 without a finite
/// value).
fn value_range(series: &[Series], from_s: f64, f: &dyn Fn(&Point) -> f64) -> (f64, f64) {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.points.iter().filter(|p| p.0 >= from_s).map(f))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if lo.is_finite() {
        let pad = ((hi - lo) * 0.05).max(1e-6);
        (lo - pad, hi + pad)
    } else {
        (-1.0, 1.0)
    }
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    layout: &Layout,
    series: &[Series],
    from_s: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 26)).map_err(err)?;
    // The legend in its own column, outside the data.
    let (plots, key) = root.split_horizontally(1170);
    let (top, bottom) = plots.split_vertically(390);
    // The best law (least RMS error after the start-up) is drawn last, on top; each keeps its
    // colour by its place in the run.
    let rms = |s: &Series| rms_after(s, from_s);
    let mut order: Vec<usize> = (0..series.len()).collect();
    order.sort_by(|&a, &b| rms(&series[b]).total_cmp(&rms(&series[a])));
    let t_max = series
        .iter()
        .flat_map(|s| s.points.last().map(|p| p.0))
        .fold(1e-3, f64::max);
    let range = |f: &dyn Fn(&Point) -> f64| value_range(series, from_s, f);
    let (r0, r1) = {
        let a = range(&|p| p.1);
        let b = range(&|p| p.2);
        (a.0.min(b.0), a.1.max(b.1))
    };
    // `(t, value)` of the finite values of one column of a series.
    let column = |s: &Series, f: fn(&Point) -> f64| -> Vec<(f64, f64)> {
        s.points
            .iter()
            .map(|p| (p.0, f(p)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let mut lines: Vec<Line> = Vec::new();
    if let Some(first) = series.first() {
        lines.push(Line {
            label: layout.reference.clone(),
            colour: BLACK,
            width: 2,
            dashed: false,
            points: column(first, |p| p.2),
            saturated: Vec::new(),
        });
    }
    let line = |i: usize, f: fn(&Point) -> f64| Line {
        label: series[i].law.clone(),
        colour: colour(i),
        width: 1,
        dashed: i >= 12,
        points: column(&series[i], f),
        saturated: series[i].saturated.clone(),
    };
    lines.extend(order.iter().map(|&i| line(i, |p| p.1)));
    panel(
        &top,
        &layout.upper,
        &layout.upper_axis,
        t_max,
        (r0, r1),
        &lines,
        from_s,
        false,
    )
    .map_err(err)?;
    let errors: Vec<Line> = order.iter().map(|&i| line(i, |p| p.3)).collect();
    let caption = format!(
        "control error (true value − desired); start-up shaded, axes scaled from t = {from_s} s"
    );
    panel(
        &bottom,
        &caption,
        &layout.error_axis,
        t_max,
        range(&|p| p.3),
        &errors,
        from_s,
        true,
    )
    .map_err(err)?;
    // The key lists the laws in the order of the run (the upper panel's lines are the laws'
    // `value`, the lower panel's their errors).
    let mut entries: Vec<&Line> = lines.iter().take(1).collect();
    let mut by_run: Vec<&Line> = lines.iter().skip(1).collect();
    by_run.sort_by_key(|l| series.iter().position(|s| s.law == l.label));
    entries.extend(by_run);
    legend(&key, layout, &entries).map_err(err)?;
    Ok(())
}

/// One labelled line of a panel.
struct Line {
    label: String,
    colour: RGBColor,
    width: u32,
    dashed: bool,
    points: Vec<(f64, f64)>,
    saturated: Vec<f64>,
}

/// Characters per legend line before a label wraps.
const KEY_WIDTH: usize = 30;

/// The key: a swatch per line (solid or dashed as drawn) with its label, wrapped at spaces,
/// and what the marks mean.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    layout: &Layout,
    lines: &[&Line],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 15).into_font();
    let grey = ("sans-serif", 13).into_font().color(&RGBColor(90, 90, 90));
    let mut y = 40;
    area.draw(&Text::new(
        format!("upper: {} (law); lower: error", layout.value),
        (8, y),
        grey.clone(),
    ))?;
    y += 26;
    for l in lines {
        let style = l.colour.stroke_width(l.width.max(2));
        let (x0, x1, ym) = (8, 44, y + 8);
        if l.dashed {
            area.draw(&PathElement::new(vec![(x0, ym), (x0 + 12, ym)], style))?;
            area.draw(&PathElement::new(vec![(x0 + 20, ym), (x1, ym)], style))?;
        } else {
            area.draw(&PathElement::new(vec![(x0, ym), (x1, ym)], style))?;
        }
        for part in wrap(&l.label, KEY_WIDTH) {
            area.draw(&Text::new(part, (52, y), font.clone()))?;
            y += 19;
        }
        y += 5;
    }
    y += 10;
    for note in [
        "ticks under the error axis:",
        "  plant saturated",
        "▲ at an edge: beyond the axis",
    ] {
        area.draw(&Text::new(note, (8, y), grey.clone()))?;
        y += 17;
    }
    Ok(())
}

/// `text` in lines of at most about `width` characters, broken at spaces.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut out = vec![String::new()];
    for word in text.split(' ') {
        let last = out.last_mut().expect("one line");
        if !last.is_empty() && last.chars().count() + 1 + word.chars().count() > width {
            out.push(word.to_owned());
        } else {
            if !last.is_empty() {
                last.push(' ');
            }
            last.push_str(word);
        }
    }
    out
}

/// A time plot with labelled axes; points beyond the y range marked at its edge, and with
/// `saturation`, each line's saturated cycles as ticks along the bottom.
#[allow(clippy::too_many_arguments)]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    y_desc: &str,
    t_max: f64,
    (y0, y1): (f64, f64),
    lines: &[Line],
    shade_to: f64,
    saturation: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .caption(caption, ("sans-serif", 20))
        .build_cartesian_2d(0.0..t_max, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .draw()?;
    if shade_to > 0.0 {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(0.0, y0), (shade_to.min(t_max), y1)],
            RGBColor(235, 235, 235).filled(),
        )))?;
    }
    let band = (y1 - y0) * 0.015;
    for (n, l) in lines.iter().enumerate() {
        let c = l.colour;
        let style = c.stroke_width(l.width);
        if l.dashed {
            chart.draw_series(DashedLineSeries::new(l.points.iter().copied(), 8, 5, style))?;
        } else {
            chart.draw_series(LineSeries::new(l.points.iter().copied(), style))?;
        }
        // The first point of each run beyond the axis, at the edge it crosses.
        let mut beyond = false;
        let mut marks = Vec::new();
        for &(t, v) in &l.points {
            let out = v > y1 || v < y0;
            if out && !beyond {
                marks.push((t, v > y1));
            }
            beyond = out;
        }
        chart.draw_series(marks.into_iter().map(|(t, up)| {
            let y = if up { y1 - band } else { y0 + band };
            TriangleMarker::new((t, y), 6, c.filled())
        }))?;
        if saturation {
            // Each line its own row of ticks, so overlapping saturations stay apart.
            let (lo, hi) = (y0 + band * n as f64, y0 + band * (n as f64 + 0.8));
            chart.draw_series(
                l.saturated
                    .iter()
                    .map(|&t| PathElement::new(vec![(t, lo), (t, hi)], c.stroke_width(1))),
            )?;
        }
    }
    Ok(())
}

/// One ratio per family (`NaN` or infinite: not drawn).
pub struct Ratios {
    /// Label in the legend.
    pub label: String,
    /// Value per family, in the order of the families.
    pub values: Vec<f64>,
}

/// Writes `stem.png` and `stem.svg` in `dir`: ratios per family on a log axis, markers joined
/// by lines, with a black line at 1 and grey dashed lines at `goals`.
pub fn write_ratios(
    dir: &Path,
    stem: &str,
    title: &str,
    families: &[String],
    ratios: &[Ratios],
    goals: &[f64],
) -> Result<()> {
    register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("bundled font could not be loaded"))?;
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, (1500, 600)).into_drawing_area();
        draw_ratios(&root, title, families, ratios, goals)
            .with_context(|| png.display().to_string())?;
        root.present()
            .map_err(|e| anyhow!("{}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, (1500, 600)).into_drawing_area();
        draw_ratios(&root, title, families, ratios, goals)
            .with_context(|| svg.display().to_string())?;
        root.present()
            .map_err(|e| anyhow!("{}: {e}", svg.display()))?;
    }
    Ok(())
}

fn draw_ratios<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    families: &[String],
    ratios: &[Ratios],
    goals: &[f64],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let finite: Vec<f64> = ratios
        .iter()
        .flat_map(|r| r.values.iter().copied())
        .chain(goals.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = finite.iter().copied().fold(1.0, f64::min) / 1.3;
    // Room above the points for the legend.
    let hi = finite.iter().copied().fold(1.0, f64::max) * 6.0;
    let n = families.len().max(1);
    let mut chart = ChartBuilder::on(root)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .caption(title, ("sans-serif", 22))
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), (lo..hi).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                families.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_label_style(("sans-serif", 12))
        .y_desc("ratio of RMS errors")
        .label_style(("sans-serif", 15))
        .disable_x_mesh()
        .draw()
        .map_err(err)?;
    let x_max = n as f64 - 0.5;
    chart
        .draw_series(LineSeries::new(
            [(-0.5, 1.0), (x_max, 1.0)],
            BLACK.stroke_width(1),
        ))
        .map_err(err)?;
    for &g in goals {
        chart
            .draw_series(DashedLineSeries::new(
                [(-0.5, g), (x_max, g)],
                6,
                4,
                RGBColor(150, 150, 150).stroke_width(1),
            ))
            .map_err(err)?;
    }
    for (i, r) in ratios.iter().enumerate() {
        let c = colour(i);
        let pts: Vec<(f64, f64)> = r
            .values
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite() && **v > 0.0)
            .map(|(j, v)| (j as f64, *v))
            .collect();
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
            .map_err(err)?
            .label(r.label.clone())
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
        chart
            .draw_series(LineSeries::new(pts, c.mix(0.4).stroke_width(1)))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(err)?;
    Ok(())
}
