//! The Euclidean signed distance field of a [`LocalMap`]: the 3-D transform and the trilinear
//! distance + gradient queries.
//!
//! The field's definition and edge policy are documented on the [`map`](super) module.

use super::edt::{binary_line, envelope_lanes, envelope_line, LaneFallback, INF, LANE_INF};
use super::grid::{LocalMap, OCCUPIED};
use crate::{DistanceField, Vec3};

/// Line scratch of one 1-D pass, borrowed from the map.
struct LineScratch<'a> {
    f_out: &'a mut [u32],
    f_in: &'a mut [u32],
    res: &'a mut [u32],
    env_v: &'a mut [i64],
    env_f: &'a mut [i64],
}

/// One line of a lower-envelope pass over both transforms (the outside one only when
/// `outside`): gathers the `n` values at `start + i * stride` of `sq_out` and `sq_in`,
/// transforms them, scatters them back.
///
/// The inside transform is non-zero only at occupied cells (a free cell is its own nearest free
/// cell), and on a line each run of non-zero values only needs itself and the free (zero) cell
/// on either side: sites further out are hidden by those cells. So lines without an occupied
/// cell cost a gather, and the rest only their occupied runs.
#[inline]
fn strided_pass(
    sq_out: &mut [u32],
    sq_in: &mut [u32],
    (start, stride, n): (usize, usize, usize),
    has_inside: bool,
    outside: bool,
    s: &mut LineScratch<'_>,
) {
    let f_out = &mut s.f_out[..n];
    let f_in = &mut s.f_in[..n];
    let res = &mut s.res[..n];
    if outside {
        for (i, f) in f_out.iter_mut().enumerate() {
            *f = sq_out[start + i * stride];
        }
        if envelope_line(f_out, res, s.env_v, s.env_f) {
            for (i, r) in res.iter().enumerate() {
                sq_out[start + i * stride] = *r;
            }
        }
    }
    if !has_inside {
        // No occupied cell on the line: the inside distances are all 0 already.
        return;
    }
    let (mut lo, mut hi) = (usize::MAX, 0usize);
    for (i, f) in f_in.iter_mut().enumerate() {
        let v = sq_in[start + i * stride];
        *f = v;
        if v != 0 {
            lo = lo.min(i);
            hi = i;
        }
    }
    if lo == usize::MAX {
        return;
    }
    // Each maximal run of non-zero values is transformed on its own, with the free (zero)
    // cell on either side: a site beyond such a cell is farther than that cell, which is a
    // site of value 0, so it never wins inside the run.
    let mut i = lo;
    while i <= hi {
        if f_in[i] == 0 {
            i += 1;
            continue;
        }
        let r0 = i;
        while i <= hi && f_in[i] != 0 {
            i += 1;
        }
        let (a, b) = (r0.saturating_sub(1), (i + 1).min(n));
        if envelope_line(&f_in[a..b], &mut s.res[a..b], s.env_v, s.env_f) {
            for (j, r) in s.res[r0..i].iter().enumerate() {
                sq_in[start + (r0 + j) * stride] = *r;
            }
        }
    }
}

/// The 16-bit lockstep pass ([`envelope_lanes`]) in place over `buf`: `n` contiguous rows of
/// `w` values, one lane per line (a plane, pass along y).
fn lanes_plane(
    buf: &mut [u32],
    inp: &mut [i16],
    acc: &mut [i16],
    w: usize,
    s: &mut LineScratch<'_>,
) {
    let n = buf.len() / w;
    let (inp, acc) = (&mut inp[..buf.len()], &mut acc[..buf.len()]);
    for (d, &v) in inp.iter_mut().zip(buf.iter()) {
        *d = v.min(LANE_INF as u32) as i16;
    }
    envelope_lanes(inp, acc, w, n, &mut fallback(s));
    for (d, &v) in buf.iter_mut().zip(acc.iter()) {
        *d = if v == LANE_INF { INF } else { v as u32 };
    }
}

