//! guvsort's SVG figures, the one plotting module: a batch analysis (the histogram
//! of ln K with the fitted mixture components, and D vs A with each class's
//! collective fit line — the two panels of the paper's combined-fitting figure), a
//! measurement series (K per file and population), and line plots ([`line_plot`],
//! the bench report's latency and error curves). Plain SVG text, no dependencies,
//! opens in any browser.

use guvsort_core::analysis::{Analysis, Role};
use std::fmt::Write;

const W: f64 = 460.0;
const H: f64 = 340.0;
const M: (f64, f64, f64, f64) = (56.0, 16.0, 28.0, 48.0); // left, right, top, bottom
const COLORS: [&str; 8] = [
    "#888888", "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
];

struct Axes {
    x0: f64,
    y0: f64,
    xr: (f64, f64),
    yr: (f64, f64),
}

impl Axes {
    fn px(&self, x: f64) -> f64 {
        self.x0 + M.0 + (x - self.xr.0) / (self.xr.1 - self.xr.0) * (W - M.0 - M.1)
    }
    fn py(&self, y: f64) -> f64 {
        self.y0 + H - M.3 - (y - self.yr.0) / (self.yr.1 - self.yr.0) * (H - M.2 - M.3)
    }
    fn frame(
        &self,
        s: &mut String,
        title: &str,
        xlabel: &str,
        ylabel: &str,
        xticks: &[(f64, String)],
        yticks: &[(f64, String)],
    ) {
        let (l, r, t, b) = (
            self.x0 + M.0,
            self.x0 + W - M.1,
            self.y0 + M.2,
            self.y0 + H - M.3,
        );
        let _ = write!(
            s,
            r##"<rect x="{l:.1}" y="{t:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#333"/>"##,
            r - l,
            b - t
        );
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="13">{title}</text>"##,
            (l + r) / 2.0,
            self.y0 + 18.0
        );
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12">{xlabel}</text>"##,
            (l + r) / 2.0,
            b + 36.0
        );
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12" transform="rotate(-90 {:.1} {:.1})">{ylabel}</text>"##,
            self.x0 + 14.0,
            (t + b) / 2.0,
            self.x0 + 14.0,
            (t + b) / 2.0
        );
        for (v, label) in xticks {
            let x = self.px(*v);
            let _ = write!(
                s,
                r##"<line x1="{x:.1}" y1="{b:.1}" x2="{x:.1}" y2="{:.1}" stroke="#333"/><text x="{x:.1}" y="{:.1}" text-anchor="middle" font-size="10">{label}</text>"##,
                b + 4.0,
                b + 16.0
            );
        }
        for (v, label) in yticks {
            let y = self.py(*v);
            let _ = write!(
                s,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{l:.1}" y2="{y:.1}" stroke="#333"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{label}</text>"##,
                l - 4.0,
                l - 6.0,
                y + 3.0
            );
        }
    }
}

fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / n as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= n as f64)
        .unwrap_or(10.0 * mag);
    let mut v = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while v <= hi + 1e-12 * span {
        out.push(v);
        v += step;
    }
    out
}

/// A tick label: plain from 0.001 to 10⁵ (at most three decimals, none from 100),
/// else the power of ten.
pub fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Two significant digits, for K in N/m on the ln K axis.
fn fmt_sig(v: f64) -> String {
    if !(0.001..100.0).contains(&v) {
        format!("{v:.1e}")
    } else {
        let d = (1 - v.log10().floor() as i32).max(0) as usize;
        format!("{v:.d$}")
    }
}

fn normal_pdf(x: f64, m: f64, s: f64) -> f64 {
    (-(x - m) * (x - m) / (2.0 * s * s)).exp() / (s * (2.0 * std::f64::consts::PI).sqrt())
}

