//! The rolling-window occupancy grid: configuration, storage, window shifts and insertion.
//!
//! Cells are indexed `ix + nx * (iy + ny * iz)` (x fastest). The window is aligned to a global
//! lattice of pitch `resolution_m` (cell `g` of the lattice spans `[g * res, (g + 1) * res)` on
//! each axis), so a shifted window reuses the same cells and overlapping cells keep their
//! content.

use crate::Vec3;

/// Largest number of cells a [`LocalMap`] may hold (2^27, ~0.9 GiB of buffers at most).
pub const MAX_CELLS: usize = 1 << 27;
/// Largest number of cells along one axis.
pub const MAX_CELLS_PER_AXIS: usize = 1 << 14;
/// Largest inflation radius in cells (the sphere stamp is precomputed at construction).
pub const MAX_INFLATION_CELLS: f64 = 32.0;

/// Size, resolution and inflation of a [`LocalMap`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapConfig {
    /// Edge lengths of the window (m), ENU x, y, z. Each is rounded up to whole cells.
    pub size_m: Vec3,
    /// Cell edge length (m).
    pub resolution_m: f64,
    /// Radius (m) of the sphere marked occupied around each inserted point (0: the point's
    /// cell only).
    pub inflation_m: f64,
}

/// Why a [`LocalMap`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    /// A configuration value is NaN, infinite, zero or negative where it must be positive.
    #[error("map config `{field}` = {value} is invalid: {why}")]
    BadConfig {
        /// The field name in [`MapConfig`].
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What is allowed.
        why: &'static str,
    },
    /// The window would need more cells than allowed.
    #[error("map of {nx} x {ny} x {nz} cells is too large (at most {MAX_CELLS_PER_AXIS} per axis and {MAX_CELLS} in all, at least 2 per axis)")]
    BadDims {
        /// Cells along x.
        nx: usize,
        /// Cells along y.
        ny: usize,
        /// Cells along z.
        nz: usize,
    },
    /// The map's buffers (all copies the caller keeps) would exceed the caller's memory limit.
    #[error("map of {nx} x {ny} x {nz} cells needs {mib:.0} MiB ({copies} copies), more than the limit of {limit_mib:.0} MiB: use a smaller map.size_m or a coarser map.resolution_m")]
    OverMemoryLimit {
        /// Cells along x.
        nx: usize,
        /// Cells along y.
        ny: usize,
        /// Cells along z.
        nz: usize,
        /// How many copies of the map the caller keeps.
        copies: usize,
        /// What they would take [MiB].
        mib: f64,
        /// The limit [MiB].
        limit_mib: f64,
    },
}

/// What a map of a given configuration occupies ([`LocalMap::footprint`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapFootprint {
    /// Cells along x, y, z.
    pub dims: [usize; 3],
    /// Bytes of one map's buffers (heap; the struct itself is not counted).
    pub bytes: usize,
}

/// Occupancy value of a free cell.
pub(crate) const FREE: u8 = 0;
/// Occupancy value of an occupied cell.
pub(crate) const OCCUPIED: u8 = 1;

