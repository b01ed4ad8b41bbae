//! Camera frames and the sources they come from, behind one trait.
//!
//! ## Overview
//! [`Frame256`] is one 256 x 256 RGB8 camera frame (the world model's resolution), held in a
//! fixed box allocated once by whoever owns it. [`FrameSource::next_frame`] fills a caller-owned
//! frame, so a steady stream of frames allocates nothing. Sources:
//! - [`PnmSequence`]: binary PPM (P6) / PGM (P5) files, 256 x 256, maxval 255 (no image crate);
//! - [`ChannelSource`]: frames pushed by another thread through a [`FrameFeeder`] (the `hil`
//!   simulated camera; a vehicle camera driver can feed the same channel). Bounded, drop-oldest.

use std::path::{Path, PathBuf};

use crossbeam::channel::{Receiver, Sender, TrySendError};

/// Side of a camera frame, px.
pub const FRAME_SIDE: usize = 256;
/// Bytes of one RGB8 frame.
pub const FRAME_BYTES: usize = FRAME_SIDE * FRAME_SIDE * 3;

/// One 256 x 256 RGB8 frame, row-major, interleaved R, G, B.
#[derive(Clone, PartialEq, Eq)]
pub struct Frame256 {
    /// The pixels.
    pub rgb: Box<[u8; FRAME_BYTES]>,
}

impl std::fmt::Debug for Frame256 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Frame256")
    }
}

impl Default for Frame256 {
    fn default() -> Self {
        Frame256::black()
    }
}

impl Frame256 {
    /// An all-black frame (allocates the box once).
    pub fn black() -> Frame256 {
        let v = vec![0u8; FRAME_BYTES].into_boxed_slice();
        // the length is FRAME_BYTES by construction
        let rgb: Box<[u8; FRAME_BYTES]> = match v.try_into() {
            Ok(b) => b,
            Err(_) => unreachable!("vec of FRAME_BYTES converts"),
        };
        Frame256 { rgb }
    }

    /// Pixel (row, col) as [r, g, b].
    pub fn pixel(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * FRAME_SIDE + col) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Writes the frame into `out` as planar f32 [3, s, s] in [-1, 1], averaging 256/s blocks.
    ///
    /// # Errors
    /// When `s` does not divide 256 or `out` is not 3 s s long (message names both).
    pub fn to_planar(&self, s: usize, out: &mut [f32]) -> Result<(), String> {
        if s == 0 || FRAME_SIDE % s != 0 || out.len() != 3 * s * s {
            return Err(format!(
                "frame size {s} must divide {FRAME_SIDE} and the buffer must hold 3*{s}*{s}, has {}",
                out.len()
            ));
        }
        let k = FRAME_SIDE / s;
        let scale = 2.0 / (255.0 * (k * k) as f32);
        if k == 1 {
            // full size (the ImagineUAV contract): a plain de-interleave, no block sums
            let n = s * s;
            let (r, gb) = out.split_at_mut(n);
            let (g, b) = gb.split_at_mut(n);
            for (((px, r), g), b) in self.rgb.chunks_exact(3).zip(r).zip(g).zip(b) {
                *r = f32::from(px[0]) * scale - 1.0;
                *g = f32::from(px[1]) * scale - 1.0;
                *b = f32::from(px[2]) * scale - 1.0;
            }
            return Ok(());
        }
        // one sequential pass over the interleaved bytes; block sums accumulate in `out`
        out.fill(0.0);
        for row in 0..FRAME_SIDE {
            let r = row / k;
            let line = &self.rgb[row * FRAME_SIDE * 3..(row + 1) * FRAME_SIDE * 3];
            for (col, px) in line.chunks_exact(3).enumerate() {
                let q = col / k;
                for (c, &v) in px.iter().enumerate() {
                    out[(c * s + r) * s + q] += f32::from(v);
                }
            }
        }
        for v in out.iter_mut() {
            *v = *v * scale - 1.0;
        }
        Ok(())
    }
}

/// What came with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Capture time, ns (the source's clock).
    pub stamp_ns: u64,
    /// Running index in the source.
    pub index: u64,
}

/// A frame source failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// A file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS message.
        message: String,
    },
    /// A file is not a usable PPM/PGM.
    #[error("{path}: byte {offset}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: usize,
        /// What is wrong.
        message: String,
    },
}

/// A source of camera frames.
pub trait FrameSource {
    /// Writes the next frame into `out` and returns its metadata; `Ok(None)` when no frame is
    /// available now (channel empty) or the source is exhausted (files).
    ///
    /// # Errors
    /// [`FrameError`] naming the file and byte offset.
    fn next_frame(&mut self, out: &mut Frame256) -> Result<Option<FrameMeta>, FrameError>;
}

/// Binary PPM (P6) / PGM (P5) files in order, one frame each; stamps at a fixed period.
#[derive(Debug, Clone)]
pub struct PnmSequence {
    paths: Vec<PathBuf>,
    next: usize,
    period_ns: u64,
    start_ns: u64,
}

