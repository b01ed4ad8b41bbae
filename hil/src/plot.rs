//! # plot — dependency-free SVG plots for the reports
//!
//! ## Overview
//! Line plots with axes, "nice" ticks, labels, a legend, several series (solid or dashed) and 2-D
//! obstacles (filled circles and rectangles), written as a self-contained SVG string. The report
//! plots are built on [`line_plot`] / [`panels_plot`]: [`top_view`] (x-y, equal aspect, reference
//! vs planned vs flown with obstacles), [`altitude_plot`] (z vs t) and [`limits_plot`] (|v| and |a|
//! vs t with their limits as dashed lines).
//!
//! Non-finite points are skipped (a series is split there); empty series are listed in the legend
//! but draw nothing. All numbers written are finite, so the SVG always parses.

mod svg;

pub use svg::{check_well_formed, SvgSummary};

use std::fmt::Write as _;

/// One data series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// (x, y) points in data units.
    pub points: Vec<(f64, f64)>,
    /// SVG colour (`"#1f77b4"`, `"black"`, ...).
    pub color: String,
    /// Dashed line.
    pub dashed: bool,
}

impl Series {
    /// A solid series.
    pub fn new(name: &str, points: Vec<(f64, f64)>, color: &str) -> Self {
        Self {
            name: name.to_string(),
            points,
            color: color.to_string(),
            dashed: false,
        }
    }

    /// The same series, dashed.
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
}

/// A 2-D obstacle drawn filled under the series (data units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle2d {
    /// A circle (a cylinder seen from above).
    Circle {
        /// Centre x.
        x: f64,
        /// Centre y.
        y: f64,
        /// Radius.
        r: f64,
    },
    /// An axis-aligned rectangle (a box seen from above).
    Rect {
        /// Smallest x.
        x_min: f64,
        /// Smallest y.
        y_min: f64,
        /// Largest x.
        x_max: f64,
        /// Largest y.
        y_max: f64,
    },
}

/// One plot area of a figure.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Panel {
    /// Panel title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Series, drawn in order.
    pub series: Vec<Series>,
    /// Obstacles, drawn first.
    pub obstacles: Vec<Obstacle2d>,
    /// Same scale on both axes (top views).
    pub equal_aspect: bool,
}

/// Colours the report plots use.
pub mod colors {
    /// Reference (imagined) path.
    pub const REFERENCE: &str = "#7f7f7f";
    /// Planned trajectory / setpoints.
    pub const PLANNED: &str = "#1f77b4";
    /// Flown path.
    pub const FLOWN: &str = "#ff7f0e";
    /// Limits.
    pub const LIMIT: &str = "#d62728";
    /// Obstacles.
    pub const OBSTACLE: &str = "#8c8c8c";
}

const WIDTH: f64 = 720.0;
const PANEL_HEIGHT: f64 = 420.0;
const MARGIN_L: f64 = 70.0;
const MARGIN_R: f64 = 20.0;
const MARGIN_T: f64 = 36.0;
const MARGIN_B: f64 = 50.0;

/// A single-panel line plot.
pub fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    obstacles: &[Obstacle2d],
) -> String {
    panels_plot(
        "",
        &[Panel {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: y_label.to_string(),
            series: series.to_vec(),
            obstacles: obstacles.to_vec(),
            equal_aspect: false,
        }],
    )
}

/// Top view (x-y, equal aspect): reference, planned and flown paths with obstacles.
pub fn top_view(
    title: &str,
    reference: &[(f64, f64)],
    planned: &[(f64, f64)],
    flown: &[(f64, f64)],
    obstacles: &[Obstacle2d],
) -> String {
    panels_plot(
        "",
        &[Panel {
            title: title.to_string(),
            x_label: "x east (m)".to_string(),
            y_label: "y north (m)".to_string(),
            series: vec![
                Series::new("reference", reference.to_vec(), colors::REFERENCE).dashed(),
                Series::new("planned", planned.to_vec(), colors::PLANNED),
                Series::new("flown", flown.to_vec(), colors::FLOWN),
            ],
            obstacles: obstacles.to_vec(),
            equal_aspect: true,
        }],
    )
}