/// The 16-bit lockstep pass along z over the slab `y` of `buf` (rows `nx * (y + ny * z)`),
/// in place; a slab whose lines are all constant along z is left as is.
fn lanes_slab(
    buf: &mut [u32],
    y: usize,
    [nx, ny, nz]: [usize; 3],
    inp: &mut [i16],
    acc: &mut [i16],
    s: &mut LineScratch<'_>,
) {
    let (inp, acc) = (&mut inp[..nx * nz], &mut acc[..nx * nz]);
    let rows = || (0..nz).map(|z| nx * (y + ny * z));
    for (dst, r) in inp.chunks_exact_mut(nx).zip(rows()) {
        for (d, &v) in dst.iter_mut().zip(&buf[r..r + nx]) {
            *d = v.min(LANE_INF as u32) as i16;
        }
    }
    let (first, rest) = inp.split_at(nx);
    if rest.chunks_exact(nx).all(|row| row == first) {
        return;
    }
    envelope_lanes(inp, acc, nx, nz, &mut fallback(s));
    for (src, r) in acc.chunks_exact(nx).zip(rows()) {
        for (d, &v) in buf[r..r + nx].iter_mut().zip(src) {
            *d = if v == LANE_INF { INF } else { v as u32 };
        }
    }
}

/// The line scratch lent to [`envelope_lanes`] for its fallback lines.
fn fallback<'b>(s: &'b mut LineScratch<'_>) -> LaneFallback<'b> {
    LaneFallback {
        f: &mut *s.f_out,
        out: &mut *s.res,
        v: &mut *s.env_v,
        fv: &mut *s.env_f,
    }
}

