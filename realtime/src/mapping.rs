//! Mapping: point cloud -> occupancy -> ESDF into a rolling [`LocalMap`], handed to the planner
//! loop through a lock-free triple buffer.
//!
//! ## Why a triple buffer
//! The ESDF update takes milliseconds on the (normal-priority) mapping thread; the planner loop
//! must never wait for it. The writer ([`MapBuilder`]) accumulates clouds in its own master map,
//! copies it into its write buffer and publishes with one atomic swap; the reader ([`MapView`])
//! takes the newest published buffer with one atomic swap at a replan and then owns it
//! exclusively while it plans. Neither side ever waits, and no buffer is freed on the loop.
//!
//! The copy of the master into the write buffer allocates (a `LocalMap` clone): that happens on
//! the mapping thread only. The loop side allocates nothing.
//!
//! ## The ground
//! Every map of the channel has a ground plane at [`GROUND_Z_M`] (z = 0 of the take-off frame:
//! the stack flies in PX4's local frame, whose origin is where the vehicle started, on the
//! ground), set before the first cloud, so the planner keeps its clearance above the ground and
//! no trajectory goes through it even where the LiDAR has not seen the ground (or returns no
//! ground points at all, as the simulated one does). See `planner::map` ("The ground").
//!
//! The ground carries a credit of [`GROUND_CREDIT_M`]: the planner keeps `d_min - 0.4 m` from
//! it instead of `d_min`, i.e. 0.3 m with the shipped configs' `d_min_m = 0.7` (sized for
//! obstacles seen by the LiDAR and passed at speed with PX4's lag; the ground is flat, known
//! and PX4 holds height to ~0.1 m). Imagined paths fly as low as the fence floor
//! (`failsafe.fence_min_altitude_m`, 0.5 m; UAV-Flow's descents are clamped there), which `d_min`
//! from the ground would forbid. A `d_min_m` below 0.6 m leaves less than 0.2 m of clearance.

use planner::map::{LocalMap, MapConfig, MapError};
use planner::Vec3;
use std::cell::UnsafeCell;
// Under `--cfg loom` the index word is a loom atomic so that realtime/tests/loom_mapping.rs can
// model-check the hand-over (scripts/loom); the normal build is unchanged.
#[cfg(loom)]
use loom::sync::atomic::{AtomicU8, Ordering};
#[cfg(not(loom))]
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

const DIRTY: u8 = 0b100;
const INDEX: u8 = 0b011;

struct Shared<T> {
    bufs: [UnsafeCell<T>; 3],
    /// Index of the middle buffer, with `DIRTY` set when it holds a publication the reader has
    /// not taken.
    middle: AtomicU8,
}

// SAFETY: each of the three buffers is owned by exactly one of {writer, middle, reader} at any
// time; ownership changes only through the atomic swap of `middle` (AcqRel), which orders the
// previous owner's accesses before the next owner's. `T: Send` is needed to move values between
// threads this way; no `&T` is ever shared between the two sides.
unsafe impl<T: Send> Sync for Shared<T> {}

/// The writing half of a triple buffer.
pub struct TripleWriter<T> {
    shared: Arc<Shared<T>>,
    w: u8,
}

/// The reading half of a triple buffer.
pub struct TripleReader<T> {
    shared: Arc<Shared<T>>,
    r: u8,
}

/// A triple buffer of three values (start-up only: they are moved in here).
pub fn triple_buffer<T: Send>(a: T, b: T, c: T) -> (TripleWriter<T>, TripleReader<T>) {
    let shared = Arc::new(Shared {
        bufs: [UnsafeCell::new(a), UnsafeCell::new(b), UnsafeCell::new(c)],
        middle: AtomicU8::new(1),
    });
    (
        TripleWriter {
            shared: shared.clone(),
            w: 0,
        },
        TripleReader { shared, r: 2 },
    )
}

impl<T: Send> TripleWriter<T> {
    /// The buffer the writer owns.
    pub fn write(&mut self) -> &mut T {
        // SAFETY: buffer `w` is owned by this writer (see `Shared`); `&mut self` makes this the
        // only reference to it.
        unsafe { &mut *self.shared.bufs[usize::from(self.w)].get() }
    }

    /// Publishes the write buffer (it becomes the newest value) and takes the middle buffer as
    /// the next write buffer. Wait-free.
    pub fn publish(&mut self) {
        let old = self.shared.middle.swap(self.w | DIRTY, Ordering::AcqRel);
        self.w = old & INDEX;
    }
}