/// Altitude (z up, m) against time (s): reference, planned and flown.
pub fn altitude_plot(
    title: &str,
    reference: &[(f64, f64)],
    planned: &[(f64, f64)],
    flown: &[(f64, f64)],
) -> String {
    line_plot(
        title,
        "t (s)",
        "z up (m)",
        &[
            Series::new("reference", reference.to_vec(), colors::REFERENCE).dashed(),
            Series::new("planned", planned.to_vec(), colors::PLANNED),
            Series::new("flown", flown.to_vec(), colors::FLOWN),
        ],
        &[],
    )
}

/// Speed and acceleration magnitudes against time, each with its limit as a dashed line: two
/// panels, |v| above |a|. Each input is a list of (label, (t_s, value) points) series.
pub fn limits_plot(
    title: &str,
    speed: &[(&str, Vec<(f64, f64)>)],
    v_max_mps: f64,
    accel: &[(&str, Vec<(f64, f64)>)],
    a_max_mps2: f64,
) -> String {
    const PALETTE: [&str; 4] = [colors::FLOWN, colors::PLANNED, "#2ca02c", "#9467bd"];
    let panel = |name: &str, unit: &str, data: &[(&str, Vec<(f64, f64)>)], limit: f64| {
        let (t0, t1) = data
            .iter()
            .flat_map(|(_, p)| p.iter().map(|q| q.0))
            .filter(|t| t.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                (a.min(t), b.max(t))
            });
        let mut series: Vec<Series> = data
            .iter()
            .enumerate()
            .map(|(i, (label, pts))| Series::new(label, pts.clone(), PALETTE[i % PALETTE.len()]))
            .collect();
        if t0.is_finite() && limit.is_finite() {
            series.push(
                Series::new(
                    &format!("limit {limit} {unit}"),
                    vec![(t0, limit), (t1, limit)],
                    colors::LIMIT,
                )
                .dashed(),
            );
        }
        Panel {
            title: name.to_string(),
            x_label: "t (s)".to_string(),
            y_label: format!("{name} ({unit})"),
            series,
            obstacles: Vec::new(),
            equal_aspect: false,
        }
    };
    panels_plot(
        title,
        &[
            panel("|v|", "m/s", speed, v_max_mps),
            panel("|a|", "m/s^2", accel, a_max_mps2),
        ],
    )
}

/// Escapes text for SVG.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A "nice" tick step (1, 2 or 5 times a power of ten) for about `target` ticks over `range`.
fn nice_step(range: f64, target: f64) -> f64 {
    let raw = range / target;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let nice = if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

/// Data bounds of a panel (series and obstacles), padded, never empty.
fn bounds(p: &Panel) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut add = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() {
            b = (b.0.min(x), b.1.max(x), b.2.min(y), b.3.max(y));
        }
    };
    for s in &p.series {
        for &(x, y) in &s.points {
            add(x, y);
        }
    }
    for o in &p.obstacles {
        match *o {
            Obstacle2d::Circle { x, y, r } => {
                add(x - r, y - r);
                add(x + r, y + r);
            }
            Obstacle2d::Rect {
                x_min,
                y_min,
                x_max,
                y_max,
            } => {
                add(x_min, y_min);
                add(x_max, y_max);
            }
        }
    }
    if !b.0.is_finite() {
        return (0.0, 1.0, 0.0, 1.0);
    }
    let widen = |lo: f64, hi: f64| {
        let span = hi - lo;
        let pad = if span > 1e-9 {
            0.05 * span
        } else {
            0.5_f64.max(lo.abs() * 0.05)
        };
        (lo - pad, hi + pad)
    };
    let (x0, x1) = widen(b.0, b.1);
    let (y0, y1) = widen(b.2, b.3);
    (x0, x1, y0, y1)
}

