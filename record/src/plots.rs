//! PNG figures (plotters, with an embedded DejaVu Sans so a fresh machine needs no fonts):
//! analogues of the paper's Figs. 2–12 and 15, drawn from a run directory's CSV files or from
//! an identification report.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

use crate::summary::Table;
use cotransport_scenario::identified::IdentifyReport;

/// A figure could not be drawn or written.
#[derive(Debug, Error)]
pub enum PlotError {
    /// Plotters failed (drawing or encoding).
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The figure's file.
        path: String,
        /// What plotters said.
        message: String,
    },
    /// A run directory's series could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

static FONT: Once = Once::new();
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the embedded font (once) for every figure, also ones drawn outside this module.
pub fn ensure_fonts() {
    FONT.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold, FontStyle::Italic, FontStyle::Oblique] {
            plotters::style::register_font("sans-serif", style, FONT_BYTES).ok();
        }
    });
}

/// Line colours, robots first.
pub const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Black, for the load and references.
pub const INK: RGBColor = RGBColor(20, 20, 20);

/// One curve.
#[derive(Clone, Debug)]
pub struct Line {
    /// Legend text (empty: no legend entry).
    pub label: String,
    /// Colour.
    pub color: RGBColor,
    /// Dashed (desired/reference) or solid.
    pub dashed: bool,
    /// Points `(x, y)`; non-finite ones are skipped.
    pub points: Vec<(f64, f64)>,
    /// Also a dot at every point (a sweep's runs, where the line only joins measurements).
    pub dots: bool,
    /// Dots only, no line between them.
    pub no_line: bool,
}

impl Line {
    /// A solid line.
    pub fn solid(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), color, dashed: false, points, dots: false, no_line: false }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self { label: label.into(), color, dashed: true, points, dots: false, no_line: false }
    }

    /// The same line with a dot at every point.
    pub fn with_dots(mut self) -> Self {
        self.dots = true;
        self
    }

    /// Dots at the points and no line (single measurements among a curve's).
    pub fn dots_only(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self { no_line: true, ..Self::solid(label, color, points).with_dots() }
    }
}

/// One panel of stacked axes.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Y-axis label with unit.
    pub y_label: String,
    /// Curves.
    pub lines: Vec<Line>,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// The legend in the upper left corner (curves that rise to the right).
    pub legend_left: bool,
}

impl Panel {
    /// A linear panel.
    pub fn new(y_label: impl Into<String>, lines: Vec<Line>) -> Self {
        Self { y_label: y_label.into(), lines, log_y: false, legend_left: false }
    }

    /// The same panel with its legend in the upper left corner.
    pub fn legend_left(mut self) -> Self {
        self.legend_left = true;
        self
    }
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw { path: path.display().to_string(), message: e.to_string() }
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let c = if lo.abs() > 1e-12 { lo.abs() * 0.1 } else { 1e-3 };
        return (lo - c, hi + c);
    }
    let p = (hi - lo) * pad;
    (lo - p, hi + p)
}