/// A fixed-size occupancy grid with its Euclidean signed distance field, following the vehicle.
///
/// All memory is allocated in [`LocalMap::new`]; [`recenter`](LocalMap::recenter),
/// [`insert_points`](LocalMap::insert_points), [`update_esdf`](LocalMap::update_esdf) and the
/// [`DistanceField`](crate::DistanceField) queries never allocate.
///
/// The distance field reflects the occupancy as of the last `update_esdf` call; changes to the
/// occupancy (insertion, clearing, recentering) are not visible to queries until the next one
/// ([`esdf_is_stale`](LocalMap::esdf_is_stale) says whether one is due).
#[derive(Debug, Clone)]
pub struct LocalMap {
    pub(crate) cfg: MapConfig,
    pub(crate) dims: [usize; 3],
    /// Global lattice index of cell (0, 0, 0).
    pub(crate) origin_idx: [i64; 3],
    pub(crate) occ: Vec<u8>,
    pub(crate) occ_scratch: Vec<u8>,
    /// Squared distance (cells^2) from each cell centre to the nearest occupied cell centre.
    pub(crate) sq_out: Vec<u32>,
    /// Squared distance (cells^2) from each cell centre to the nearest free cell centre.
    pub(crate) sq_in: Vec<u32>,
    /// Signed distance (m) at each cell centre.
    pub(crate) dist_m: Vec<f32>,
    /// Line scratch of the 1-D transforms (length = largest dimension).
    /// Per (x, z): any occupied cell along y. Per (x, y): any occupied cell along z.
    pub(crate) any_y: Vec<u8>,
    pub(crate) any_z: Vec<u8>,
    pub(crate) line_f: Vec<u32>,
    pub(crate) line_g: Vec<u32>,
    pub(crate) line_out: Vec<u32>,
    pub(crate) env_v: Vec<i64>,
    pub(crate) env_f: Vec<i64>,
    /// Plane / slab scratch of the 16-bit lockstep passes (`nx * max(ny, nz)` each).
    pub(crate) lane_in: Vec<i16>,
    pub(crate) lane_acc: Vec<i16>,
    /// Integer offsets of the inflation sphere.
    pub(crate) stamp: Vec<[i32; 3]>,
    /// Distance reported where the field has no obstacle (or no free cell) at all (m).
    pub(crate) cap_m: f32,
    pub(crate) stale: bool,
    /// `1 / resolution_m` (a division saved on every distance query).
    pub(crate) inv_resolution: f64,
    /// Height of the ground plane (m, ENU z): everything at or below it is occupied (minus
    /// infinity: no ground). See "The ground" in the module docs.
    pub(crate) ground_z_m: f64,
    /// Added to the height above the ground where the field reads it (m, >= 0).
    pub(crate) ground_credit_m: f64,
}

fn positive(field: &'static str, value: f64) -> Result<f64, MapError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(MapError::BadConfig {
            field,
            value,
            why: "must be finite and > 0",
        })
    }
}

impl LocalMap {
    /// Cells (x, y, z) and bytes that [`LocalMap::new`] would allocate for `cfg`, computed
    /// without allocating: what a start-up check prints against a memory limit before a map of
    /// several GiB is attempted.
    ///
    /// # Errors
    /// As [`LocalMap::new`].
    pub fn footprint(cfg: &MapConfig) -> Result<MapFootprint, MapError> {
        let res = positive("resolution_m", cfg.resolution_m)?;
        let names = ["size_m.x", "size_m.y", "size_m.z"];
        let mut dims = [0usize; 3];
        for a in 0..3 {
            let s = positive(names[a], cfg.size_m[a])?;
            // Tolerate float noise such as 5.5 / 0.1 = 55.000000000000007.
            let n = (s / res - 1e-9).ceil();
            dims[a] = if n >= 1.0 && n <= MAX_CELLS_PER_AXIS as f64 {
                n as usize
            } else {
                usize::MAX
            };
        }
        if !(cfg.inflation_m.is_finite() && cfg.inflation_m >= 0.0) {
            return Err(MapError::BadConfig {
                field: "inflation_m",
                value: cfg.inflation_m,
                why: "must be finite and >= 0",
            });
        }
        if cfg.inflation_m / res > MAX_INFLATION_CELLS {
            return Err(MapError::BadConfig {
                field: "inflation_m",
                value: cfg.inflation_m,
                why: "must be at most 32 cells",
            });
        }
        let [nx, ny, nz] = dims;
        let bad = dims.iter().any(|&n| !(2..=MAX_CELLS_PER_AXIS).contains(&n));
        if bad || nx * ny * nz > MAX_CELLS {
            return Err(MapError::BadDims { nx, ny, nz });
        }
        let n = nx * ny * nz;
        let longest = nx.max(ny).max(nz);
        // occ + occ_scratch (u8), sq_out + sq_in (u32), dist_m (f32) per cell; the column masks
        // per (x, z) and (x, y) (u8); two lane buffers (i16); three u32 and two i64 line buffers.
        let bytes = n * (1 + 1 + 4 + 4 + 4)
            + nx * nz
            + nx * ny
            + 2 * nx * ny.max(nz) * 2
            + longest * (3 * 4 + 2 * 8);
        Ok(MapFootprint { dims, bytes })
    }

