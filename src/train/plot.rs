//! A small line-chart renderer for loss curves (no plotting crate): axes,
//! tick marks with numeric labels in a built-in 3×5 pixel font, one
//! polyline per series, log-scaled y when the values span more than a
//! factor of 20. Output through `render::png_io` (atomic PNG).

use std::path::Path;

use anyhow::bail;

use crate::render::Image;

/// One curve: (x, y) points in x order, drawn in `color`.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub color: [u8; 3],
    pub points: Vec<(f64, f64)>,
}

const WIDTH: u32 = 720;
const HEIGHT: u32 = 400;
const LEFT: i64 = 70;
const RIGHT: i64 = 20;
const TOP: i64 = 20;
const BOTTOM: i64 = 36;
const FONT_SCALE: i64 = 2;
const AXIS: [u8; 3] = [40, 40, 40];
const GRID: [u8; 3] = [225, 225, 225];

/// Mapping of data coordinates to pixels.
struct Frame {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    log_y: bool,
}

impl Frame {
    fn fy(&self, y: f64) -> f64 {
        if self.log_y {
            y.max(f64::MIN_POSITIVE).log10()
        } else {
            y
        }
    }
    fn px(&self, x: f64) -> i64 {
        let w = (WIDTH as i64 - LEFT - RIGHT) as f64;
        LEFT + ((x - self.x0) / (self.x1 - self.x0) * w).round() as i64
    }
    fn py(&self, y: f64) -> i64 {
        let h = (HEIGHT as i64 - TOP - BOTTOM) as f64;
        let (a, b) = (self.fy(self.y0), self.fy(self.y1));
        HEIGHT as i64 - BOTTOM - ((self.fy(y) - a) / (b - a) * h).round() as i64
    }
}

/// Renders the series into a chart image. Non-finite points are skipped;
/// at least one finite point is needed.
pub fn line_chart(series: &[Series]) -> anyhow::Result<Image> {
    let finite = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite();
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied().filter(finite))
        .collect();
    if pts.is_empty() {
        bail!(
            "loss chart: no finite points in {} series ({})",
            series.len(),
            series
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let (mut x0, mut x1) = min_max(pts.iter().map(|p| p.0));
    let (mut y0, mut y1) = min_max(pts.iter().map(|p| p.1));
    let log_y = y0 > 0.0 && y1 / y0 > 20.0;
    if x1 <= x0 {
        x0 -= 0.5;
        x1 += 0.5;
    }
    if log_y {
        y0 = 10f64.powf(y0.log10().floor());
        y1 = 10f64.powf(y1.log10().ceil());
    } else {
        let pad = if y1 > y0 {
            0.05 * (y1 - y0)
        } else {
            0.5 * y0.abs().max(1e-3)
        };
        y0 -= pad;
        y1 += pad;
    }
    let f = Frame {
        x0,
        x1,
        y0,
        y1,
        log_y,
    };
    let mut img = Image::filled(WIDTH, HEIGHT, [255, 255, 255]);
    let (left, right) = (LEFT, WIDTH as i64 - RIGHT);
    let (top, bottom) = (TOP, HEIGHT as i64 - BOTTOM);

    // y ticks: decades on a log axis, 5 even steps otherwise.
    let yticks: Vec<f64> = if log_y {
        let (a, b) = (y0.log10().round() as i32, y1.log10().round() as i32);
        (a..=b).map(|e| 10f64.powi(e)).collect()
    } else {
        (0..=4).map(|i| y0 + (y1 - y0) * i as f64 / 4.0).collect()
    };
    for &t in &yticks {
        let y = f.py(t);
        line(&mut img, left, y, right, y, GRID);
        line(&mut img, left - 4, y, left, y, AXIS);
        let label = tick_label(t);
        let w = text_width(&label);
        text(&mut img, left - 8 - w, y - 2 * FONT_SCALE - 1, &label, AXIS);
    }
    for i in 0..=4 {
        let t = x0 + (x1 - x0) * i as f64 / 4.0;
        let x = f.px(t);
        line(&mut img, x, top, x, bottom, GRID);
        line(&mut img, x, bottom, x, bottom + 4, AXIS);
        let label = tick_label(t);
        let w = text_width(&label);
        text(&mut img, x - w / 2, bottom + 8, &label, AXIS);
    }
    line(&mut img, left, top, left, bottom, AXIS);
    line(&mut img, left, bottom, right, bottom, AXIS);

    for s in series {
        let pts: Vec<(i64, i64)> = s
            .points
            .iter()
            .copied()
            .filter(finite)
            .filter(|p| !log_y || p.1 > 0.0)
            .map(|(x, y)| (f.px(x), f.py(y)))
            .collect();
        for w in pts.windows(2) {
            thick_line(&mut img, w[0], w[1], s.color);
        }
        if pts.len() == 1 || s.points.len() <= 40 {
            for &(x, y) in &pts {
                dot(&mut img, x, y, s.color);
            }
        }
    }
    // Legend: a colour swatch per series, top right (names go in the caption).
    for (k, s) in series.iter().enumerate() {
        let x = right - 14 - 18 * k as i64;
        for dy in 0..10 {
            line(&mut img, x, top + 4 + dy, x + 10, top + 4 + dy, s.color);
        }
    }
    Ok(img)
}

/// Writes the chart as a PNG (atomically).
pub fn write_line_chart(path: &Path, series: &[Series]) -> anyhow::Result<()> {
    line_chart(series)?.write_png(path)
}

/// Moving average over `window` points (the first points average what
/// there is), for a readable train curve under noisy per-step losses.
pub fn smoothed(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let window = window.max(1);
    let mut sum = 0.0;
    let mut out = Vec::with_capacity(points.len());
    for (i, &(x, y)) in points.iter().enumerate() {
        sum += y;
        if i >= window {
            sum -= points[i - window].1;
        }
        out.push((x, sum / (i + 1).min(window) as f64));
    }
    out
}

fn min_max(v: impl Iterator<Item = f64>) -> (f64, f64) {
    v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    })
}

fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-2..1e5).contains(&a) {
        format!("{v:.0e}")
    } else if a >= 100.0 || (v.fract() == 0.0 && a >= 1.0) {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn put(img: &mut Image, x: i64, y: i64, c: [u8; 3]) {
    if x < 0 || y < 0 || x >= img.width as i64 || y >= img.height as i64 {
        return;
    }
    let i = (y as usize * img.width as usize + x as usize) * 3;
    img.data[i..i + 3].copy_from_slice(&c);
}

/// Bresenham.
fn line(img: &mut Image, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

fn thick_line(img: &mut Image, a: (i64, i64), b: (i64, i64), c: [u8; 3]) {
    for (ox, oy) in [(0, 0), (1, 0), (0, 1)] {
        line(img, a.0 + ox, a.1 + oy, b.0 + ox, b.1 + oy, c);
    }
}

fn dot(img: &mut Image, x: i64, y: i64, c: [u8; 3]) {
    for dy in -2..=2 {
        for dx in -2..=2 {
            if dx * dx + dy * dy <= 5 {
                put(img, x + dx, y + dy, c);
            }
        }
    }
}

/// 3×5 glyphs, one row per u8 (bits 2..0 = left..right).
fn glyph(ch: char) -> Option<[u8; 5]> {
    Some(match ch {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '-' => [0, 0, 7, 0, 0],
        'e' => [0, 7, 7, 4, 7],
        _ => return None,
    })
}

fn text_width(s: &str) -> i64 {
    s.chars().count() as i64 * 4 * FONT_SCALE
}

fn text(img: &mut Image, x: i64, y: i64, s: &str, c: [u8; 3]) {
    for (k, ch) in s.chars().enumerate() {
        let Some(rows) = glyph(ch) else { continue };
        let gx = x + k as i64 * 4 * FONT_SCALE;
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) != 0 {
                    for sy in 0..FONT_SCALE {
                        for sx in 0..FONT_SCALE {
                            put(
                                img,
                                gx + col * FONT_SCALE + sx,
                                y + r as i64 * FONT_SCALE + sy,
                                c,
                            );
                        }
                    }
                }
            }
        }
    }
}