/// Panels stacked vertically over a shared x axis.
pub fn panels(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<(), PlotError> {
    ensure_fonts();
    let height = (60 + 260 * panels.len() as u32).max(520);
    let root = BitMapBackend::new(path, (1000, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let root = root.titled(title, ("sans-serif", 26)).map_err(|e| draw_err(path, e))?;
    let areas = root.split_evenly((panels.len(), 1));
    let (x0, x1) = range(panels.iter().flat_map(|p| p.lines.iter().flat_map(|l| l.points.iter().map(|p| p.0))), 0.0);
    for (area, panel) in areas.iter().zip(panels) {
        let ys = || panel.lines.iter().flat_map(|l| l.points.iter().map(|p| p.1));
        let mut builder = ChartBuilder::on(area);
        builder.margin(12).x_label_area_size(42).y_label_area_size(80);
        if panel.log_y {
            let lo = ys().filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min);
            let hi = ys().fold(f64::NEG_INFINITY, f64::max);
            let (lo, hi) = if lo.is_finite() && hi > 0.0 { (lo / 3.0, hi * 3.0) } else { (1e-6, 1.0) };
            let mut chart = builder.build_cartesian_2d(x0..x1, (lo..hi).log_scale()).map_err(|e| draw_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 16))
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .draw()
                .map_err(|e| draw_err(path, e))?;
            for l in &panel.lines {
                let pts: Vec<_> = l.points.iter().copied().filter(|p| p.1 > 0.0 && p.0.is_finite()).collect();
                draw_line(&mut chart, l, pts, path)?;
            }
            legend(&mut chart, panel, path)?;
        } else {
            let (y0, y1) = range(ys(), 0.08);
            let fmt = tick_format(y1 - y0);
            let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1).map_err(|e| draw_err(path, e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(panel.y_label.as_str())
                .label_style(("sans-serif", 16))
                .y_label_formatter(&fmt)
                .draw()
                .map_err(|e| draw_err(path, e))?;
            for l in &panel.lines {
                let pts: Vec<_> = l.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
                draw_line(&mut chart, l, pts, path)?;
            }
            legend(&mut chart, panel, path)?;
        }
    }
    root.present().map_err(|e| draw_err(path, e))
}

/// Tick labels with as many decimals as the axis span needs (scientific below 1e-3).
fn tick_format(span: f64) -> impl Fn(&f64) -> String {
    move |v: &f64| {
        if span < 1e-3 {
            format!("{v:.2e}")
        } else {
            let decimals = (-(span / 5.0).log10()).ceil().clamp(0.0, 6.0) as usize;
            format!("{v:.decimals$}")
        }
    }
}

fn draw_line<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    l: &Line,
    pts: Vec<(f64, f64)>,
    path: &Path,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let style = l.color.stroke_width(2);
    let color = l.color;
    let radius = if l.no_line { 7 } else { 4 };
    if l.dots {
        let dots = chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, radius, color.filled())))
            .map_err(|e| draw_err(path, e))?;
        if l.no_line {
            if !l.label.is_empty() {
                dots.label(l.label.as_str()).legend(move |(x, y)| Circle::new((x + 11, y), radius, color.filled()));
            }
            return Ok(());
        }
    }
    let anno = if l.dashed {
        chart.draw_series(DashedLineSeries::new(pts, 8, 5, style)).map_err(|e| draw_err(path, e))?
    } else {
        chart.draw_series(LineSeries::new(pts, style)).map_err(|e| draw_err(path, e))?
    };
    if !l.label.is_empty() {
        let dashed = l.dashed;
        anno.label(l.label.as_str()).legend(move |(x, y)| {
            let w = if dashed { 1 } else { 3 };
            PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(w))
        });
    }
    Ok(())
}

fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
    panel: &Panel,
    path: &Path,
) -> Result<(), PlotError>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    if panel.lines.iter().any(|l| !l.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(if panel.legend_left { SeriesLabelPosition::UpperLeft } else { SeriesLabelPosition::UpperRight })
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| draw_err(path, e))?;
    }
    Ok(())
}

/// A marker drawn in the plane figure.
#[derive(Clone, Copy, Debug)]
pub enum Marker {
    /// `×` at a point.
    Cross(f64, f64, RGBColor),
    /// `□` at a point.
    Square(f64, f64, RGBColor),
    /// `○` at a point.
    Circle(f64, f64, RGBColor),
    /// The load: a circle of radius `r` at `(x, y)` with an orientation bar at angle `θ`.
    Load { x: f64, y: f64, r: f64, theta: f64 },
}

/// The square view of a plane figure: its centre and half width, holding every line's points
/// and every marker with a margin.
fn equal_axes(lines: &[Line], markers: &[Marker]) -> (f64, f64, f64) {
    let mut xs: Vec<f64> = lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)).collect();
    let mut ys: Vec<f64> = lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)).collect();
    for m in markers {
        match *m {
            Marker::Cross(x, y, _) | Marker::Square(x, y, _) | Marker::Circle(x, y, _) => {
                xs.push(x);
                ys.push(y);
            }
            Marker::Load { x, y, r, .. } => {
                xs.extend([x - r, x + r]);
                ys.extend([y - r, y + r]);
            }
        }
    }
    let (x0, x1) = range(xs.into_iter(), 0.08);
    let (y0, y1) = range(ys.into_iter(), 0.08);
    let half = ((x1 - x0).max(y1 - y0)) / 2.0;
    ((x0 + x1) / 2.0, (y0 + y1) / 2.0, half)
}