impl LocalMap {
    /// Recomputes the signed distance field from the occupancy (exact Euclidean transform by
    /// 1-D passes along x, y and z, outside and inside distances). Never allocates; cost is
    /// linear in the number of cells. This is the call to time for one ESDF update.
    pub fn update_esdf(&mut self) {
        let [nx, ny, nz] = self.dims;
        let LocalMap {
            occ,
            sq_out,
            sq_in,
            dist_m,
            any_y,
            any_z,
            line_f,
            line_g,
            line_out,
            env_v,
            env_f,
            lane_in,
            lane_acc,
            cfg,
            cap_m,
            ..
        } = self;
        let plane = nx * ny;
        // Every finite squared distance of the window fits 16 bits (Fast-Planner's box: 8,075
        // at most): the passes along y and z run in lockstep ([`envelope_lanes`]).
        let lanes = (nx - 1).pow(2) + (ny - 1).pow(2) + (nz - 1).pow(2) < LANE_INF as usize;
        let mut scratch = LineScratch {
            f_out: line_f,
            f_in: line_g,
            res: line_out,
            env_v,
            env_f,
        };
        // Which z-lines hold an occupied cell (only those need the inside transform).
        any_z.fill(0);
        for plane_occ in occ.chunks_exact(plane) {
            for (any_row, row) in any_z.chunks_exact_mut(nx).zip(plane_occ.chunks_exact(nx)) {
                for (a, &o) in any_row.iter_mut().zip(row) {
                    *a |= o;
                }
            }
        }
        // Passes 1 and 2, plane by plane so that a plane stays in cache: along x (contiguous,
        // binary), then along y (stride nx). A plane whose occupancy equals the previous one's
        // (vertical structure: trunks, walls, a 2.5-D world) has the same 2-D transform, so it
        // is copied instead.
        for z in 0..nz {
            let p0 = plane * z;
            if z > 0 && occ[p0 - plane..p0] == occ[p0..p0 + plane] {
                sq_out.copy_within(p0 - plane..p0, p0);
                sq_in.copy_within(p0 - plane..p0, p0);
                continue;
            }
            let occ_z = &occ[p0..p0 + plane];
            for ((o, so), si) in occ_z
                .chunks_exact(nx)
                .zip(sq_out[p0..p0 + plane].chunks_exact_mut(nx))
                .zip(sq_in[p0..p0 + plane].chunks_exact_mut(nx))
            {
                binary_line(o, so, si);
            }
            // Which y-lines of this plane hold an occupied cell.
            let any_y_z = &mut any_y[nx * z..nx * (z + 1)];
            any_y_z.fill(0);
            for row in occ_z.chunks_exact(nx) {
                for (a, &o) in any_y_z.iter_mut().zip(row) {
                    *a |= o;
                }
            }
            if lanes {
                // Both transforms in lockstep over the nx lines of the plane (rows along y are
                // contiguous). A plane without an occupied cell stays as the x pass left it
                // (outside all INF, inside all 0).
                if any_y_z.iter().any(|&a| a != 0) {
                    let (inp, acc) = (&mut lane_in[..], &mut lane_acc[..]);
                    lanes_plane(&mut sq_out[p0..p0 + plane], inp, acc, nx, &mut scratch);
                    lanes_plane(&mut sq_in[p0..p0 + plane], inp, acc, nx, &mut scratch);
                }
            } else {
                for (x, &any) in any_y_z.iter().enumerate() {
                    strided_pass(
                        sq_out,
                        sq_in,
                        (x + p0, nx, ny),
                        any != 0,
                        true,
                        &mut scratch,
                    );
                }
            }
        }
        // Pass 3: along z. With `lanes`, both transforms run in lockstep over the nx lines of
        // each y slab; otherwise line by line (stride nx * ny; consecutive x share cache lines).
        if lanes {
            let (inp, acc) = (&mut lane_in[..], &mut lane_acc[..]);
            for y in 0..ny {
                lanes_slab(sq_out, y, [nx, ny, nz], inp, acc, &mut scratch);
                if any_z[nx * y..nx * (y + 1)].iter().any(|&a| a != 0) {
                    lanes_slab(sq_in, y, [nx, ny, nz], inp, acc, &mut scratch);
                }
            }
        } else {
            for (start, &any) in any_z.iter().enumerate() {
                let line = (start, plane, nz);
                strided_pass(sq_out, sq_in, line, any != 0, true, &mut scratch);
            }
        }
        // Signed distance in metres (see the module docs for the definition); branch-free so
        // that it vectorises.
        let res = cfg.resolution_m as f32;
        let cap = *cap_m;
        for (((d, &o), &so), &si) in dist_m
            .iter_mut()
            .zip(occ.iter())
            .zip(sq_out.iter())
            .zip(sq_in.iter())
        {
            let occupied = o == OCCUPIED;
            let sq = if occupied { si } else { so };
            // Finite squared distances are below 2^31 (at most 3 * (2^14)^2), so the signed
            // conversion is exact where it is used (the unsigned one is slow); INF becomes -1
            // and is replaced by the cap.
            let sqi = sq as i32;
            let root = (sqi.max(0) as f32).sqrt();
            let mag = if sqi < 0 { cap } else { (root - 0.5) * res };
            *d = if occupied { -mag } else { mag };
        }
        self.stale = false;
    }

    /// Squared distances (cells^2) from the centre of `cell` to the nearest occupied cell centre
    /// and to the nearest free cell centre, as of the last [`update_esdf`](Self::update_esdf);
    /// `u32::MAX` where the window has none; `None` outside the window.
    pub fn cell_squared_distances(&self, cell: [usize; 3]) -> Option<(u32, u32)> {
        let [nx, ny, nz] = self.dims;
        (cell[0] < nx && cell[1] < ny && cell[2] < nz).then(|| {
            let i = self.idx(cell);
            (self.sq_out[i], self.sq_in[i])
        })
    }

    /// Signed distance (m) stored at the centre of `cell` (before interpolation); `None`
    /// outside the window.
    pub fn cell_distance_m(&self, cell: [usize; 3]) -> Option<f64> {
        let [nx, ny, nz] = self.dims;
        (cell[0] < nx && cell[1] < ny && cell[2] < nz)
            .then(|| f64::from(self.dist_m[self.idx(cell)]))
    }

    /// The value the field reports with no obstacle in the window (m): the window's diagonal.
    pub fn distance_cap_m(&self) -> f64 {
        f64::from(self.cap_m)
    }

