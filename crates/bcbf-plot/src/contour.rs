//! Level sets of any function of the plane, by marching squares, and the grid cells where a
//! condition holds, merged into row runs.
//!
//! Both work on any `Fn(&[f64]) -> f64` of a point `[x, y]`; they are how a predicate that is not a
//! ball, box or half-plane is drawn (its zero level set and its filled side).

/// A regular grid of `nx × ny` samples over `[x.0, x.1] × [y.0, y.1]` (both ends included).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// Range of the first coordinate.
    pub x: (f64, f64),
    /// Range of the second coordinate.
    pub y: (f64, f64),
    /// Samples along the first coordinate, at least 2.
    pub nx: usize,
    /// Samples along the second coordinate, at least 2.
    pub ny: usize,
}

impl Grid {
    /// The `i`-th sample of the first coordinate.
    pub fn xi(&self, i: usize) -> f64 {
        self.x.0 + (self.x.1 - self.x.0) * i as f64 / (self.nx - 1) as f64
    }

    /// The `j`-th sample of the second coordinate.
    pub fn yj(&self, j: usize) -> f64 {
        self.y.0 + (self.y.1 - self.y.0) * j as f64 / (self.ny - 1) as f64
    }

    /// `f` at every sample, row-major (`j` outer, `i` inner).
    fn sample<F: Fn(&[f64]) -> f64>(&self, f: &F) -> Vec<f64> {
        debug_assert!(
            self.nx >= 2 && self.ny >= 2,
            "a grid needs 2 samples a side"
        );
        let mut v = Vec::with_capacity(self.nx * self.ny);
        for j in 0..self.ny {
            for i in 0..self.nx {
                v.push(f(&[self.xi(i), self.yj(j)]));
            }
        }
        v
    }
}

/// A point of the plane.
pub type Point = (f64, f64);

/// The level set `f = level` as polylines (closed ones end where they start), found by marching
/// squares with linear interpolation along cell edges. A saddle cell is resolved by the value at
/// its centre (the mean of its corners). Non-finite samples count as below the level, and
/// samples exactly on it as a hair above (so a crossing is never exactly at a grid corner).
pub fn contour<F: Fn(&[f64]) -> f64>(f: F, grid: &Grid, level: f64) -> Vec<Vec<Point>> {
    let v = grid.sample(&f);
    // A sample exactly on the level would put the curve through a grid corner, where the cells
    // around it would each end a segment and the joins would branch; nudge such samples up by a
    // hair (relative to the function's range) so every crossing is strictly inside an edge.
    let scale = v
        .iter()
        .filter(|z| z.is_finite())
        .fold(0.0_f64, |m, z| m.max((z - level).abs()));
    let nudge = 1e-9 * scale.max(f64::MIN_POSITIVE);
    let at = |i: usize, j: usize| {
        let z = v[j * grid.nx + i] - level;
        if !z.is_finite() {
            -scale.max(1.0)
        } else if z == 0.0 {
            nudge
        } else {
            z
        }
    };
    let mut segments = Vec::new();
    for j in 0..grid.ny - 1 {
        for i in 0..grid.nx - 1 {
            cell_segments(grid, i, j, &at, &mut segments);
        }
    }
    join(segments)
}