impl<T: Send> TripleReader<T> {
    /// Takes the newest publication, if there is one the reader has not taken. Wait-free.
    pub fn update(&mut self) -> bool {
        if self.shared.middle.load(Ordering::Acquire) & DIRTY == 0 {
            return false;
        }
        let old = self.shared.middle.swap(self.r, Ordering::AcqRel);
        self.r = old & INDEX;
        true
    }

    /// The buffer the reader owns (the newest it took).
    pub fn read(&self) -> &T {
        // SAFETY: buffer `r` is owned by this reader; the writer never touches it until the
        // reader hands it back through `update`, which needs `&mut self`.
        unsafe { &*self.shared.bufs[usize::from(self.r)].get() }
    }
}

/// Counters of the mapping side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MappingStats {
    /// Clouds integrated.
    pub clouds: u64,
    /// Points that fell inside the window.
    pub points_inside: u64,
    /// Clouds refused (non-finite sensor origin).
    pub refused: u64,
}

/// The writer: accumulates point clouds and publishes ESDF-updated maps.
pub struct MapBuilder {
    master: LocalMap,
    writer: TripleWriter<LocalMap>,
    stats: MappingStats,
}

/// The reader (planner loop side): the newest published map.
pub struct MapView {
    reader: TripleReader<LocalMap>,
    maps_taken: u64,
}

/// Height of the ground plane of the stack's maps in the take-off frame, m (ENU z).
pub const GROUND_Z_M: f64 = 0.0;

/// The ground's credit in the stack's maps, m (see the module docs): the planner keeps
/// `d_min - GROUND_CREDIT_M` from the ground, 0.3 m with the shipped `d_min_m = 0.7`.
pub const GROUND_CREDIT_M: f64 = 0.4;

/// Copies of the map the mapping pipeline keeps: the master the builder writes and the three
/// buffers of the triple buffer the planner reads.
pub const MAP_COPIES: usize = 4;

/// The most memory the maps may take [bytes]: 1 GiB, a quarter of the smallest Orin NX (shared
/// with the GPU and the inference models). A 100 m cube at 0.2 m would need 7 GiB.
pub const MAX_MAP_MEMORY_BYTES: usize = 1 << 30;

/// What the mapping pipeline's maps take for `cfg`: (cells per axis, bytes of all
/// [`MAP_COPIES`]), computed without allocating.
///
/// # Errors
/// The configuration is invalid, or the maps would exceed [`MAX_MAP_MEMORY_BYTES`]
/// ([`MapError::OverMemoryLimit`]).
pub fn map_memory(cfg: &MapConfig) -> Result<([usize; 3], usize), MapError> {
    let f = LocalMap::footprint(cfg)?;
    let bytes = f.bytes.saturating_mul(MAP_COPIES);
    if bytes > MAX_MAP_MEMORY_BYTES {
        let [nx, ny, nz] = f.dims;
        return Err(MapError::OverMemoryLimit {
            nx,
            ny,
            nz,
            copies: MAP_COPIES,
            mib: bytes as f64 / (1 << 20) as f64,
            limit_mib: MAX_MAP_MEMORY_BYTES as f64 / (1 << 20) as f64,
        });
    }
    Ok((f.dims, bytes))
}

/// A map channel: builder and view over four [`LocalMap`]s of `cfg` (allocated here), each with
/// the ground plane at [`GROUND_Z_M`]. A map over [`MAX_MAP_MEMORY_BYTES`] is refused before
/// anything is allocated.
///
/// # Errors
/// The map configuration is refused ([`MapError`]).
pub fn map_channel(cfg: MapConfig) -> Result<(MapBuilder, MapView), MapError> {
    map_memory(&cfg)?;
    let mut master = LocalMap::new(cfg)?;
    master.set_ground_z_m(Some(GROUND_Z_M));
    master.set_ground_credit_m(GROUND_CREDIT_M);
    let (writer, reader) = triple_buffer(master.clone(), master.clone(), master.clone());
    Ok((
        MapBuilder {
            master,
            writer,
            stats: MappingStats::default(),
        },
        MapView {
            reader,
            maps_taken: 0,
        },
    ))
}

impl MapBuilder {
    /// Integrates one cloud seen from `sensor_origin_enu_m`: recentre the window on the
    /// sensor, insert the points, update the ESDF, publish. Returns the points inside the
    /// window; a non-finite origin refuses the cloud (counted) and returns 0.
    pub fn push_point_cloud(&mut self, points_enu_m: &[Vec3], sensor_origin_enu_m: &Vec3) -> usize {
        if !sensor_origin_enu_m.iter().all(|x| x.is_finite()) {
            self.stats.refused += 1;
            return 0;
        }
        self.master.recenter(sensor_origin_enu_m);
        let inside = self.master.insert_points(points_enu_m);
        self.master.update_esdf();
        *self.writer.write() = self.master.clone();
        self.writer.publish();
        self.stats.clouds += 1;
        self.stats.points_inside += inside as u64;
        inside
    }

