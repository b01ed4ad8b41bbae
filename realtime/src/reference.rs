//! The reference polyline as the planner loop sees it: a fixed-capacity `Copy` value, the
//! newest-wins mailbox that carries it from the inference thread, and its staleness.
//!
//! ## Why fixed capacity
//! The loop copies the reference out of the mailbox without allocating: a polyline is at most
//! [`MAX_REFERENCE_POINTS`] points (the world model's 81 frames fit with room to spare); longer
//! ones are refused at the producer with an error, never truncated silently.
//!
//! ## Never waiting on inference
//! [`ReferenceMailbox`] is a seqlock slot: the loop copies the newest reference or, when the
//! (lower-priority) producer lapped it, keeps the one it has and looks again next tick.

use crate::clock::Clock;
use crate::slot::LatestSlot;
use planner::Vec3;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Most points a reference polyline may hold.
pub const MAX_REFERENCE_POINTS: usize = 128;

/// Why a polyline was refused as a reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ReferenceError {
    /// No points.
    #[error("reference polyline is empty")]
    Empty,
    /// More than [`MAX_REFERENCE_POINTS`].
    #[error("reference polyline has {0} points; at most {MAX_REFERENCE_POINTS} allowed")]
    TooLong(usize),
    /// A coordinate is NaN or infinite.
    #[error("reference polyline point {0} is not finite")]
    NotFinite(usize),
}

/// The frame a reference's points are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReferenceFrame {
    /// The autopilot's local frame (ENU of PX4's local origin), as imagined polylines are once
    /// moved from their capture pose, and as the simulator's world is.
    #[default]
    Local,
    /// Relative to the vehicle's pose when the mission starts: x ahead along its heading, y to
    /// its left, z up from where it stands (a scenario or file reference without
    /// `frame = "local"`). The loop moves the points onto that pose before flying them.
    MissionStart,
}

/// A world-frame ENU reference polyline of at most [`MAX_REFERENCE_POINTS`] points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    points: [Vec3; MAX_REFERENCE_POINTS],
    len: usize,
    /// The frame of the points ([`ReferenceFrame::Local`] once anchored).
    pub frame: ReferenceFrame,
    /// When the producer captured the frame it was imagined from (injected clock), ns.
    pub captured_ns: u64,
    /// Producer's sequence number (increasing).
    pub seq: u64,
    /// When it was published into the mailbox (injected clock), ns.
    pub published_ns: u64,
}

impl Reference {
    /// Copies `points_enu_m` into a reference.
    ///
    /// # Errors
    /// Empty, too long, or a non-finite point (with its index).
    pub fn new(
        points_enu_m: &[Vec3],
        captured_ns: u64,
        seq: u64,
    ) -> Result<Reference, ReferenceError> {
        if points_enu_m.is_empty() {
            return Err(ReferenceError::Empty);
        }
        if points_enu_m.len() > MAX_REFERENCE_POINTS {
            return Err(ReferenceError::TooLong(points_enu_m.len()));
        }
        let mut points = [Vec3::zeros(); MAX_REFERENCE_POINTS];
        for (i, p) in points_enu_m.iter().enumerate() {
            if !p.iter().all(|x| x.is_finite()) {
                return Err(ReferenceError::NotFinite(i));
            }
            points[i] = *p;
        }
        Ok(Reference {
            points,
            len: points_enu_m.len(),
            frame: ReferenceFrame::Local,
            captured_ns,
            seq,
            published_ns: captured_ns,
        })
    }

    /// The same points in `frame`.
    pub fn in_frame(mut self, frame: ReferenceFrame) -> Reference {
        self.frame = frame;
        self
    }