/// The segments of one cell. Corners in order: (i, j), (i+1, j), (i+1, j+1), (i, j+1); edge `e`
/// joins corner `e` and corner `e + 1`.
fn cell_segments(
    grid: &Grid,
    i: usize,
    j: usize,
    at: &impl Fn(usize, usize) -> f64,
    out: &mut Vec<(Point, Point)>,
) {
    let corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)];
    let z: [f64; 4] = corners.map(|(a, b)| at(a, b));
    let case = z
        .iter()
        .enumerate()
        .fold(0usize, |c, (k, &zk)| c | (usize::from(zk >= 0.0) << k));
    if case == 0 || case == 15 {
        return;
    }
    let point = |e: usize| -> Point {
        // Interpolate from the edge's lower-indexed corner, so the two cells sharing an edge
        // compute bit-identical points and the segments join exactly.
        let (mut a, mut b) = (e, (e + 1) % 4);
        if (corners[b].1, corners[b].0) < (corners[a].1, corners[a].0) {
            std::mem::swap(&mut a, &mut b);
        }
        let s = z[a] / (z[a] - z[b]);
        let (pa, pb) = (corners[a], corners[b]);
        let (xa, ya) = (grid.xi(pa.0), grid.yj(pa.1));
        let (xb, yb) = (grid.xi(pb.0), grid.yj(pb.1));
        (xa + s * (xb - xa), ya + s * (yb - ya))
    };
    // Edges crossed, paired into segments. An edge is crossed when its corners differ in sign.
    let crossed: Vec<usize> = (0..4)
        .filter(|&e| (z[e] >= 0.0) != (z[(e + 1) % 4] >= 0.0))
        .collect();
    match crossed.as_slice() {
        [a, b] => out.push((point(*a), point(*b))),
        [_, _, _, _] => {
            // Saddle: corners 0 and 2 agree, 1 and 3 agree. If the centre agrees with corner 0,
            // corner 0's region connects across the cell, so cut off corners 1 and 3.
            let centre = z.iter().sum::<f64>() / 4.0;
            if (centre >= 0.0) == (z[0] >= 0.0) {
                out.push((point(0), point(1)));
                out.push((point(2), point(3)));
            } else {
                out.push((point(3), point(0)));
                out.push((point(1), point(2)));
            }
        }
        _ => {}
    }
}

/// Joins segments that share end points into polylines.
fn join(segments: Vec<(Point, Point)>) -> Vec<Vec<Point>> {
    use std::collections::HashMap;
    let key = |p: Point| (p.0.to_bits(), p.1.to_bits());
    let mut ends: HashMap<(u64, u64), Vec<usize>> = HashMap::new();
    for (k, (a, b)) in segments.iter().enumerate() {
        ends.entry(key(*a)).or_default().push(k);
        ends.entry(key(*b)).or_default().push(k);
    }
    let mut used = vec![false; segments.len()];
    let mut lines = Vec::new();
    for start in 0..segments.len() {
        if used[start] {
            continue;
        }
        used[start] = true;
        let mut line = vec![segments[start].0, segments[start].1];
        // Grow forwards from the last point, then backwards from the first.
        for forwards in [true, false] {
            loop {
                let tip = if forwards {
                    line[line.len() - 1]
                } else {
                    line[0]
                };
                let next = ends
                    .get(&key(tip))
                    .and_then(|ks| ks.iter().copied().find(|&k| !used[k]));
                let Some(k) = next else { break };
                used[k] = true;
                let (a, b) = segments[k];
                let far = if key(a) == key(tip) { b } else { a };
                if forwards {
                    line.push(far);
                } else {
                    line.insert(0, far);
                }
            }
        }
        lines.push(line);
    }
    lines
}