impl PnmSequence {
    /// The given files in order; frame k is stamped `start_ns + k * period_ns`.
    pub fn new(paths: Vec<PathBuf>, start_ns: u64, period_ns: u64) -> PnmSequence {
        PnmSequence {
            paths,
            next: 0,
            period_ns,
            start_ns,
        }
    }

    /// Every `.ppm`/`.pgm` file of `dir`, sorted by name.
    ///
    /// # Errors
    /// [`FrameError::Io`] naming the folder.
    pub fn from_dir(dir: &Path, start_ns: u64, period_ns: u64) -> Result<PnmSequence, FrameError> {
        let io = |e: std::io::Error| FrameError::Io {
            path: dir.to_path_buf(),
            message: e.to_string(),
        };
        let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("ppm" | "pgm")))
            .collect();
        paths.sort();
        Ok(PnmSequence::new(paths, start_ns, period_ns))
    }
}

impl FrameSource for PnmSequence {
    fn next_frame(&mut self, out: &mut Frame256) -> Result<Option<FrameMeta>, FrameError> {
        let Some(path) = self.paths.get(self.next) else {
            return Ok(None);
        };
        let bytes = std::fs::read(path).map_err(|e| FrameError::Io {
            path: path.clone(),
            message: e.to_string(),
        })?;
        decode_pnm(&bytes, out).map_err(|(offset, message)| FrameError::Format {
            path: path.clone(),
            offset,
            message,
        })?;
        let index = self.next as u64;
        self.next += 1;
        Ok(Some(FrameMeta {
            stamp_ns: self.start_ns + index * self.period_ns,
            index,
        }))
    }
}

fn header_token(b: &[u8], pos: &mut usize) -> Result<usize, (usize, String)> {
    // skip whitespace and comments
    loop {
        match b.get(*pos) {
            Some(c) if c.is_ascii_whitespace() => *pos += 1,
            Some(b'#') => {
                while b.get(*pos).is_some_and(|&c| c != b'\n') {
                    *pos += 1;
                }
            }
            _ => break,
        }
    }
    let start = *pos;
    while b.get(*pos).is_some_and(u8::is_ascii_digit) {
        *pos += 1;
    }
    std::str::from_utf8(&b[start..*pos])
        .ok()
        .and_then(|s| s.parse().ok())
        .ok_or((start, "expected a decimal number in the header".into()))
}

/// Decodes a binary PPM (P6) or PGM (P5, grey copied to R, G, B), 256 x 256, maxval 255.
///
/// # Errors
/// `(byte offset, message)` of the first problem.
pub fn decode_pnm(b: &[u8], out: &mut Frame256) -> Result<(), (usize, String)> {
    let channels = match b.get(..2) {
        Some(b"P6") => 3,
        Some(b"P5") => 1,
        _ => return Err((0, "not a binary PPM (P6) or PGM (P5)".into())),
    };
    let mut pos = 2;
    let w = header_token(b, &mut pos)?;
    let h = header_token(b, &mut pos)?;
    let maxval = header_token(b, &mut pos)?;
    if w != FRAME_SIDE || h != FRAME_SIDE {
        return Err((3, format!("{w}x{h}, expected {FRAME_SIDE}x{FRAME_SIDE}")));
    }
    if maxval != 255 {
        return Err((pos, format!("maxval {maxval}, expected 255")));
    }
    if !b.get(pos).is_some_and(u8::is_ascii_whitespace) {
        return Err((pos, "expected one whitespace byte after maxval".into()));
    }
    pos += 1;
    let need = FRAME_SIDE * FRAME_SIDE * channels;
    let data = b.get(pos..pos + need).ok_or((
        b.len(),
        format!("truncated: need {need} pixel bytes from byte {pos}"),
    ))?;
    if channels == 3 {
        out.rgb.copy_from_slice(data);
    } else {
        for (i, &g) in data.iter().enumerate() {
            out.rgb[i * 3..i * 3 + 3].fill(g);
        }
    }
    Ok(())
}

/// Encodes a frame as binary PPM (P6) (for tests and tools).
pub fn encode_ppm(frame: &Frame256) -> Vec<u8> {
    let mut v = format!("P6\n{FRAME_SIDE} {FRAME_SIDE}\n255\n").into_bytes();
    v.extend_from_slice(&frame.rgb[..]);
    v
}

/// The pushing end of a [`ChannelSource`]; cheap to clone, usable from any thread.
#[derive(Debug, Clone)]
pub struct FrameFeeder {
    tx: Sender<(Box<Frame256>, FrameMeta)>,
    rx: Receiver<(Box<Frame256>, FrameMeta)>,
}

impl FrameFeeder {
    /// Pushes a frame without blocking; when the channel is full the oldest frame is dropped.
    /// Returns whether a frame was dropped.
    pub fn push(&self, frame: Box<Frame256>, meta: FrameMeta) -> bool {
        let mut item = (frame, meta);
        let mut dropped = false;
        loop {
            match self.tx.try_send(item) {
                Ok(()) => return dropped,
                Err(TrySendError::Full(back)) => {
                    item = back;
                    dropped |= self.rx.try_recv().is_ok();
                }
                Err(TrySendError::Disconnected(_)) => return true,
            }
        }
    }
}