    /// Moves a [`ReferenceFrame::MissionStart`] reference onto the mission-start pose
    /// (`p0_enu_m`, heading `yaw0_enu_rad`): p = p0 + Rz(yaw0) p_rel; the frame becomes
    /// [`ReferenceFrame::Local`]. A local reference is left as it is.
    pub fn anchor_at(&mut self, p0_enu_m: Vec3, yaw0_enu_rad: f64) {
        if self.frame != ReferenceFrame::MissionStart {
            return;
        }
        let (s, c) = yaw0_enu_rad.sin_cos();
        for p in &mut self.points[..self.len] {
            let (x, y) = (p.x, p.y);
            *p = p0_enu_m + Vec3::new(c * x - s * y, s * x + c * y, p.z);
        }
        self.frame = ReferenceFrame::Local;
    }

    /// Keeps the first `n` points (at least one; no-op when `n` is not shorter).
    pub fn truncate(&mut self, n: usize) {
        self.len = self.len.min(n.max(1));
    }

    /// A one-point reference at the origin: the initial value of buffers, never flown (the
    /// executive tracks whether it holds a real reference).
    pub fn placeholder() -> Reference {
        Reference {
            points: [Vec3::zeros(); MAX_REFERENCE_POINTS],
            len: 1,
            frame: ReferenceFrame::Local,
            captured_ns: 0,
            seq: 0,
            published_ns: 0,
        }
    }

    /// The points.
    pub fn points(&self) -> &[Vec3] {
        &self.points[..self.len]
    }

    /// The last point (the end of the reference).
    pub fn end_enu_m(&self) -> Vec3 {
        self.points[self.len.saturating_sub(1)]
    }

    /// Total length, m.
    pub fn length_m(&self) -> f64 {
        self.points().windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// Newest-wins mailbox for references: the producer overwrites, the loop takes the newest it
/// has not seen, without ever blocking (a [`LatestSlot`] seqlock: the writer never waits for the
/// loop, the loop retries a bounded number of times and otherwise keeps what it has).
///
/// One producer at a time (the inference thread, or the lockstep driver).
pub struct ReferenceMailbox {
    slot: LatestSlot<Reference>,
}

impl Default for ReferenceMailbox {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for ReferenceMailbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceMailbox")
            .field("published", &self.published())
            .finish()
    }
}

impl ReferenceMailbox {
    /// An empty mailbox.
    pub fn new() -> ReferenceMailbox {
        ReferenceMailbox {
            slot: LatestSlot::new(Reference::placeholder()),
        }
    }

    /// Producer side: replaces whatever is there, stamped `published_ns = now_ns`. Wait-free.
    pub fn publish(&self, mut reference: Reference, now_ns: u64) {
        reference.published_ns = now_ns;
        self.slot.publish(reference);
    }

    /// How many references have been published.
    pub fn published(&self) -> u64 {
        self.slot.version()
    }

    /// Loop side: copies the newest reference into `out` when one was published after
    /// `*seen` (the publish count the caller last took), and updates `*seen`. Never blocks:
    /// returns `false` when nothing is new (or a read was lapped past the retry bound).
    pub fn take_newer(&self, seen: &mut u64, out: &mut Reference) -> bool {
        if self.slot.version() == *seen {
            return false;
        }
        match self.slot.read() {
            Some(s) if s.version != *seen => {
                *out = s.value;
                *seen = s.version;
                true
            }
            _ => false,
        }
    }
}

/// The inference worker's sink: each validated polyline becomes a [`Reference`] in the mailbox
/// (newest wins), stamped on the executive's clock. Runs on the inference thread.
pub struct MailboxSink {
    mailbox: Arc<ReferenceMailbox>,
    clock: Arc<dyn Clock>,
    seq: AtomicU64,
    refused: AtomicU64,
}

impl MailboxSink {
    /// A sink publishing into `mailbox`, stamping with `clock`.
    pub fn new(mailbox: Arc<ReferenceMailbox>, clock: Arc<dyn Clock>) -> MailboxSink {
        MailboxSink {
            mailbox,
            clock,
            seq: AtomicU64::new(0),
            refused: AtomicU64::new(0),
        }
    }