/// A figure in the plane with equal axes (paths, poses).
pub fn plane(path: &Path, title: &str, lines: &[Line], markers: &[Marker]) -> Result<(), PlotError> {
    ensure_fonts();
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let root = root.titled(title, ("sans-serif", 26)).map_err(|e| draw_err(path, e))?;
    let (cx, cy, half) = equal_axes(lines, markers);
    let mut chart = ChartBuilder::on(&root)
        .margin(16)
        .x_label_area_size(46)
        .y_label_area_size(70)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(|e| draw_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    for m in markers {
        match *m {
            Marker::Cross(x, y, c) => {
                chart
                    .draw_series(std::iter::once(Cross::new((x, y), 7, c.stroke_width(2))))
                    .map_err(|e| draw_err(path, e))?;
            }
            Marker::Square(x, y, c) => {
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at((x, y)) + Rectangle::new([(-6, -6), (6, 6)], c.stroke_width(2)),
                    ))
                    .map_err(|e| draw_err(path, e))?;
            }
            Marker::Circle(x, y, c) => {
                chart
                    .draw_series(std::iter::once(Circle::new((x, y), 6, c.stroke_width(2))))
                    .map_err(|e| draw_err(path, e))?;
            }
            Marker::Load { x, y, r, theta } => {
                let outline: Vec<(f64, f64)> = (0..=96)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 96.0;
                        (x + r * a.cos(), y + r * a.sin())
                    })
                    .collect();
                chart
                    .draw_series(LineSeries::new(outline, INK.mix(0.6).stroke_width(1)))
                    .map_err(|e| draw_err(path, e))?;
                let bar = vec![(x, y), (x + r * 0.8 * theta.cos(), y + r * 0.8 * theta.sin())];
                chart.draw_series(LineSeries::new(bar, INK.stroke_width(3))).map_err(|e| draw_err(path, e))?;
            }
        }
    }
    for l in lines {
        let pts: Vec<_> = l.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        draw_line(&mut chart, l, pts, path)?;
    }
    if lines.iter().any(|l| !l.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| draw_err(path, e))?;
    }
    root.present().map_err(|e| draw_err(path, e))
}

/// A run directory's series, read back from its CSV files.
pub struct RunSeries {
    /// `load.csv`.
    pub load: Table,
    /// `robots.csv`.
    pub robots: Table,
    /// Number of robots.
    pub count: usize,
}

impl RunSeries {
    /// Reads `load.csv` and `robots.csv` from `dir`.
    pub fn read(dir: &Path) -> Result<Self, PlotError> {
        let rd = |name: &str| {
            let p = dir.join(name);
            Table::read(&p).map_err(|source| PlotError::Read { path: p.display().to_string(), source })
        };
        let load = rd("load.csv")?;
        let robots = rd("robots.csv")?;
        let count = robots.col("robot").iter().fold(0.0f64, |a, b| a.max(*b)) as usize;
        Ok(Self { load, robots, count })
    }

    /// Load column against time.
    pub fn load_xy(&self, col: &str) -> Vec<(f64, f64)> {
        self.load.col("t_s").iter().copied().zip(self.load.col(col).iter().copied()).collect()
    }

    /// `(f(row), g(row))` for robot `robot` (1-based).
    pub fn robot_map(&self, robot: usize, f: impl Fn(&dyn Fn(&str) -> f64) -> (f64, f64)) -> Vec<(f64, f64)> {
        let ids = self.robots.col("robot");
        let n = self.robots.rows();
        (0..n)
            .filter(|&r| ids[r] as usize == robot)
            .map(|r| {
                let get = |c: &str| self.robots.col(c)[r];
                f(&get)
            })
            .collect()
    }

    /// Robot column against time.
    pub fn robot_xy(&self, robot: usize, col: &str) -> Vec<(f64, f64)> {
        self.robot_map(robot, |g| (g("t_s"), g(col)))
    }
}

/// Robots drawn individually in the plots (more would be unreadable; the rest are summarized).
const MAX_DRAWN: usize = 8;

fn robot_label(i: usize) -> String {
    format!("robot {i}")
}

/// The row at which a path has covered half its length.
fn halfway(xs: &[f64], ys: &[f64]) -> usize {
    let step = |k: usize| (xs[k] - xs[k - 1]).hypot(ys[k] - ys[k - 1]);
    let total: f64 = (1..xs.len()).map(step).sum();
    let mut acc = 0.0;
    for k in 1..xs.len() {
        acc += step(k);
        if acc >= total / 2.0 {
            return k;
        }
    }
    0
}

