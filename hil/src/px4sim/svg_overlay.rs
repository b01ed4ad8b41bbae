//! A tiny SVG line-plot writer for the calibration overlay (no plotting dependency).

use super::response_data::Trace;
use std::fmt::Write as _;

/// One line: name, CSS colour, points (x, y) in data units.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Stroke colour, e.g. `#1f77b4`.
    pub color: String,
    /// Points in data units.
    pub points: Vec<(f64, f64)>,
}

/// One panel: title, axis labels, lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Title above the panel.
    pub title: String,
    /// x axis label.
    pub x_label: String,
    /// y axis label.
    pub y_label: String,
    /// Lines.
    pub series: Vec<Series>,
    /// Same scale on both axes (top views).
    pub equal_aspect: bool,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Renders panels stacked vertically, each `w` x `h` pixels, into an SVG document.
pub fn render(panels: &[Panel], w: f64, h: f64) -> String {
    let (ml, mr, mt, mb) = (60.0, 20.0, 30.0, 40.0);
    let total_h = h * panels.len() as f64;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{total_h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    for (pi, p) in panels.iter().enumerate() {
        let oy = pi as f64 * h;
        let pts = p
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|(x, y)| x.is_finite() && y.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            continue;
        }
        if x1 - x0 < 1e-9 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-9 {
            y1 = y0 + 1.0;
        }
        let (pw, ph) = (w - ml - mr, h - mt - mb);
        let (mut sx, mut sy) = (pw / (x1 - x0), ph / (y1 - y0));
        if p.equal_aspect {
            let k = sx.min(sy);
            sx = k;
            sy = k;
        }
        let px = |x: f64| ml + (x - x0) * sx;
        let py = |y: f64| oy + mt + ph - (y - y0) * sy;
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" font-weight="bold">{}</text>"#,
            ml,
            oy + 18.0,
            esc(&p.title)
        );
        let _ = writeln!(
            s,
            r##"<rect x="{ml}" y="{}" width="{pw}" height="{ph}" fill="none" stroke="#888"/>"##,
            oy + mt
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}">{}</text>"#,
            ml + pw / 2.0 - 30.0,
            oy + h - 8.0,
            esc(&p.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text x="12" y="{}" transform="rotate(-90 12 {})">{}</text>"#,
            oy + mt + ph / 2.0 + 30.0,
            oy + mt + ph / 2.0 + 30.0,
            esc(&p.y_label)
        );
        for (label, v, is_x) in [
            (x0, x0, true),
            (x1, x1, true),
            (y0, y0, false),
            (y1, y1, false),
        ] {
            if is_x {
                let _ = writeln!(
                    s,
                    r#"<text x="{}" y="{}" font-size="10">{:.1}</text>"#,
                    px(v) - 8.0,
                    oy + mt + ph + 12.0,
                    label
                );
            } else {
                let _ = writeln!(
                    s,
                    r#"<text x="{}" y="{}" font-size="10">{:.1}</text>"#,
                    ml - 40.0,
                    py(v) + 4.0,
                    label
                );
            }
        }
        for (si, ser) in p.series.iter().enumerate() {
            let mut d = String::new();
            for &(x, y) in ser
                .points
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
            {
                let _ = write!(d, "{:.1},{:.1} ", px(x), py(y));
            }
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{}" stroke-width="1.2" points="{}"/>"#,
                esc(&ser.color),
                d.trim_end()
            );
            let ly = oy + mt + 14.0 + 14.0 * si as f64;
            let _ = writeln!(
                s,
                r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{}" stroke-width="2"/><text x="{}" y="{}">{}</text>"#,
                ml + pw - 150.0,
                ml + pw - 130.0,
                esc(&ser.color),
                ml + pw - 125.0,
                ly + 4.0,
                esc(&ser.name)
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

fn thin<T: Copy>(v: &[T], every: usize) -> impl Iterator<Item = T> + '_ {
    v.iter().step_by(every.max(1)).copied()
}

/// The calibration overlay: real PX4 SITL vs simulated PX4 over `[t0_s, t1_s]` (seconds since
/// ARM): top view (east vs north), height, x and y over time, and yaw.
pub fn overlay(real: &Trace, sim: &Trace, t0_s: f64, t1_s: f64) -> String {
    let win = |t: f64| t >= t0_s && t <= t1_s;
    let pos = |tr: &Trace| -> Vec<(f64, [f64; 3])> {
        tr.pos.iter().filter(|(t, _)| win(*t)).copied().collect()
    };
    let (rp, sp) = (pos(real), pos(sim));
    let line = |name: &str, color: &str, pts: Vec<(f64, f64)>| Series {
        name: name.into(),
        color: color.into(),
        points: pts,
    };
    let (rc, sc) = ("#555555", "#d62728");
    let top = Panel {
        title: "top view (NED: north up, east right)".into(),
        x_label: "y east [m]".into(),
        y_label: "x north [m]".into(),
        series: vec![
            line(
                "real PX4 SITL",
                rc,
                thin(&rp, 1).map(|(_, p)| (p[1], p[0])).collect(),
            ),
            line(
                "simulated",
                sc,
                thin(&sp, 1).map(|(_, p)| (p[1], p[0])).collect(),
            ),
        ],
        equal_aspect: true,
    };
    let over_t = |k: usize, title: &str, label: &str, sign: f64| Panel {
        title: title.into(),
        x_label: "t since ARM [s]".into(),
        y_label: label.into(),
        series: vec![
            line(
                "real PX4 SITL",
                rc,
                rp.iter().map(|(t, p)| (*t, sign * p[k])).collect(),
            ),
            line(
                "simulated",
                sc,
                sp.iter().map(|(t, p)| (*t, sign * p[k])).collect(),
            ),
        ],
        equal_aspect: false,
    };
    let yaw =
        |tr: &Trace| -> Vec<(f64, f64)> { thin(&tr.yaw_deg, 2).filter(|(t, _)| win(*t)).collect() };
    let yaw_panel = Panel {
        title: "yaw".into(),
        x_label: "t since ARM [s]".into(),
        y_label: "yaw [deg]".into(),
        series: vec![
            line("real PX4 SITL", rc, yaw(real)),
            line("simulated", sc, yaw(sim)),
        ],
        equal_aspect: false,
    };
    let panels = [
        top,
        over_t(2, "height (−z)", "height [m]", -1.0),
        over_t(0, "x (north)", "x [m]", 1.0),
        over_t(1, "y (east)", "y [m]", 1.0),
        yaw_panel,
    ];
    render(&panels, 900.0, 320.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_one_polyline_per_series() {
        let panel = Panel {
            title: "a<b".into(),
            x_label: "t".into(),
            y_label: "z".into(),
            series: vec![
                Series {
                    name: "one".into(),
                    color: "#f00".into(),
                    points: vec![(0.0, 0.0), (1.0, 2.0)],
                },
                Series {
                    name: "two".into(),
                    color: "#00f".into(),
                    points: vec![(0.0, 1.0), (1.0, f64::NAN)],
                },
            ],
            equal_aspect: false,
        };
        let svg = render(&[panel], 400.0, 300.0);
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(svg.contains("a&lt;b"));
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
    }
}