/// The figure as an SVG document.
pub fn render(a: &Analysis, title: &str) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"##,
        2.0 * W,
        H + 24.0
    );
    let _ = write!(
        s,
        r##"<text x="{}" y="16" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"##,
        W,
        xml_escape(title)
    );
    hist_panel(&mut s, a, 0.0, 20.0);
    scatter_panel(&mut s, a, W, 20.0);
    s.push_str("</svg>\n");
    s
}

fn xml_escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn class_color(a: &Analysis, c: usize) -> &'static str {
    match a.populations.get(c).map(|p| p.role) {
        Some(Role::Outlier) => COLORS[0],
        _ => vesicle_color(c),
    }
}

fn hist_panel(s: &mut String, a: &Analysis, x0: f64, y0: f64) {
    let xs: Vec<f64> = a
        .per_event
        .iter()
        .filter(|r| r.reject.is_none())
        .filter_map(|r| r.ln_k)
        .collect();
    if xs.is_empty() {
        return;
    }
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if hi - lo < 1e-9 {
        (lo - 1.0, hi + 1.0)
    } else {
        (lo, hi)
    };
    let bins = ((xs.len() as f64).sqrt().ceil() as usize).clamp(10, 80);
    let bw = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for &x in &xs {
        counts[(((x - lo) / bw) as usize).min(bins - 1)] += 1;
    }
    let n = xs.len() as f64;
    let dens: Vec<f64> = counts.iter().map(|&c| c as f64 / (n * bw)).collect();
    let mut ymax = dens.iter().copied().fold(0.0, f64::max);
    let grid: Vec<f64> = (0..=200)
        .map(|i| lo + (hi - lo) * i as f64 / 200.0)
        .collect();
    if let Some(g) = &a.model {
        for x in &grid {
            let t: f64 = (0..g.n_components())
                .map(|j| g.weights()[j] * normal_pdf(*x, g.means()[j], g.sds()[j]))
                .sum();
            ymax = ymax.max(t);
        }
    }
    let ax = Axes {
        x0,
        y0,
        xr: (lo, hi),
        yr: (0.0, ymax * 1.08),
    };
    let xt: Vec<(f64, String)> = nice_ticks(lo, hi, 6)
        .into_iter()
        .map(|v| (v, format!("{} ({})", fmt_tick(v), fmt_sig(v.exp()))))
        .collect();
    let yt: Vec<(f64, String)> = nice_ticks(0.0, ymax * 1.08, 5)
        .into_iter()
        .map(|v| (v, fmt_tick(v)))
        .collect();
    ax.frame(
        s,
        "direct law: ln K with mixture components",
        "ln K  (K in N/m)",
        "density",
        &xt,
        &yt,
    );
    for (i, d) in dens.iter().enumerate() {
        let (xa, xb) = (ax.px(lo + i as f64 * bw), ax.px(lo + (i + 1) as f64 * bw));
        let (ya, yb) = (ax.py(*d), ax.py(0.0));
        let _ = write!(
            s,
            r##"<rect x="{xa:.1}" y="{ya:.1}" width="{:.1}" height="{:.1}" fill="#cccccc" stroke="#999" stroke-width="0.5"/>"##,
            (xb - xa).max(0.5),
            (yb - ya).max(0.0)
        );
    }
    if let Some(g) = &a.model {
        for j in 0..g.n_components() {
            let pts: Vec<String> = grid
                .iter()
                .map(|x| {
                    format!(
                        "{:.1},{:.1}",
                        ax.px(*x),
                        ax.py(g.weights()[j] * normal_pdf(*x, g.means()[j], g.sds()[j]))
                    )
                })
                .collect();
            let _ = write!(
                s,
                r##"<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>"##,
                class_color(a, j),
                pts.join(" ")
            );
        }
    }
}