/// The run's figures into `dir`: `motion.png` (Figs. 4, 7, 11), `path.png` (Figs. 5, 8, 10),
/// `forces.png` (Figs. 6, 9, 12) and `squeeze.png`. Returns the files written.
pub fn run_figures(dir: &Path, name: &str) -> Result<Vec<PathBuf>, PlotError> {
    let s = RunSeries::read(dir)?;
    let mut out = Vec::new();
    let drawn = s.count.min(MAX_DRAWN);

    let p = dir.join("motion.png");
    let axis = |col: &str, des: &str, unit: &str, scale: f64| {
        let sc = |v: Vec<(f64, f64)>| v.into_iter().map(|(t, y)| (t, y * scale)).collect();
        Panel::new(
            unit,
            vec![Line::solid("load", INK, sc(s.load_xy(col))), Line::dashed("desired", COLORS[1], sc(s.load_xy(des)))],
        )
    };
    panels(
        &p,
        &format!("{name}: load motion (actual solid, desired dashed)"),
        "time [s]",
        &[
            axis("theta", "theta_des", "θ [deg]", 180.0 / std::f64::consts::PI),
            axis("x", "x_des", "x [m]", 1.0),
            axis("y", "y_des", "y [m]", 1.0),
        ],
    )?;
    out.push(p);

    let p = dir.join("path.png");
    let mut lines = vec![
        Line::solid("load centre", INK, s.load.col("x").iter().copied().zip(s.load.col("y").iter().copied()).collect()),
        Line::dashed(
            "desired",
            COLORS[1],
            s.load.col("x_des").iter().copied().zip(s.load.col("y_des").iter().copied()).collect(),
        ),
    ];
    for i in 1..=drawn {
        lines.push(Line::solid(
            robot_label(i),
            COLORS[(i - 1) % COLORS.len()],
            s.robot_map(i, |g| (g("x_x"), g("x_y"))),
        ));
    }
    let (xs, ys) = (s.load.col("x"), s.load.col("y"));
    let r = s.robot_map(1, |g| (g("x_x") - xs[0], g("x_y") - ys[0])).first().map_or(0.1, |p| p.0.hypot(p.1));
    let markers: Vec<Marker> = [0, halfway(xs, ys), xs.len().saturating_sub(1)]
        .iter()
        .map(|&k| Marker::Load { x: xs[k], y: ys[k], r, theta: s.load.col("theta")[k] })
        .collect();
    plane(&p, &format!("{name}: paths in the plane"), &lines, &markers)?;
    out.push(p);

    let p = dir.join("forces.png");
    let mag = |i: usize| s.robot_map(i, |g| (g("t_s"), (g("f_x").powi(2) + g("f_y").powi(2)).sqrt()));
    let ang = |i: usize| s.robot_map(i, |g| (g("t_s"), g("contact_angle_deg")));
    panels(
        &p,
        &format!("{name}: contact forces"),
        "time [s]",
        &[
            Panel::new(
                "‖f_i‖ [N]",
                (1..=drawn).map(|i| Line::solid(robot_label(i), COLORS[(i - 1) % 8], mag(i))).collect(),
            ),
            Panel::new(
                "angle from normal [deg]",
                (1..=drawn).map(|i| Line::solid(robot_label(i), COLORS[(i - 1) % 8], ang(i))).collect(),
            ),
        ],
    )?;
    out.push(p);

    let p = dir.join("squeeze.png");
    let ferr = |i: usize| {
        s.robot_map(i, |g| {
            (
                g("t_s"),
                ((g("f_tau") - g("fsd_tau")).powi(2)
                    + (g("f_x") - g("fsd_x")).powi(2)
                    + (g("f_y") - g("fsd_y")).powi(2))
                .sqrt(),
            )
        })
    };
    panels(
        &p,
        &format!("{name}: force regulation"),
        "time [s]",
        &[
            Panel::new("‖f_s − f_sd‖ [N]", vec![Line::solid("squeeze error", INK, s.load_xy("squeeze_error_n"))]),
            Panel::new(
                "‖f_i − f_sd,i‖ [N]",
                (1..=drawn).map(|i| Line::solid(robot_label(i), COLORS[(i - 1) % 8], ferr(i))).collect(),
            ),
        ],
    )?;
    out.push(p);
    Ok(out)
}