/// Writes one panel into `out` with its plot area at (`left`, `top`, `w`, `h`) pixels.
fn draw_panel(out: &mut String, p: &Panel, clip_id: usize, top: f64, h_total: f64) {
    let left = MARGIN_L;
    let w = WIDTH - MARGIN_L - MARGIN_R;
    let ptop = top + MARGIN_T;
    let h = h_total - MARGIN_T - MARGIN_B;
    let (mut x0, mut x1, mut y0, mut y1) = bounds(p);
    if p.equal_aspect {
        // Same metres per pixel on both axes: widen the tighter axis about its centre.
        let sx = (x1 - x0) / w;
        let sy = (y1 - y0) / h;
        if sx > sy {
            let c = 0.5 * (y0 + y1);
            y0 = c - 0.5 * sx * h;
            y1 = c + 0.5 * sx * h;
        } else {
            let c = 0.5 * (x0 + x1);
            x0 = c - 0.5 * sy * w;
            x1 = c + 0.5 * sy * w;
        }
    }
    let px = |x: f64| left + (x - x0) / (x1 - x0) * w;
    let py = |y: f64| ptop + h - (y - y0) / (y1 - y0) * h;
    let _ = writeln!(
        out,
        r##"<rect x="{left:.2}" y="{ptop:.2}" width="{w:.2}" height="{h:.2}" fill="white" stroke="#333333" stroke-width="1"/>"##
    );
    let _ = writeln!(
        out,
        r#"<clipPath id="clip{clip_id}"><rect x="{left:.2}" y="{ptop:.2}" width="{w:.2}" height="{h:.2}"/></clipPath>"#
    );
    // Ticks and grid.
    let xs = nice_step(x1 - x0, 6.0);
    let ys = nice_step(y1 - y0, 5.0);
    let mut k = (x0 / xs).ceil();
    while k * xs <= x1 + 1e-9 * xs {
        let x = k * xs;
        let xp = px(x);
        let _ = writeln!(
            out,
            r##"<line x1="{xp:.2}" y1="{ptop:.2}" x2="{xp:.2}" y2="{:.2}" stroke="#e5e5e5" stroke-width="1"/>"##,
            ptop + h
        );
        let _ = writeln!(
            out,
            r#"<text x="{xp:.2}" y="{:.2}" font-size="11" text-anchor="middle">{}</text>"#,
            ptop + h + 15.0,
            fmt_tick(x, xs)
        );
        k += 1.0;
    }
    let mut k = (y0 / ys).ceil();
    while k * ys <= y1 + 1e-9 * ys {
        let y = k * ys;
        let yp = py(y);
        let _ = writeln!(
            out,
            r##"<line x1="{left:.2}" y1="{yp:.2}" x2="{:.2}" y2="{yp:.2}" stroke="#e5e5e5" stroke-width="1"/>"##,
            left + w
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.2}" y="{:.2}" font-size="11" text-anchor="end">{}</text>"#,
            left - 6.0,
            yp + 4.0,
            fmt_tick(y, ys)
        );
        k += 1.0;
    }
    // Labels.
    let _ = writeln!(
        out,
        r#"<text x="{:.2}" y="{:.2}" font-size="14" text-anchor="middle" font-weight="bold">{}</text>"#,
        left + 0.5 * w,
        top + 22.0,
        esc(&p.title)
    );
    let _ = writeln!(
        out,
        r#"<text x="{:.2}" y="{:.2}" font-size="12" text-anchor="middle">{}</text>"#,
        left + 0.5 * w,
        ptop + h + 36.0,
        esc(&p.x_label)
    );
    let (lx, ly) = (18.0, ptop + 0.5 * h);
    let _ = writeln!(
        out,
        r#"<text x="{lx:.2}" y="{ly:.2}" font-size="12" text-anchor="middle" transform="rotate(-90 {lx:.2} {ly:.2})">{}</text>"#,
        esc(&p.y_label)
    );
    // Obstacles, then series, clipped to the plot area.
    let _ = writeln!(out, r#"<g clip-path="url(#clip{clip_id})">"#);
    for o in &p.obstacles {
        match *o {
            Obstacle2d::Circle { x, y, r } if x.is_finite() && y.is_finite() && r.is_finite() => {
                let _ = writeln!(
                    out,
                    r#"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="{}" fill-opacity="0.6"/>"#,
                    px(x),
                    py(y),
                    (r.abs() / (x1 - x0) * w),
                    colors::OBSTACLE
                );
            }
            Obstacle2d::Rect {
                x_min,
                y_min,
                x_max,
                y_max,
            } if [x_min, y_min, x_max, y_max].iter().all(|v| v.is_finite()) => {
                let (a, b) = (px(x_min.min(x_max)), px(x_min.max(x_max)));
                let (c, d) = (py(y_min.max(y_max)), py(y_min.min(y_max)));
                let _ = writeln!(
                    out,
                    r#"<rect x="{a:.2}" y="{c:.2}" width="{:.2}" height="{:.2}" fill="{}" fill-opacity="0.6"/>"#,
                    b - a,
                    d - c,
                    colors::OBSTACLE
                );
            }
            _ => {}
        }
    }
    for s in &p.series {
        let dash = if s.dashed {
            r#" stroke-dasharray="6 4""#
        } else {
            ""
        };
        for run in s
            .points
            .split(|(x, y)| !(x.is_finite() && y.is_finite()))
            .filter(|r| !r.is_empty())
        {
            let mut pts = String::with_capacity(run.len() * 16);
            for &(x, y) in run {
                let _ = write!(pts, "{:.2},{:.2} ", px(x), py(y));
            }
            let _ = writeln!(
                out,
                r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="1.8"{dash}/>"#,
                pts.trim_end(),
                esc(&s.color)
            );
        }
    }
    out.push_str("</g>\n");
    // Legend, top right inside the plot area.
    let lw = 16.0
        + 7.0
            * p.series
                .iter()
                .map(|s| s.name.chars().count())
                .max()
                .unwrap_or(0) as f64
        + 28.0;
    let lx = left + w - lw - 8.0;
    let ly = ptop + 8.0;
    let _ = writeln!(
        out,
        r##"<rect x="{lx:.2}" y="{ly:.2}" width="{lw:.2}" height="{:.2}" fill="white" fill-opacity="0.85" stroke="#999999"/>"##,
        8.0 + 16.0 * p.series.len() as f64
    );
    for (i, s) in p.series.iter().enumerate() {
        let y = ly + 14.0 + 16.0 * i as f64;
        let dash = if s.dashed {
            r#" stroke-dasharray="6 4""#
        } else {
            ""
        };
        let _ = writeln!(
            out,
            r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="{}" stroke-width="2"{dash}/>"#,
            lx + 6.0,
            y - 4.0,
            lx + 30.0,
            y - 4.0,
            esc(&s.color)
        );
        let _ = writeln!(
            out,
            r#"<text x="{:.2}" y="{y:.2}" font-size="11">{}</text>"#,
            lx + 36.0,
            esc(&s.name)
        );
    }
}

/// Tick label with as many decimals as the step needs.
fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// A figure of panels stacked vertically, with an optional overall title.
pub fn panels_plot(title: &str, panels: &[Panel]) -> String {
    let head = if title.is_empty() { 0.0 } else { 30.0 };
    let height = head + PANEL_HEIGHT * panels.len().max(1) as f64;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH:.0}" height="{height:.0}" viewBox="0 0 {WIDTH:.0} {height:.0}" font-family="sans-serif">"#
    );
    let _ = writeln!(
        out,
        r#"<rect x="0" y="0" width="{WIDTH:.0}" height="{height:.0}" fill="white"/>"#
    );
    if !title.is_empty() {
        let _ = writeln!(
            out,
            r#"<text x="{:.2}" y="22" font-size="16" text-anchor="middle" font-weight="bold">{}</text>"#,
            0.5 * WIDTH,
            esc(title)
        );
    }
    for (i, p) in panels.iter().enumerate() {
        draw_panel(&mut out, p, i, head + PANEL_HEIGHT * i as f64, PANEL_HEIGHT);
    }
    out.push_str("</svg>\n");
    out
}
