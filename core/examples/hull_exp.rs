use guvsort_core::geometry::{self, Point};
use std::hint::black_box;
use std::time::Instant;

fn ellipse(n: usize) -> Vec<Point> {
    let a = n as f64 / (2.0 * std::f64::consts::PI) * 1.1;
    let b = a / 1.2;
    let c = a + 2.0;
    (0..n)
        .map(|i| {
            let t = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
            Point::new(
                (c + a * t.cos()).round() as i32,
                (c + b * t.sin()).round() as i32,
            )
        })
        .collect()
}

fn time<F: FnMut()>(name: &str, reps: usize, mut f: F) {
    let mut best = f64::INFINITY;
    for _ in 0..9 {
        let t = Instant::now();
        for _ in 0..reps {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64 * 1e9);
    }
    println!("{name:>24}: {best:9.1} ns");
}

fn minmax(points: &[Point]) -> (i32, i32, i32, i32) {
    let (mut xmin, mut xmax, mut lo, mut hi) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
    for p in points {
        xmin = xmin.min(p.x);
        xmax = xmax.max(p.x);
        lo = lo.min(p.x.min(p.y));
        hi = hi.max(p.x.max(p.y));
    }
    (xmin, xmax, lo, hi)
}

fn fill1(points: &[Point], xmin: i32, span: usize, scratch: &mut Vec<Point>) {
    scratch.clear();
    scratch.resize(span, Point::new(i32::MAX, i32::MIN));
    for p in points {
        let c = &mut scratch[(p.x as i64 - xmin as i64) as usize];
        c.x = c.x.min(p.y);
        c.y = c.y.max(p.y);
    }
}

/// Runs: keep the current column's extremes in registers.
fn fill_runs(points: &[Point], xmin: i32, span: usize, scratch: &mut Vec<Point>) {
    scratch.clear();
    scratch.resize(span, Point::new(i32::MAX, i32::MIN));
    let mut cx = points[0].x;
    let (mut lo, mut hi) = (points[0].y, points[0].y);
    for p in &points[1..] {
        if p.x == cx {
            lo = lo.min(p.y);
            hi = hi.max(p.y);
        } else {
            let c = &mut scratch[(cx as i64 - xmin as i64) as usize];
            c.x = c.x.min(lo);
            c.y = c.y.max(hi);
            cx = p.x;
            lo = p.y;
            hi = p.y;
        }
    }
    let c = &mut scratch[(cx as i64 - xmin as i64) as usize];
    c.x = c.x.min(lo);
    c.y = c.y.max(hi);
}

/// Four independent streams into four column arrays, merged.
fn fill4(points: &[Point], xmin: i32, span: usize, scratch: &mut Vec<Point>) {
    scratch.clear();
    scratch.resize(4 * span, Point::new(i32::MAX, i32::MIN));
    let q = points.len() / 4;
    let (a, rest) = scratch.split_at_mut(span);
    let (b, rest) = rest.split_at_mut(span);
    let (c, d) = rest.split_at_mut(span);
    let (p0, p1, p2, p3) = (
        &points[..q],
        &points[q..2 * q],
        &points[2 * q..3 * q],
        &points[3 * q..],
    );
    let upd = |arr: &mut [Point], p: Point| {
        let c = &mut arr[(p.x as i64 - xmin as i64) as usize];
        c.x = c.x.min(p.y);
        c.y = c.y.max(p.y);
    };
    for i in 0..q {
        upd(a, p0[i]);
        upd(b, p1[i]);
        upd(c, p2[i]);
        upd(d, p3[i]);
    }
    for &p in &p3[q..] {
        upd(d, p);
    }
    for i in 0..span {
        a[i].x = a[i].x.min(b[i].x).min(c[i].x.min(d[i].x));
        a[i].y = a[i].y.max(b[i].y).max(c[i].y.max(d[i].y));
    }
    scratch.truncate(span);
}

fn main() {
    for n in [64usize, 128, 256, 1024, 4096] {
        let c = ellipse(n);
        let (mut s, mut h) = (Vec::with_capacity(32768), Vec::with_capacity(8192));
        geometry::convex_hull(&c, &mut s, &mut h);
        println!("n = {n}, hull {} vertices", h.len());
        let reps = 4_000_000 / n;
        let (xmin, xmax, _, _) = minmax(&c);
        let span = (xmax - xmin + 1) as usize;
        time("convex_hull", reps, || {
            geometry::convex_hull(black_box(&c), &mut s, &mut h)
        });
        time("minmax", reps, || {
            black_box(minmax(black_box(&c)));
        });
        let mut r1 = Vec::with_capacity(32768);
        fill1(&c, xmin, span, &mut r1);
        time("fill1", reps, || fill1(black_box(&c), xmin, span, &mut s));
        time("fill_runs", reps, || {
            fill_runs(black_box(&c), xmin, span, &mut s)
        });
        assert_eq!(s, r1);
        time("fill4", reps, || fill4(black_box(&c), xmin, span, &mut s));
        assert_eq!(s, r1);
    }
}