    /// Builds an empty window centred on the ENU origin (call [`recenter`](Self::recenter) to
    /// move it). Allocates every buffer the map will ever use.
    ///
    /// # Errors
    /// [`MapError::BadConfig`] for a non-finite or non-positive size or resolution, a negative
    /// or over-large inflation; [`MapError::BadDims`] when an axis has fewer than 2 or too many
    /// cells.
    pub fn new(cfg: MapConfig) -> Result<LocalMap, MapError> {
        let MapFootprint { dims, .. } = Self::footprint(&cfg)?;
        let res = cfg.resolution_m;
        let [nx, ny, nz] = dims;
        let n = nx * ny * nz;
        let longest = nx.max(ny).max(nz);
        let stamp = sphere_stamp(cfg.inflation_m / res);
        let extent_m = Vec3::new(nx as f64, ny as f64, nz as f64) * res;
        let mut map = LocalMap {
            inv_resolution: 1.0 / res,
            cfg,
            dims,
            origin_idx: [0; 3],
            occ: vec![FREE; n],
            occ_scratch: vec![FREE; n],
            sq_out: vec![0; n],
            sq_in: vec![0; n],
            dist_m: vec![0.0; n],
            any_y: vec![0; nx * nz],
            any_z: vec![0; nx * ny],
            line_f: vec![0; longest],
            line_g: vec![0; longest],
            line_out: vec![0; longest],
            env_v: vec![0; longest],
            env_f: vec![0; longest],
            lane_in: vec![0; nx * ny.max(nz)],
            lane_acc: vec![0; nx * ny.max(nz)],
            stamp,
            cap_m: extent_m.norm() as f32,
            stale: true,
            ground_z_m: f64::NEG_INFINITY,
            ground_credit_m: 0.0,
        };
        map.origin_idx = map.origin_for(&Vec3::zeros());
        map.update_esdf();
        Ok(map)
    }

    /// The configuration the map was built with.
    pub fn config(&self) -> &MapConfig {
        &self.cfg
    }

    /// ENU position (m) of the window's minimum corner.
    pub fn origin(&self) -> Vec3 {
        let r = self.cfg.resolution_m;
        Vec3::new(
            self.origin_idx[0] as f64 * r,
            self.origin_idx[1] as f64 * r,
            self.origin_idx[2] as f64 * r,
        )
    }

    /// ENU position (m) of the window's centre.
    pub fn center(&self) -> Vec3 {
        self.origin() + self.extent_m() * 0.5
    }

    /// Edge lengths of the window (m), whole cells.
    pub fn extent_m(&self) -> Vec3 {
        let [nx, ny, nz] = self.dims;
        Vec3::new(nx as f64, ny as f64, nz as f64) * self.cfg.resolution_m
    }

    /// Cell edge length (m).
    pub fn resolution(&self) -> f64 {
        self.cfg.resolution_m
    }