    /// Trilinear distance and gradient; see the module docs for the edge policy.
    #[inline(always)]
    fn interpolate(&self, p: &Vec3) -> (f64, Vec3) {
        if !p.iter().all(|v| v.is_finite()) {
            return (-f64::from(self.cap_m), Vec3::zeros());
        }
        let inv = self.inv_resolution;
        let mut i0 = [0usize; 3];
        let mut t = [0.0f64; 3];
        let mut live = [1.0f64; 3];
        for a in 0..3 {
            // Integer conversions go through i64 throughout: usize <-> f64 casts need a
            // multi-instruction fix-up on x86-64 (no unsigned conversion instruction).
            let n_cells = self.dims[a] as i64;
            let n_max = (n_cells - 1) as f64;
            // Position in cell-centre coordinates of the window (cell g's centre at g).
            let u = p[a] * inv - (self.origin_idx[a] as f64 + 0.5);
            let uc = if u <= 0.0 {
                live[a] = 0.0;
                0.0
            } else if u >= n_max {
                live[a] = 0.0;
                n_max
            } else {
                u
            };
            // dims >= 2, so the lower corner index is at most n - 2. `uc` is in [0, n_max],
            // so truncation is the floor (an integer cast: the baseline x86-64 target has no
            // rounding instruction and `floor` would be a libm call).
            let f = (uc as i64).min(n_cells - 2);
            i0[a] = f as usize;
            t[a] = uc - f as f64;
        }
        let [nx, ny, _] = self.dims;
        let base = i0[0] + nx * (i0[1] + ny * i0[2]);
        let (sy, sz) = (nx, nx * ny);
        // The two z planes' 2 x 2 corners, each from one slice (two bounds checks, not eight).
        let lo = &self.dist_m[base..base + sy + 2];
        let hi = &self.dist_m[base + sz..base + sz + sy + 2];
        let (v000, v100, v010, v110) = (
            f64::from(lo[0]),
            f64::from(lo[1]),
            f64::from(lo[sy]),
            f64::from(lo[sy + 1]),
        );
        let (v001, v101, v011, v111) = (
            f64::from(hi[0]),
            f64::from(hi[1]),
            f64::from(hi[sy]),
            f64::from(hi[sy + 1]),
        );
        let lerp = |a: f64, b: f64, s: f64| a + (b - a) * s;
        let [tx, ty, tz] = t;
        let c00 = lerp(v000, v100, tx);
        let c10 = lerp(v010, v110, tx);
        let c01 = lerp(v001, v101, tx);
        let c11 = lerp(v011, v111, tx);
        let c0 = lerp(c00, c10, ty);
        let c1 = lerp(c01, c11, ty);
        let d = lerp(c0, c1, tz);
        let gx = lerp(
            lerp(v100 - v000, v110 - v010, ty),
            lerp(v101 - v001, v111 - v011, ty),
            tz,
        );
        let gy = lerp(c10 - c00, c11 - c01, tz);
        let gz = c1 - c0;
        // The ground: the distance to the union of the grid's obstacles and the half-space
        // below the ground is the smaller of the two (minus infinity: never smaller); the
        // ground's credit lets the planner come closer to it than to obstacles.
        let h = p[2] - self.ground_z_m + self.ground_credit_m;
        if h < d {
            return (h, Vec3::z());
        }
        let grad = Vec3::new(gx * live[0], gy * live[1], gz * live[2]) * inv;
        (d, grad)
    }
}

impl DistanceField for LocalMap {
    /// Trilinear signed distance (m); see the edge policy in the `map` module docs.
    fn distance(&self, p_enu_m: &Vec3) -> f64 {
        self.interpolate(p_enu_m).0
    }

    /// Trilinear signed distance (m) and its analytic gradient; the gradient component along
    /// an axis on which the point lies outside the cell-centre box is zero.
    fn distance_and_gradient(&self, p_enu_m: &Vec3) -> (f64, Vec3) {
        self.interpolate(p_enu_m)
    }
}