fn scatter_panel(s: &mut String, a: &Analysis, x0: f64, y0: f64) {
    let pts: Vec<(f64, f64, Option<usize>)> = a
        .per_event
        .iter()
        .filter(|r| r.reject.is_none())
        .filter_map(|r| Some((r.measured?.area_um, r.deform_corrected?, r.class)))
        .collect();
    if pts.is_empty() {
        return;
    }
    let (xl, xh) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p.0), h.max(p.0))
        });
    let (yl, yh) = pts
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p.1), h.max(p.1))
        });
    let pad = |l: f64, h: f64| {
        if h - l < 1e-12 {
            (l - 1.0, h + 1.0)
        } else {
            (l - 0.03 * (h - l), h + 0.03 * (h - l))
        }
    };
    let (xr, yr) = (pad(xl, xh), pad(yl, yh));
    let ax = Axes { x0, y0, xr, yr };
    let xt: Vec<(f64, String)> = nice_ticks(xr.0, xr.1, 6)
        .into_iter()
        .map(|v| (v, fmt_tick(v)))
        .collect();
    let yt: Vec<(f64, String)> = nice_ticks(yr.0, yr.1, 6)
        .into_iter()
        .map(|v| (v, fmt_tick(v)))
        .collect();
    ax.frame(
        s,
        "collective law: D vs A per class",
        "area A (µm²)",
        "deformation D (corrected)",
        &xt,
        &yt,
    );
    for (x, y, c) in &pts {
        let _ = write!(
            s,
            r##"<circle cx="{:.1}" cy="{:.1}" r="1.6" fill="{}" fill-opacity="0.55"/>"##,
            ax.px(*x),
            ax.py(*y),
            c.map_or("#000", |c| class_color(a, c))
        );
    }
    for (c, p) in a.populations.iter().enumerate() {
        if let (Some(sl), Some(ic)) = (p.slope, p.intercept) {
            let (ya, yb) = (sl * xr.0 + ic, sl * xr.1 + ic);
            let label = p
                .k_collective
                .map_or("K n/a".to_string(), |k| format!("K = {k:.3} N/m"));
            let _ = write!(
                s,
                r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"/>"##,
                ax.px(xr.0),
                ax.py(ya.clamp(yr.0, yr.1)),
                ax.px(xr.1),
                ax.py(yb.clamp(yr.0, yr.1)),
                class_color(a, c)
            );
            let _ = write!(
                s,
                r##"<text x="{:.1}" y="{:.1}" font-size="11" fill="{}">class {c}: {label}</text>"##,
                x0 + M.0 + 6.0,
                y0 + M.2 + 14.0 + 13.0 * c as f64,
                class_color(a, c)
            );
        }
    }
}