    /// Cells along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.occ.len()
    }

    /// Always `false`: a map has at least 2 x 2 x 2 cells.
    pub fn is_empty(&self) -> bool {
        self.occ.is_empty()
    }

    /// `true` when the occupancy changed since the last [`update_esdf`](Self::update_esdf).
    pub fn esdf_is_stale(&self) -> bool {
        self.stale
    }

    /// Linear index of a cell.
    #[inline]
    pub(crate) fn idx(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    /// The cell containing `p_enu_m`, `None` outside the window or for NaN.
    #[inline]
    pub fn cell_of(&self, p_enu_m: &Vec3) -> Option<[usize; 3]> {
        let o = self.origin();
        let inv = 1.0 / self.cfg.resolution_m;
        let mut c = [0usize; 3];
        for a in 0..3 {
            let u = ((p_enu_m[a] - o[a]) * inv).floor();
            // `!(u >= 0)` also rejects NaN.
            if !(u >= 0.0 && u < self.dims[a] as f64) {
                return None;
            }
            c[a] = u as usize;
        }
        Some(c)
    }

    /// ENU centre (m) of a cell (no bounds check: any index gives its lattice position).
    pub fn cell_center(&self, cell: [usize; 3]) -> Vec3 {
        let r = self.cfg.resolution_m;
        self.origin()
            + Vec3::new(
                cell[0] as f64 + 0.5,
                cell[1] as f64 + 0.5,
                cell[2] as f64 + 0.5,
            ) * r
    }

    /// `true` when `p_enu_m` lies inside the window.
    pub fn contains(&self, p_enu_m: &Vec3) -> bool {
        self.cell_of(p_enu_m).is_some()
    }

    /// `true` when `p_enu_m` lies in an occupied cell (`false` outside the window) or at or
    /// below the ground plane ([`set_ground_z_m`](Self::set_ground_z_m), anywhere).
    pub fn is_occupied(&self, p_enu_m: &Vec3) -> bool {
        p_enu_m.z <= self.ground_z_m
            || self
                .cell_of(p_enu_m)
                .is_some_and(|c| self.occ[self.idx(c)] == OCCUPIED)
    }

    /// Sets the ground plane: every point with `z <= ground_z_m` (ENU, m) counts as occupied,
    /// inside the window and beyond it, and the distance field reads at most the height above
    /// it (see "The ground" in the module docs). `None` (or a non-finite value) removes it.
    /// Takes effect at once (no ESDF update needed); never allocates.
    pub fn set_ground_z_m(&mut self, ground_z_m: Option<f64>) {
        self.ground_z_m = ground_z_m
            .filter(|z| z.is_finite())
            .unwrap_or(f64::NEG_INFINITY);
    }

    /// The ground plane's height (m), `None` when the map has none.
    pub fn ground_z_m(&self) -> Option<f64> {
        self.ground_z_m.is_finite().then_some(self.ground_z_m)
    }

    /// Sets the ground's credit (m, 0 by default; negative or non-finite: 0): where the ground
    /// is the nearer, the field reads the height above it plus `credit_m`, so a planner that
    /// keeps `d_min` from every obstacle keeps `d_min - credit_m` from the ground (see "The
    /// ground" in the module docs). Occupancy ([`is_occupied`](Self::is_occupied)) is unchanged.
    pub fn set_ground_credit_m(&mut self, credit_m: f64) {
        self.ground_credit_m = if credit_m.is_finite() && credit_m > 0.0 {
            credit_m
        } else {
            0.0
        };
    }

    /// The ground's credit (m).
    pub fn ground_credit_m(&self) -> f64 {
        self.ground_credit_m
    }

    /// `Some(true)` when the cell is occupied, `None` for an index outside the window.
    pub fn cell_is_occupied(&self, cell: [usize; 3]) -> Option<bool> {
        self.in_dims(cell)
            .then(|| self.occ[self.idx(cell)] == OCCUPIED)
    }

    fn in_dims(&self, c: [usize; 3]) -> bool {
        c[0] < self.dims[0] && c[1] < self.dims[1] && c[2] < self.dims[2]
    }

    /// Sets one cell's occupancy; returns `false` (and does nothing) outside the window.
    pub fn set_cell(&mut self, cell: [usize; 3], occupied: bool) -> bool {
        if !self.in_dims(cell) {
            return false;
        }
        let i = self.idx(cell);
        self.occ[i] = if occupied { OCCUPIED } else { FREE };
        self.stale = true;
        true
    }

    /// Number of occupied cells.
    pub fn occupied_count(&self) -> usize {
        self.occ.iter().filter(|&&o| o == OCCUPIED).count()
    }

    /// Global lattice origin of a window centred (to the nearest cell) on `c`.
    fn origin_for(&self, c: &Vec3) -> [i64; 3] {
        let mut o = [0i64; 3];
        for (a, oa) in o.iter_mut().enumerate() {
            // `as` saturates on overflow; callers reject NaN first.
            *oa = (c[a] / self.cfg.resolution_m - 0.5 * self.dims[a] as f64).round() as i64;
        }
        o
    }

    /// Moves the window so that its centre is as close as the lattice allows to
    /// `center_enu_m`. Cells in both the old and the new window keep their occupancy; cells
    /// that enter the window are free. Returns `true` when the window moved; a non-finite
    /// centre leaves the map unchanged and returns `false`. Never allocates.
    pub fn recenter(&mut self, center_enu_m: &Vec3) -> bool {
        if !center_enu_m.iter().all(|v| v.is_finite()) {
            return false;
        }
        let o = self.origin_for(center_enu_m);
        self.shift_to(o)
    }

    /// Moves the window so that its minimum corner is the lattice point nearest to
    /// `min_corner_enu_m`; otherwise as [`recenter`](Self::recenter).
    pub fn set_origin(&mut self, min_corner_enu_m: &Vec3) -> bool {
        if !min_corner_enu_m.iter().all(|v| v.is_finite()) {
            return false;
        }
        let mut o = [0i64; 3];
        for (a, oa) in o.iter_mut().enumerate() {
            *oa = (min_corner_enu_m[a] / self.cfg.resolution_m).round() as i64;
        }
        self.shift_to(o)
    }

    fn shift_to(&mut self, new_o: [i64; 3]) -> bool {
        if new_o == self.origin_idx {
            return false;
        }
        let [nx, ny, nz] = self.dims;
        // Shift d = new - old: new cell i holds old cell i + d.
        let mut d = [0i64; 3];
        for a in 0..3 {
            d[a] = new_o[a].saturating_sub(self.origin_idx[a]);
        }
        self.occ_scratch.fill(FREE);
        let overlap = |n: usize, d: i64| -> Option<(usize, usize, usize)> {
            // new range [lo, hi) such that old = new + d in [0, n).
            let n_i = n as i64;
            if d >= n_i || d <= -n_i {
                return None;
            }
            let lo = (-d).max(0);
            let hi = (n_i - d).min(n_i);
            Some((lo as usize, hi as usize, (lo + d) as usize))
        };
        if let (Some((x0, x1, ox)), Some((y0, y1, oy)), Some((z0, z1, oz))) =
            (overlap(nx, d[0]), overlap(ny, d[1]), overlap(nz, d[2]))
        {
            let w = x1 - x0;
            for (k, z) in (z0..z1).enumerate() {
                for (j, y) in (y0..y1).enumerate() {
                    let dst = x0 + nx * (y + ny * z);
                    let src = ox + nx * ((oy + j) + ny * (oz + k));
                    self.occ_scratch[dst..dst + w].copy_from_slice(&self.occ[src..src + w]);
                }
            }
        }
        std::mem::swap(&mut self.occ, &mut self.occ_scratch);
        self.origin_idx = new_o;
        self.stale = true;
        true
    }

    /// Marks every cell free.
    pub fn clear(&mut self) {
        self.occ.fill(FREE);
        self.stale = true;
    }

    /// Marks each point's cell and every cell whose centre lies within `inflation_m` of that
    /// cell's centre occupied. Points outside the window (or non-finite) are skipped; the
    /// inflation stamp is clipped at the window's edge. Returns how many points fell inside the
    /// window. Never allocates.
    pub fn insert_points(&mut self, points_enu_m: &[Vec3]) -> usize {
        let mut inside = 0;
        let [nx, ny, nz] = self.dims;
        let (nx_i, ny_i, nz_i) = (nx as i64, ny as i64, nz as i64);
        for p in points_enu_m {
            let Some(c) = self.cell_of(p) else {
                continue;
            };
            inside += 1;
            let (cx, cy, cz) = (c[0] as i64, c[1] as i64, c[2] as i64);
            for s in &self.stamp {
                let (x, y, z) = (cx + s[0] as i64, cy + s[1] as i64, cz + s[2] as i64);
                if x >= 0 && x < nx_i && y >= 0 && y < ny_i && z >= 0 && z < nz_i {
                    self.occ[(x + nx_i * (y + ny_i * z)) as usize] = OCCUPIED;
                }
            }
        }
        if inside > 0 {
            self.stale = true;
        }
        inside
    }

    /// Cell index range `[lo, hi)` along axis `a` of the cells that overlap `[min, max]` (m),
    /// clipped to the window (empty when disjoint or for NaN).
    pub(crate) fn overlap_range(&self, a: usize, min: f64, max: f64) -> (usize, usize) {
        let o = self.origin()[a];
        let r = self.cfg.resolution_m;
        let n = self.dims[a] as f64;
        let lo = ((min - o) / r).floor().max(0.0);
        let hi = (((max - o) / r).floor() + 1.0).min(n);
        if lo < hi {
            (lo as usize, hi as usize)
        } else {
            (0, 0)
        }
    }

    /// Cell index range `[lo, hi)` along axis `a` of the cells whose centres lie in
    /// `[min, max]` (m), clipped to the window.
    pub(crate) fn center_range(&self, a: usize, min: f64, max: f64) -> (usize, usize) {
        let o = self.origin()[a];
        let r = self.cfg.resolution_m;
        let n = self.dims[a] as f64;
        let lo = ((min - o) / r - 0.5).ceil().max(0.0);
        let hi = (((max - o) / r - 0.5).floor() + 1.0).min(n);
        if lo < hi {
            (lo as usize, hi as usize)
        } else {
            (0, 0)
        }
    }

    /// Marks occupied every cell that overlaps the axis-aligned box `[min_enu_m, max_enu_m]`
    /// (conservative: a box thinner than a cell still marks the cells it touches). No
    /// inflation is added. Returns the number of cells marked (including ones already occupied).
    pub fn set_occupied_box(&mut self, min_enu_m: &Vec3, max_enu_m: &Vec3) -> usize {
        let rx = self.overlap_range(0, min_enu_m.x, max_enu_m.x);
        let ry = self.overlap_range(1, min_enu_m.y, max_enu_m.y);
        let rz = self.overlap_range(2, min_enu_m.z, max_enu_m.z);
        self.fill_cells(rx, ry, rz, OCCUPIED)
    }

    /// Marks free every cell whose centre lies inside `[min_enu_m, max_enu_m]`. Returns the
    /// number of cells touched.
    pub fn set_free_box(&mut self, min_enu_m: &Vec3, max_enu_m: &Vec3) -> usize {
        let rx = self.center_range(0, min_enu_m.x, max_enu_m.x);
        let ry = self.center_range(1, min_enu_m.y, max_enu_m.y);
        let rz = self.center_range(2, min_enu_m.z, max_enu_m.z);
        self.fill_cells(rx, ry, rz, FREE)
    }

    fn fill_cells(
        &mut self,
        rx: (usize, usize),
        ry: (usize, usize),
        rz: (usize, usize),
        value: u8,
    ) -> usize {
        let [nx, ny, _] = self.dims;
        let mut count = 0;
        for z in rz.0..rz.1 {
            for y in ry.0..ry.1 {
                let row = nx * (y + ny * z);
                self.occ[row + rx.0..row + rx.1].fill(value);
                count += rx.1 - rx.0;
            }
        }
        if count > 0 {
            self.stale = true;
        }
        count
    }
}