    /// Counters.
    pub fn stats(&self) -> MappingStats {
        self.stats
    }
}

impl MapView {
    /// Takes the newest published map, if any (call once per replan). Wait-free, no allocation.
    pub fn refresh(&mut self) -> bool {
        let took = self.reader.update();
        if took {
            self.maps_taken += 1;
        }
        took
    }

    /// The map in hand (an empty window at the origin before the first publication).
    pub fn map(&self) -> &LocalMap {
        self.reader.read()
    }

    /// How many publications the loop has taken.
    pub fn maps_taken(&self) -> u64 {
        self.maps_taken
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planner::DistanceField;

    #[test]
    fn triple_buffer_hands_over_the_newest_and_never_shares_a_buffer() {
        let (mut w, mut r) = triple_buffer(0u32, 0, 0);
        assert!(!r.update());
        *w.write() = 1;
        w.publish();
        *w.write() = 2;
        w.publish();
        assert!(r.update());
        assert_eq!(*r.read(), 2, "newest wins");
        assert!(!r.update());
        *w.write() = 3;
        assert_eq!(*r.read(), 2, "unpublished writes are invisible");
        w.publish();
        assert!(r.update());
        assert_eq!(*r.read(), 3);
    }

    #[test]
    fn triple_buffer_across_threads_is_monotonic() {
        let (mut w, mut r) = triple_buffer([0u64; 64], [0; 64], [0; 64]);
        let t = std::thread::spawn(move || {
            for i in 1..=20_000u64 {
                *w.write() = [i; 64];
                w.publish();
            }
        });
        let mut last = 0;
        while last < 20_000 {
            if r.update() {
                let v = *r.read();
                assert!(v.iter().all(|&x| x == v[0]), "torn buffer");
                assert!(v[0] > last, "went backwards: {} after {last}", v[0]);
                last = v[0];
            }
        }
        t.join().expect("writer");
    }

    #[test]
    fn a_pushed_cloud_reaches_the_view() {
        let cfg = MapConfig {
            size_m: Vec3::new(4.0, 4.0, 2.0),
            resolution_m: 0.1,
            inflation_m: 0.0,
        };
        let (mut b, mut v) = map_channel(cfg).expect("map");
        let origin = Vec3::new(10.0, 0.0, 1.0);
        let n = b.push_point_cloud(&[Vec3::new(11.0, 0.0, 1.0)], &origin);
        assert_eq!(n, 1);
        assert!(v.refresh());
        let d = v.map().distance(&Vec3::new(11.5, 0.0, 1.0));
        assert!((d - 0.5).abs() < 0.15, "{d}");
        assert_eq!(b.push_point_cloud(&[], &Vec3::new(f64::NAN, 0.0, 0.0)), 0);
        assert_eq!(b.stats().refused, 1);
    }

    #[test]
    fn every_map_of_the_channel_has_the_ground_before_and_after_a_cloud() {
        let cfg = MapConfig {
            size_m: Vec3::new(4.0, 4.0, 4.0),
            resolution_m: 0.1,
            inflation_m: 0.0,
        };
        let (mut b, mut v) = map_channel(cfg).expect("map");
        // before the first publication: the view's initial buffer
        assert_eq!(v.map().ground_z_m(), Some(GROUND_Z_M));
        assert_eq!(v.map().ground_credit_m(), GROUND_CREDIT_M);
        // 0.3 m above the ground reads 0.7 m: the shipped d_min is met 0.3 m above the ground
        let (d, g) = v.map().distance_and_gradient(&Vec3::new(0.0, 0.0, 0.3));
        assert!((d - 0.7).abs() < 1e-12 && g == Vec3::z(), "{d} {g}");
        assert!(v.map().distance(&Vec3::new(0.0, 0.0, -0.5)) < 0.0);
        b.push_point_cloud(&[Vec3::new(20.0, 0.0, 1.0)], &Vec3::new(20.0, 0.0, 1.0));
        assert!(v.refresh());
        assert_eq!(v.map().ground_z_m(), Some(GROUND_Z_M));
        assert!(v.map().is_occupied(&Vec3::new(20.0, 1.0, -0.01)));
        assert!((v.map().distance(&Vec3::new(21.0, 1.0, 0.2)) - 0.6).abs() < 1e-12);
    }
}