/// Frames fed by another thread (the simulated camera), newest kept when full.
#[derive(Debug)]
pub struct ChannelSource {
    rx: Receiver<(Box<Frame256>, FrameMeta)>,
}

impl ChannelSource {
    /// A source holding at most `capacity` (>= 1) frames, and its feeder.
    pub fn new(capacity: usize) -> (FrameFeeder, ChannelSource) {
        let (tx, rx) = crossbeam::channel::bounded(capacity.max(1));
        (FrameFeeder { tx, rx: rx.clone() }, ChannelSource { rx })
    }
}

impl FrameSource for ChannelSource {
    fn next_frame(&mut self, out: &mut Frame256) -> Result<Option<FrameMeta>, FrameError> {
        match self.rx.try_recv() {
            Ok((f, meta)) => {
                out.rgb.copy_from_slice(&f.rgb[..]);
                Ok(Some(meta))
            }
            Err(_) => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern() -> Frame256 {
        let mut f = Frame256::black();
        for (i, b) in f.rgb.iter_mut().enumerate() {
            *b = (i * 7 % 251) as u8;
        }
        f
    }

    #[test]
    fn ppm_round_trip_and_pgm_grey() {
        let f = pattern();
        let mut g = Frame256::black();
        decode_pnm(&encode_ppm(&f), &mut g).unwrap();
        assert_eq!(f, g);
        let mut pgm = b"P5\n# comment\n256 256\n255\n".to_vec();
        pgm.extend((0..FRAME_SIDE * FRAME_SIDE).map(|i| (i % 256) as u8));
        decode_pnm(&pgm, &mut g).unwrap();
        assert_eq!(g.pixel(0, 5), [5, 5, 5]);
    }

    #[test]
    fn bad_files_name_the_byte() {
        let mut g = Frame256::black();
        assert_eq!(decode_pnm(b"P3 1 1 255\n", &mut g).unwrap_err().0, 0);
        let e = decode_pnm(b"P6\n320 240\n255\n", &mut g).unwrap_err();
        assert!(e.1.contains("320x240"), "{e:?}");
        let e = decode_pnm(b"P6\n256 256\n255\nabc", &mut g).unwrap_err();
        assert!(e.1.contains("truncated"), "{e:?}");
        let e = decode_pnm(b"P6\n256 x\n", &mut g).unwrap_err();
        assert_eq!(e.0, 7);
    }

    #[test]
    fn planar_box_average() {
        let mut f = Frame256::black();
        f.rgb.iter_mut().for_each(|b| *b = 255);
        let mut out = vec![0.0; 3 * 16 * 16];
        f.to_planar(16, &mut out).unwrap();
        assert!(out.iter().all(|v| (v - 1.0).abs() < 1e-6));
        assert!(f.to_planar(15, &mut out).is_err());
    }

    #[test]
    fn full_size_planar_is_the_exact_per_pixel_value_and_averages_to_the_box_path() {
        let mut f = Frame256::black();
        for (i, b) in f.rgb.iter_mut().enumerate() {
            *b = (i * 7 % 251) as u8;
        }
        let mut full = vec![0.0f32; 3 * 256 * 256];
        f.to_planar(256, &mut full).unwrap();
        for (row, col) in [(0, 0), (17, 200), (255, 255)] {
            for c in 0..3 {
                let v = f.pixel(row, col)[c];
                let want = f32::from(v) * 2.0 / 255.0 - 1.0;
                assert!((full[(c * 256 + row) * 256 + col] - want).abs() < 1e-6);
            }
        }
        // averaging the full-size planes over 16 x 16 blocks gives the general path's result
        let mut small = vec![0.0f32; 3 * 16 * 16];
        f.to_planar(16, &mut small).unwrap();
        for c in 0..3 {
            for (r, q) in [(0, 0), (5, 9), (15, 15)] {
                let mut m = 0.0f64;
                for y in 0..16 {
                    for x in 0..16 {
                        m += f64::from(full[(c * 256 + r * 16 + y) * 256 + q * 16 + x]);
                    }
                }
                let got = f64::from(small[(c * 16 + r) * 16 + q]);
                assert!((m / 256.0 - got).abs() < 1e-5, "c{c} ({r},{q})");
            }
        }
    }

    #[test]
    fn channel_source_drops_oldest() {
        let (feed, mut src) = ChannelSource::new(2);
        for k in 0..3u64 {
            let mut f = Box::new(Frame256::black());
            f.rgb[0] = k as u8;
            let dropped = feed.push(
                f,
                FrameMeta {
                    stamp_ns: k,
                    index: k,
                },
            );
            assert_eq!(dropped, k == 2);
        }
        let mut out = Frame256::black();
        assert_eq!(src.next_frame(&mut out).unwrap().map(|m| m.index), Some(1));
        assert_eq!(out.rgb[0], 1);
        assert_eq!(src.next_frame(&mut out).unwrap().map(|m| m.index), Some(2));
        assert_eq!(src.next_frame(&mut out).unwrap(), None);
    }
}