    /// Polylines refused (empty, too long, not finite).
    pub fn refused(&self) -> u64 {
        self.refused.load(Ordering::Relaxed)
    }
}

impl inference::worker::PolylineSink for MailboxSink {
    fn publish(&self, p: inference::polyline::Polyline) {
        let mut pts = [Vec3::zeros(); MAX_REFERENCE_POINTS];
        let n = p.points_enu_m.len().min(MAX_REFERENCE_POINTS + 1);
        if n > MAX_REFERENCE_POINTS {
            self.refused.fetch_add(1, Ordering::Relaxed);
            return;
        }
        for (dst, src) in pts.iter_mut().zip(p.points_enu_m.iter()) {
            *dst = Vec3::new(src[0], src[1], src[2]);
        }
        let seq = self.seq.fetch_add(1, Ordering::Relaxed) + 1;
        match Reference::new(&pts[..n], p.stamp_ns, seq) {
            Ok(r) => self.mailbox.publish(r, self.clock.now_ns()),
            Err(_) => {
                self.refused.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The executive's clock as the inference worker's clock, so that its heartbeat and the
/// polylines' stamps share the executive's time base.
pub struct WorkerClock(pub Arc<dyn Clock>);

impl inference::worker::Clock for WorkerClock {
    fn now_ns(&self) -> u64 {
        self.0.now_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_bad_polylines_with_the_reason() {
        assert_eq!(Reference::new(&[], 0, 0), Err(ReferenceError::Empty));
        let long = vec![Vec3::zeros(); MAX_REFERENCE_POINTS + 1];
        assert_eq!(
            Reference::new(&long, 0, 0),
            Err(ReferenceError::TooLong(129))
        );
        let bad = [Vec3::zeros(), Vec3::new(f64::NAN, 0.0, 0.0)];
        assert_eq!(
            Reference::new(&bad, 0, 0),
            Err(ReferenceError::NotFinite(1))
        );
        let ok = Reference::new(&[Vec3::zeros(), Vec3::new(3.0, 4.0, 0.0)], 5, 1).expect("ok");
        assert_eq!(ok.points().len(), 2);
        assert!((ok.length_m() - 5.0).abs() < 1e-12);
    }

    #[test]
    fn mailbox_is_newest_wins_and_reports_only_new() {
        let m = ReferenceMailbox::new();
        let mut seen = 0;
        let mut out = Reference::new(&[Vec3::zeros()], 0, 0).expect("ok");
        assert!(!m.take_newer(&mut seen, &mut out));
        for i in 1..=3u64 {
            m.publish(
                Reference::new(&[Vec3::new(i as f64, 0.0, 0.0)], i, i).expect("ok"),
                10 + i,
            );
        }
        assert!(m.take_newer(&mut seen, &mut out));
        assert_eq!(out.seq, 3);
        assert_eq!(out.published_ns, 13);
        assert!(!m.take_newer(&mut seen, &mut out));
    }

    #[test]
    fn the_worker_sink_publishes_references_on_the_executive_clock() {
        use inference::worker::PolylineSink;
        let clock = crate::clock::SimClock::new(777);
        let mb = Arc::new(ReferenceMailbox::new());
        let sink = MailboxSink::new(mb.clone(), Arc::new(clock.clone()));
        let mut p = inference::polyline::Polyline::new(5, inference::polyline::Pose::IDENTITY);
        for k in 0..3 {
            p.points_enu_m.push([k as f64, 0.0, 1.0]).expect("capacity");
        }
        sink.publish(p);
        let mut seen = 0;
        let mut out = Reference::placeholder();
        assert!(mb.take_newer(&mut seen, &mut out));
        assert_eq!(out.points().len(), 3);
        assert_eq!((out.captured_ns, out.published_ns, out.seq), (5, 777, 1));
        sink.publish(inference::polyline::Polyline::new(
            6,
            inference::polyline::Pose::IDENTITY,
        ));
        assert_eq!(sink.refused(), 1, "an empty polyline is refused");
        assert_eq!(
            inference::worker::Clock::now_ns(&WorkerClock(Arc::new(clock))),
            777
        );
    }
}