/// The series figure of `analyze` on many files: K (collective law, N/m, log axis)
/// with its 95 % CI per file (x, in input order) and population (a colour per class
/// index, as in a file's own figure; outlier classes grey; a legend names them). Files
/// without a K are named on the axis and marked "no K". Readable for about 30 files
/// (the width grows with the count).
pub fn render_series(rows: &[crate::series::SummaryRow], title: &str) -> String {
    // Each file (in input order) with its populations' rows, in class order (0 the
    // outlier class when there is one, then the vesicle classes by mean ln K): a
    // point's colour is its class's, as in a file's own figure, so that "class 2" is
    // the same colour in every file.
    let mut files: Vec<(&str, Vec<&crate::series::SummaryRow>)> = Vec::new();
    for r in rows {
        let at = match files.iter().position(|(f, _)| *f == r.file) {
            Some(at) => at,
            None => {
                files.push((&r.file, Vec::new()));
                files.len() - 1
            }
        };
        if r.role.is_some() {
            files[at].1.push(r);
        }
    }
    let is_outlier = |r: &crate::series::SummaryRow| r.role.as_deref() == Some("outlier");
    let legend: std::collections::BTreeSet<(usize, bool)> = files
        .iter()
        .flat_map(|(_, pops)| pops.iter().enumerate().map(|(c, r)| (c, is_outlier(r))))
        .collect();
    let (left, right, top, bottom) = (70.0, 20.0, 58.0, 150.0);
    let step = 28.0;
    let width = (left + right + step * files.len().max(1) as f64).max(340.0);
    let height = 438.0;
    let ks: Vec<f64> = rows
        .iter()
        .flat_map(|r| [r.k_collective, r.k_collective_lo, r.k_collective_hi])
        .flatten()
        .filter(|k| k.is_finite() && *k > 0.0)
        .collect();
    let (lo, hi) = if ks.is_empty() {
        (-3.0, 0.0)
    } else {
        let lo = ks.iter().copied().fold(f64::INFINITY, f64::min).log10();
        let hi = ks.iter().copied().fold(f64::NEG_INFINITY, f64::max).log10();
        ((lo - 0.1).floor().min(hi - 1.0), (hi + 0.1).ceil())
    };
    let py = |k: f64| top + (hi - k.log10()) / (hi - lo) * (height - top - bottom);
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif"><rect width="100%" height="100%" fill="white"/>"##
    );
    let _ = write!(
        s,
        r##"<text x="{:.1}" y="20" text-anchor="middle" font-size="14" font-weight="bold">{}</text>"##,
        width / 2.0,
        xml_escape(title)
    );
    let (l, r, t, b) = (left, width - right, top, height - bottom);
    // The legend: one entry per class present, in a row under the title.
    let mut lx = l;
    for &(c, outlier) in &legend {
        let (color, label) = if outlier {
            (COLORS[0], format!("class {c} (outlier)"))
        } else {
            (vesicle_color(c), format!("class {c}"))
        };
        let _ = write!(
            s,
            r##"<circle cx="{:.1}" cy="38" r="3" fill="{color}"/><text x="{:.1}" y="42" font-size="11">{label}</text>"##,
            lx + 4.0,
            lx + 11.0
        );
        lx += 18.0 + 6.5 * label.chars().count() as f64;
    }
    let _ = write!(
        s,
        r##"<rect x="{l:.1}" y="{t:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#333"/>"##,
        r - l,
        b - t
    );
    let _ = write!(
        s,
        r##"<text x="16" y="{:.1}" text-anchor="middle" font-size="12" transform="rotate(-90 16 {:.1})">K, collective law (N/m)</text>"##,
        (t + b) / 2.0,
        (t + b) / 2.0
    );
    let mut decade = lo.ceil() as i32;
    while f64::from(decade) <= hi + 1e-9 {
        let k = 10f64.powi(decade);
        let y = py(k);
        let _ = write!(
            s,
            r##"<line x1="{:.1}" y1="{y:.1}" x2="{r:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{}</text>"##,
            l - 4.0,
            l - 6.0,
            y + 3.0,
            fmt_tick(k)
        );
        decade += 1;
    }
    for (fi, (f, mine)) in files.iter().enumerate() {
        let x = l + step * (fi as f64 + 0.5);
        let name = std::path::Path::new(f)
            .file_name()
            .map_or((*f).to_string(), |n| n.to_string_lossy().into_owned());
        let _ = write!(
            s,
            r##"<text x="{x:.1}" y="{:.1}" text-anchor="end" font-size="10" transform="rotate(-60 {x:.1} {:.1})">{}</text>"##,
            b + 10.0,
            b + 10.0,
            xml_escape(&name)
        );
        if mine.iter().all(|r| r.k_collective.is_none()) {
            let _ = write!(
                s,
                r##"<text x="{x:.1}" y="{:.1}" text-anchor="middle" font-size="9" fill="#a00" transform="rotate(-90 {x:.1} {:.1})">no K</text>"##,
                b - 20.0,
                b - 20.0
            );
            continue;
        }
        let nk = mine.len() as f64;
        for (class, row) in mine.iter().enumerate() {
            let Some(k) = row.k_collective.filter(|&k| k > 0.0) else {
                continue;
            };
            let xx = x + (class as f64 - (nk - 1.0) / 2.0) * 6.0;
            let color = if is_outlier(row) {
                COLORS[0]
            } else {
                vesicle_color(class)
            };
            if let (Some(a), Some(c)) = (row.k_collective_lo, row.k_collective_hi) {
                if a > 0.0 && c > 0.0 {
                    let _ = write!(
                        s,
                        r##"<line x1="{xx:.1}" y1="{:.1}" x2="{xx:.1}" y2="{:.1}" stroke="{color}"/>"##,
                        py(a),
                        py(c)
                    );
                }
            }
            let _ = write!(
                s,
                r##"<circle cx="{xx:.1}" cy="{:.1}" r="3" fill="{color}"><title>{}: class {class} ({}) K = {} N/m</title></circle>"##,
                py(k),
                xml_escape(&name),
                row.role.as_deref().unwrap_or("?"),
                fmt_sig(k)
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// The colour of class `c` when it is a vesicle class (class 0 is one in a
/// one-component fit), in a file's figure ([`class_color`]) and in the series figure.
fn vesicle_color(c: usize) -> &'static str {
    COLORS[1 + (c % (COLORS.len() - 1))]
}

// ---------------------------------------------------------------------------------------
// Line plots (the bench report's figures)
// ---------------------------------------------------------------------------------------

/// The line plots' palette (the analysis figures keep grey for the outlier class).
const LINE_COLORS: [&str; 10] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf",
    "#7f7f7f", "#bcbd22",
];

/// A plotted series.
pub struct Series {
    pub name: String,
    pub pts: Vec<(f64, f64)>,
    pub dashed: bool,
    pub markers: bool,
}

/// Axis ticks: the decades on a log axis, [`nice_ticks`] on a linear one.
fn ticks(lo: f64, hi: f64, log: bool) -> Vec<f64> {
    if log {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        return (a..=b)
            .map(|e| 10f64.powi(e))
            .filter(|v| *v >= lo * 0.999 && *v <= hi * 1.001)
            .collect();
    }
    nice_ticks(lo, hi, 6)
}

/// A line plot with a legend on the right; log axes take positive values only.
pub fn line_plot(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    logx: bool,
    logy: bool,
    hline: Option<(f64, &str)>,
) -> String {
    let (w, h) = (820.0, 440.0);
    let (l, r, t, b) = (70.0, 560.0, 34.0, 390.0);
    let ok = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.pts.iter().copied())
        .filter(|&(x, y)| ok(x, logx) && ok(y, logy))
        .chain(
            hline
                .map(|(y, _)| (f64::NAN, y))
                .filter(|&(_, y)| ok(y, logy)),
        )
        .collect();
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif"><rect width="{w}" height="{h}" fill="white"/>"#
    );
    let _ = write!(
        s,
        r#"<text x="{:.1}" y="20" text-anchor="middle" font-size="14">{}</text>"#,
        (l + r) / 2.0,
        xml_escape(title)
    );
    if all.is_empty() {
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12">no data</text></svg>"#,
            (l + r) / 2.0,
            (t + b) / 2.0
        );
        return s;
    }
    let range = |vals: Vec<f64>, log: bool| {
        let (mut lo, mut hi) = vals
            .iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if !lo.is_finite() {
            lo = if log { 1.0 } else { 0.0 };
            hi = lo + 1.0;
        }
        if log {
            (
                10f64.powf(lo.log10().floor()),
                10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)),
            )
        } else {
            let pad = ((hi - lo) * 0.05).max(1e-9);
            (
                if lo >= 0.0 {
                    0.0f64.max(lo - pad)
                } else {
                    lo - pad
                },
                hi + pad,
            )
        }
    };
    let xr = range(all.iter().map(|p| p.0).collect(), logx);
    let yr = range(all.iter().map(|p| p.1).collect(), logy);
    let tx = |v: f64| if logx { v.log10() } else { v };
    let ty = |v: f64| if logy { v.log10() } else { v };
    let px = |x: f64| l + (tx(x) - tx(xr.0)) / (tx(xr.1) - tx(xr.0)) * (r - l);
    let py = |y: f64| b - (ty(y) - ty(yr.0)) / (ty(yr.1) - ty(yr.0)) * (b - t);
    let _ = write!(
        s,
        r##"<rect x="{l}" y="{t}" width="{}" height="{}" fill="none" stroke="#333"/>"##,
        r - l,
        b - t
    );
    for v in ticks(xr.0, xr.1, logx) {
        let x = px(v);
        let _ = write!(
            s,
            r##"<line x1="{x:.1}" y1="{b}" x2="{x:.1}" y2="{t}" stroke="#eee"/><text x="{x:.1}" y="{:.1}" text-anchor="middle" font-size="10">{}</text>"##,
            b + 14.0,
            fmt_tick(v)
        );
    }
    for v in ticks(yr.0, yr.1, logy) {
        let y = py(v);
        let _ = write!(
            s,
            r##"<line x1="{l}" y1="{y:.1}" x2="{r}" y2="{y:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{}</text>"##,
            l - 4.0,
            y + 3.0,
            fmt_tick(v)
        );
    }
    let _ = write!(
        s,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="12">{}</text>"#,
        (l + r) / 2.0,
        b + 34.0,
        xml_escape(xlabel)
    );
    let _ = write!(
        s,
        r#"<text x="16" y="{:.1}" text-anchor="middle" font-size="12" transform="rotate(-90 16 {:.1})">{}</text>"#,
        (t + b) / 2.0,
        (t + b) / 2.0,
        xml_escape(ylabel)
    );
    if let Some((y, label)) = hline.filter(|&(y, _)| ok(y, logy) && y >= yr.0 && y <= yr.1) {
        let yy = py(y);
        let _ = write!(
            s,
            r##"<line x1="{l}" y1="{yy:.1}" x2="{r}" y2="{yy:.1}" stroke="#000" stroke-dasharray="2,3"/><text x="{:.1}" y="{:.1}" text-anchor="end" font-size="10">{}</text>"##,
            r - 4.0,
            yy - 4.0,
            xml_escape(label)
        );
    }
    for (i, se) in series.iter().enumerate() {
        let c = LINE_COLORS[i % LINE_COLORS.len()];
        let pts: Vec<(f64, f64)> = se
            .pts
            .iter()
            .copied()
            .filter(|&(x, y)| ok(x, logx) && ok(y, logy))
            .collect();
        if !se.markers && pts.len() > 1 {
            let d: Vec<String> = pts
                .iter()
                .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
                .collect();
            let dash = if se.dashed {
                r#" stroke-dasharray="6,4""#
            } else {
                ""
            };
            let _ = write!(
                s,
                r#"<polyline points="{}" fill="none" stroke="{c}" stroke-width="1.6"{dash}/>"#,
                d.join(" ")
            );
        }
        for &(x, y) in &pts {
            let _ = write!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="{}" fill="{c}"/>"#,
                px(x),
                py(y),
                if se.markers { 3.5 } else { 2.0 }
            );
        }
        let ly = t + 8.0 + i as f64 * 16.0;
        let _ = write!(
            s,
            r#"<line x1="{:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{c}" stroke-width="2"{}/><text x="{:.1}" y="{:.1}" font-size="11">{}</text>"#,
            r + 12.0,
            r + 34.0,
            if se.dashed {
                r#" stroke-dasharray="6,4""#
            } else {
                ""
            },
            r + 40.0,
            ly + 4.0,
            xml_escape(&se.name)
        );
    }
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series figure colours a point by its class, as a file's own figure does
    /// (class 2 green in every file, whatever other classes have a K; a one-component
    /// fit's class 0 is a vesicle, red, not the outlier grey), names every class drawn
    /// in its legend, labels the decades plainly and marks a file without K.
    #[test]
    fn series_points_take_their_class_colour() {
        use crate::series::SummaryRow;
        let row = |file: &str, role: &str, k: Option<f64>| SummaryRow {
            file: file.into(),
            role: Some(role.into()),
            k_collective: k,
            k_collective_lo: k.map(|k| k * 0.8),
            k_collective_hi: k.map(|k| k * 1.25),
            ..SummaryRow::default()
        };
        let rows = vec![
            row("a.rtdc", "outlier", Some(0.05)),
            row("a.rtdc", "vesicle", Some(0.2)),
            row("a.rtdc", "vesicle", Some(2.5)),
            // The outlier class without K: the vesicles keep their classes' colours.
            row("b.rtdc", "outlier", None),
            row("b.rtdc", "vesicle", Some(0.19)),
            row("b.rtdc", "vesicle", Some(2.4)),
            row("c.rtdc", "vesicle", Some(0.3)),
            SummaryRow {
                file: "d.rtdc".into(),
                error: Some("no event passed the filters".into()),
                exit_code: 4,
                ..SummaryRow::default()
            },
        ];
        let svg = render_series(&rows, "t");
        let fill_of = |title: &str| {
            let at = svg
                .find(title)
                .unwrap_or_else(|| panic!("no point {title}"));
            let circle = svg[..at].rfind("<circle").unwrap();
            let f = svg[circle..].find("fill=\"").unwrap() + circle + 6;
            svg[f..f + 7].to_string()
        };
        assert_eq!(fill_of("a.rtdc: class 0 (outlier)"), COLORS[0]);
        assert_eq!(fill_of("a.rtdc: class 1 (vesicle)"), vesicle_color(1));
        assert_eq!(fill_of("a.rtdc: class 2 (vesicle)"), vesicle_color(2));
        assert_eq!(fill_of("b.rtdc: class 1 (vesicle)"), vesicle_color(1));
        assert_eq!(fill_of("b.rtdc: class 2 (vesicle)"), vesicle_color(2));
        assert_eq!(fill_of("c.rtdc: class 0 (vesicle)"), vesicle_color(0));
        assert!(!svg.contains("b.rtdc: class 0"), "no K, no point");
        for label in ["class 0 (outlier)<", "class 0<", "class 1<", "class 2<"] {
            assert!(svg.contains(&format!(">{label}")), "legend {label}");
        }
        for decade in [">0.01<", ">0.1<", ">1<", ">10<"] {
            assert!(svg.contains(decade), "{decade}");
        }
        assert!(!svg.contains("e1<") && !svg.contains("e2<"));
        assert!(svg.contains(">d.rtdc<") && svg.contains(">no K<"));
    }

    #[test]
    fn ticks_are_round_and_cover() {
        assert_eq!(
            nice_ticks(0.0, 10.0, 5),
            vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
        );
        let t = nice_ticks(-3.3, 1.2, 6);
        assert_eq!(t.first().copied(), Some(-3.0));
        assert!(t
            .iter()
            .all(|v| (*v * 2.0).fract().abs() < 1e-9 || (*v).fract().abs() < 1e-9));
        assert_eq!(fmt_tick(0.25), "0.25");
        assert_eq!(fmt_tick(0.001), "0.001");
        assert_eq!(fmt_tick(2.0), "2");
        assert_eq!(fmt_tick(-3.5), "-3.5");
        assert_eq!(fmt_tick(40_000.0), "40000");
        assert_eq!(fmt_tick(1e-4), "1e-4");
        assert_eq!(fmt_tick(1e6), "1e6");
        assert_eq!(fmt_sig(54.598), "55");
        assert_eq!(fmt_sig(7.389), "7.4");
        assert_eq!(fmt_sig(0.135), "0.14");
    }
}