/// Integer offsets (in cells) of every cell whose centre lies within `radius_cells` of the
/// origin cell's centre (always includes the origin cell).
fn sphere_stamp(radius_cells: f64) -> Vec<[i32; 3]> {
    let r = radius_cells.floor() as i32;
    let r2 = radius_cells * radius_cells + 1e-9;
    let mut out = Vec::new();
    for dz in -r..=r {
        for dy in -r..=r {
            for dx in -r..=r {
                let d2 = f64::from(dx * dx + dy * dy + dz * dz);
                if d2 <= r2 {
                    out.push([dx, dy, dz]);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> MapConfig {
        MapConfig {
            size_m: Vec3::new(2.0, 1.5, 1.0),
            resolution_m: 0.1,
            inflation_m: 0.0,
        }
    }

    #[test]
    fn footprint_is_what_new_allocates() {
        for c in [
            cfg(),
            MapConfig {
                size_m: Vec3::new(5.5, 3.0, 7.25),
                resolution_m: 0.1,
                inflation_m: 0.2,
            },
        ] {
            let f = LocalMap::footprint(&c).unwrap();
            let m = LocalMap::new(c).unwrap();
            assert_eq!(f.dims, m.dims);
            let held = m.occ.len()
                + m.occ_scratch.len()
                + 4 * (m.sq_out.len() + m.sq_in.len() + m.dist_m.len())
                + m.any_y.len()
                + m.any_z.len()
                + 2 * (m.lane_in.len() + m.lane_acc.len())
                + 4 * (m.line_f.len() + m.line_g.len() + m.line_out.len())
                + 8 * (m.env_v.len() + m.env_f.len());
            assert_eq!(f.bytes, held);
        }
        // The issue-12 config (100 m cube at 0.2 m) is refused by the cell limit or costs GiB:
        // either way it is known before anything is allocated.
        let big = MapConfig {
            size_m: Vec3::new(100.0, 100.0, 100.0),
            resolution_m: 0.2,
            inflation_m: 0.0,
        };
        match LocalMap::footprint(&big) {
            Ok(f) => assert!(f.bytes > 1 << 30, "{f:?}"),
            Err(e) => assert!(matches!(e, MapError::BadDims { .. }), "{e}"),
        }
    }

    #[test]
    fn dims_round_float_noise() {
        let m = LocalMap::new(MapConfig {
            size_m: Vec3::new(5.5, 5.5, 4.5),
            resolution_m: 0.1,
            inflation_m: 0.2,
        })
        .unwrap();
        assert_eq!(m.dims(), [55, 55, 45]);
    }

    #[test]
    fn bad_configs_are_errors() {
        for (s, r, i) in [
            (1.0, 0.0, 0.0),
            (1.0, f64::NAN, 0.0),
            (f64::INFINITY, 0.1, 0.0),
            (-1.0, 0.1, 0.0),
            (1.0, 0.1, -0.1),
            (1.0, 0.1, 100.0),
            (0.1, 0.1, 0.0),
            (1e9, 0.1, 0.0),
        ] {
            let c = MapConfig {
                size_m: Vec3::new(s, 1.0, 1.0),
                resolution_m: r,
                inflation_m: i,
            };
            assert!(LocalMap::new(c).is_err(), "{s} {r} {i}");
        }
    }

    #[test]
    fn cell_lookup_and_centres() {
        let m = LocalMap::new(cfg()).unwrap();
        assert_eq!(m.dims(), [20, 15, 10]);
        let c = m.cell_of(&Vec3::new(0.01, 0.01, 0.01)).unwrap();
        let ctr = m.cell_center(c);
        assert!((ctr - Vec3::new(0.05, 0.05, 0.05)).norm() < 1e-12);
        assert!(m.cell_of(&Vec3::new(f64::NAN, 0.0, 0.0)).is_none());
        assert!(!m.contains(&Vec3::new(5.0, 0.0, 0.0)));
    }

    #[test]
    fn inflation_stamp_is_a_sphere() {
        assert_eq!(sphere_stamp(0.0).len(), 1);
        assert_eq!(sphere_stamp(1.0).len(), 7);
        assert_eq!(sphere_stamp(2.0).len(), 33);
    }
}