/// The set where `f ≥ level` (`above`) or `f < level` (not `above`) inside the grid's rectangle,
/// as one polygon to fill with the even-odd rule: the closed level curves of `f`, with the values
/// just outside the rectangle forced to the other side so every curve closes, joined by cuts that
/// are traversed twice (so they cancel), and clipped to the rectangle. One polygon, so a
/// translucent fill is blended once everywhere (no seams where pieces would meet).
pub fn filled_polygon<F: Fn(&[f64]) -> f64>(
    f: F,
    grid: &Grid,
    level: f64,
    above: bool,
) -> Vec<Point> {
    let (dx, dy) = (
        (grid.x.1 - grid.x.0) / (grid.nx - 1) as f64,
        (grid.y.1 - grid.y.0) / (grid.ny - 1) as f64,
    );
    let outer = Grid {
        x: (grid.x.0 - dx, grid.x.1 + dx),
        y: (grid.y.0 - dy, grid.y.1 + dy),
        nx: grid.nx + 2,
        ny: grid.ny + 2,
    };
    let inside = |p: &[f64]| {
        p[0] >= grid.x.0 - 0.5 * dx
            && p[0] <= grid.x.1 + 0.5 * dx
            && p[1] >= grid.y.0 - 0.5 * dy
            && p[1] <= grid.y.1 + 0.5 * dy
    };
    let sign = if above { 1.0 } else { -1.0 };
    let z = |p: &[f64]| {
        if inside(p) {
            let v = sign * (f(p) - level);
            // Keep `f < level` strictly off the set when drawing its complement.
            if !above && v == 0.0 {
                -f64::MIN_POSITIVE
            } else {
                v
            }
        } else {
            -1.0
        }
    };
    let loops = contour(z, &outer, 0.0);
    let Some(anchor) = loops.first().and_then(|l| l.first().copied()) else {
        return Vec::new();
    };
    let mut polygon = Vec::new();
    for l in &loops {
        polygon.push(anchor);
        polygon.extend_from_slice(l);
        polygon.push(l[0]);
    }
    let view = crate::geometry::View {
        x: grid.x,
        y: grid.y,
    };
    crate::geometry::clip_polygon(&polygon, &view)
}

/// An axis-aligned rectangle `[x0, x1] × [y0, y1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Left.
    pub x0: f64,
    /// Right.
    pub x1: f64,
    /// Bottom.
    pub y0: f64,
    /// Top.
    pub y1: f64,
}