/// Identification figures into `dir`: the first experiment's set points and steady state
/// (Fig. 2) and the singular values against the number of experiments (Figs. 3, 15).
pub fn identify_figures(dir: &Path, report: &IdentifyReport, radius_m: f64) -> Result<Vec<PathBuf>, PlotError> {
    let mut out = Vec::new();
    if let Some(e) = report.experiments.first() {
        let p = dir.join("identify_setpoints.png");
        let mut markers = Vec::new();
        for (i, ((f, d), x)) in e.feasible.iter().zip(&e.infeasible).zip(&e.steady).enumerate() {
            let c = COLORS[i % COLORS.len()];
            markers.push(Marker::Cross(f[1], f[2], c));
            markers.push(Marker::Square(d[1], d[2], c));
            markers.push(Marker::Circle(x[1], x[2], c));
        }
        markers.push(Marker::Load { x: e.load_pose[1], y: e.load_pose[2], r: radius_m, theta: e.load_pose[0] });
        plane(
            &p,
            &format!("{}: feasible × , infeasible □ , steady state ○ (σ = {} m)", report.scenario, report.sigma_m),
            &[],
            &markers,
        )?;
        out.push(p);
    }
    let p = dir.join("identify_singular_values.png");
    let dims = report.singular_values.last().map_or(0, Vec::len);
    let lines: Vec<Line> = (0..dims)
        .map(|j| {
            let pts = report
                .singular_values
                .iter()
                .enumerate()
                .filter_map(|(k, sv)| sv.get(j).map(|v| ((k + 1) as f64, *v)))
                .collect();
            Line::solid(format!("σ{}", j + 1), COLORS[j % COLORS.len()], pts)
        })
        .collect();
    panels(
        &p,
        &format!(
            "{}: singular values of K_p[Δx_1 … Δx_k] ({} found, {} expected)",
            report.scenario, report.squeeze_dim, report.expected_dim
        ),
        "experiments k",
        &[Panel { y_label: "singular value [N]".into(), lines, log_y: true, legend_left: false }],
    )?;
    out.push(p);
    Ok(out)
}

/// A latency percentile plot in the HdrHistogram convention: x = percentile on a "number of
/// nines" scale, y = latency on a log scale, one line per distribution.
pub fn percentile_plot(
    path: &Path,
    title: &str,
    hs: &[(&str, &cotransport_core::stats::LatencyHistogram)],
) -> Result<(), PlotError> {
    let lines = hs
        .iter()
        .enumerate()
        .map(|(i, (n, h))| {
            let pts = h
                .percentile_curve()
                .into_iter()
                .filter(|(_, p)| *p < 100.0)
                .map(|(v, p)| (-(1.0 - p / 100.0).log10(), v))
                .collect();
            Line::solid(*n, COLORS[i % COLORS.len()], pts)
        })
        .collect();
    panels(
        path,
        title,
        "percentile (1 = 90 %, 2 = 99 %, 3 = 99.9 %, 4 = 99.99 %)",
        &[Panel { y_label: "latency [µs]".into(), lines, log_y: true, legend_left: false }],
    )
}

/// The budget breakdown: stacked bars of the critical path's components at each percentile.
pub fn budget_plot(path: &Path, v: &cotransport_core::budget::BudgetVerdict) -> anyhow::Result<PathBuf> {
    use plotters::prelude::*;
    ensure_fonts();
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    type Pick = fn(&cotransport_core::stats::Percentiles) -> f64;
    let cols: [(&str, Pick); 4] = [("p50", |p| p.p50), ("p99", |p| p.p99), ("p99.9", |p| p.p999), ("max", |p| p.max)];
    let comps = [
        ("plant wake-up", &v.wake_us),
        ("plant work before publishing", &v.before_publish_us),
        ("slowest round trip", &v.round_trip_max_us),
    ];
    let top =
        cols.iter().map(|(_, f)| comps.iter().map(|(_, p)| f(p)).sum::<f64>()).fold(v.rule.budget_us, f64::max) * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Loop-timing budget: components of deadline → last command (budget {:.0} µs)", v.rule.budget_us),
            ("sans-serif", 22),
        )
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..4.0, 0.0..top)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(9)
        .x_label_formatter(&|x: &f64| {
            // Bars are centred on 0.5, 1.5, …: label those ticks only.
            let i: f64 = (*x - 0.5).round();
            if (*x - 0.5 - i).abs() < 1e-6 && i >= 0.0 {
                cols.get(i as usize).map_or(String::new(), |c| c.0.to_string())
            } else {
                String::new()
            }
        })
        .y_desc("µs (each component at that percentile, stacked)")
        .label_style(("sans-serif", 16))
        .draw()
        .map_err(|e| err(&e))?;
    for (ci, (_, f)) in cols.iter().enumerate() {
        let mut y0 = 0.0;
        for (k, (name, p)) in comps.iter().enumerate() {
            let y1 = y0 + f(p);
            let x0 = ci as f64 + 0.2;
            let s = chart
                .draw_series(std::iter::once(Rectangle::new([(x0, y0), (x0 + 0.6, y1)], COLORS[k].filled())))
                .map_err(|e| err(&e))?;
            if ci == 0 {
                let c = COLORS[k];
                s.label(*name).legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
            }
            y0 = y1;
        }
    }
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, v.rule.budget_us), (4.0, v.rule.budget_us)],
            RED.stroke_width(2),
        )))
        .map_err(|e| err(&e))?
        .label("budget")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(path.to_path_buf())
}