/// The grid cells (centred on the samples) where `keep(f(point))` holds, merged along each row into
/// one rectangle per run of consecutive cells.
pub fn fill_runs<F: Fn(&[f64]) -> f64, K: Fn(f64) -> bool>(
    f: F,
    grid: &Grid,
    keep: K,
) -> Vec<Rect> {
    let v = grid.sample(&f);
    let hx = (grid.x.1 - grid.x.0) / (grid.nx - 1) as f64 / 2.0;
    let hy = (grid.y.1 - grid.y.0) / (grid.ny - 1) as f64 / 2.0;
    let clamp_x = |x: f64| x.clamp(grid.x.0, grid.x.1);
    let clamp_y = |y: f64| y.clamp(grid.y.0, grid.y.1);
    let mut rects = Vec::new();
    for j in 0..grid.ny {
        let mut run: Option<usize> = None;
        for i in 0..=grid.nx {
            let inside = i < grid.nx && keep(v[j * grid.nx + i]);
            match (inside, run) {
                (true, None) => run = Some(i),
                (false, Some(first)) => {
                    rects.push(Rect {
                        x0: clamp_x(grid.xi(first) - hx),
                        x1: clamp_x(grid.xi(i - 1) + hx),
                        y0: clamp_y(grid.yj(j) - hy),
                        y1: clamp_y(grid.yj(j) + hy),
                    });
                    run = None;
                }
                _ => {}
            }
        }
    }
    rects
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(p: &[f64]) -> f64 {
        1.0 - (p[0] - 0.3).powi(2) - (p[1] + 0.2).powi(2)
    }

    const GRID: Grid = Grid {
        x: (-2.0, 2.0),
        y: (-2.0, 2.0),
        nx: 81,
        ny: 81,
    };

    /// The zero level set of `1 − ‖p − c‖²` is one closed curve on the unit circle around `c`.
    #[test]
    fn circle_level_set_is_one_closed_curve_on_the_circle() {
        let lines = contour(circle, &GRID, 0.0);
        assert_eq!(lines.len(), 1, "one curve");
        let line = &lines[0];
        assert!(line.len() > 40, "{} points", line.len());
        assert_eq!(line.first(), line.last(), "closed");
        for &(x, y) in line {
            let r = ((x - 0.3).powi(2) + (y + 0.2).powi(2)).sqrt();
            // Linear interpolation of a quadratic on cells of 0.05: error well below a cell.
            assert!((r - 1.0).abs() < 2e-3, "point ({x}, {y}) at radius {r}");
        }
    }

    /// Another level of the same function is the circle of the matching radius.
    #[test]
    fn other_levels_give_the_matching_radius() {
        let lines = contour(circle, &GRID, 0.75);
        assert_eq!(lines.len(), 1);
        for &(x, y) in &lines[0] {
            let r = ((x - 0.3).powi(2) + (y + 0.2).powi(2)).sqrt();
            assert!((r - 0.5).abs() < 2e-3, "radius {r}");
        }
    }

    /// A level set that leaves the grid gives open polylines ending on the border.
    #[test]
    fn a_half_plane_gives_one_open_line_across_the_grid() {
        let lines = contour(|p: &[f64]| 0.5 - p[0] - p[1], &GRID, 0.0);
        assert_eq!(lines.len(), 1);
        let line = &lines[0];
        assert_ne!(line.first(), line.last());
        for &(x, y) in line {
            assert!((x + y - 0.5).abs() < 1e-6, "({x}, {y})");
        }
    }

    /// Two disjoint discs give two curves; a function that never crosses the level gives none.
    #[test]
    fn counts_components() {
        let two = |p: &[f64]| {
            let a = 0.25 - (p[0] + 1.0).powi(2) - p[1].powi(2);
            let b = 0.25 - (p[0] - 1.0).powi(2) - p[1].powi(2);
            a.max(b)
        };
        assert_eq!(contour(two, &GRID, 0.0).len(), 2);
        assert!(contour(|_: &[f64]| 1.0, &GRID, 0.0).is_empty());
        assert!(contour(|_: &[f64]| f64::NAN, &GRID, 0.0).is_empty());
    }

    /// Area of the even-odd interior of `polygon` within the grid, by ray casting on a lattice.
    fn even_odd_area(polygon: &[Point]) -> f64 {
        let n = 200;
        let inside = |x: f64, y: f64| {
            let mut odd = false;
            for k in 0..polygon.len() {
                let (a, b) = (polygon[k], polygon[(k + 1) % polygon.len()]);
                if (a.1 > y) != (b.1 > y) && x < a.0 + (y - a.1) / (b.1 - a.1) * (b.0 - a.0) {
                    odd = !odd;
                }
            }
            odd
        };
        let cell = 4.0 / n as f64;
        let mut count = 0;
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (
                    -2.0 + (i as f64 + 0.5) * cell,
                    -2.0 + (j as f64 + 0.5) * cell,
                );
                count += usize::from(inside(x, y));
            }
        }
        count as f64 * cell * cell
    }

    /// The filled polygon of the disc covers the disc; its complement the rest of the grid.
    #[test]
    fn filled_polygon_covers_the_set() {
        let disc = filled_polygon(circle, &GRID, 0.0, true);
        let a = even_odd_area(&disc);
        assert!((a - std::f64::consts::PI).abs() < 0.02, "{a}");
        let rest = filled_polygon(circle, &GRID, 0.0, false);
        let a = even_odd_area(&rest);
        assert!((a - (16.0 - std::f64::consts::PI)).abs() < 0.05, "{a}");
        assert!(
            rest.iter().all(|&(x, y)| x.abs() <= 2.0 && y.abs() <= 2.0),
            "clipped"
        );
    }

    /// The filled cells of the disc cover its area.
    #[test]
    fn fill_runs_cover_the_disc_area() {
        let rects = fill_runs(circle, &GRID, |h| h >= 0.0);
        let area: f64 = rects.iter().map(|r| (r.x1 - r.x0) * (r.y1 - r.y0)).sum();
        assert!((area - std::f64::consts::PI).abs() < 0.05, "area {area}");
        assert!(rects.len() <= GRID.ny, "one run per row for a convex set");
    }
}
