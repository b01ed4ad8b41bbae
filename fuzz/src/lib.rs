//! Helpers shared by the fuzz targets: decoding numbers from the fuzzer's bytes.
//!
//! Floats are decoded bit for bit (`f64::from_le_bytes`), so NaN, ±Inf, subnormals and -0.0
//! all occur; [`Input::f64_mixed`] additionally biases towards "interesting" values so that
//! the validators' finite paths get exercised as often as the non-finite ones.

/// A cursor over the fuzz input; reads past the end yield zeros.
pub struct Input<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Input<'a> {
    /// A cursor at the start of `data`.
    pub fn new(data: &'a [u8]) -> Self {
        Input { data, pos: 0 }
    }

    /// Bytes not yet consumed.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// The next byte (0 past the end).
    pub fn u8(&mut self) -> u8 {
        let b = self.data.get(self.pos).copied().unwrap_or(0);
        self.pos = (self.pos + 1).min(self.data.len());
        b
    }

    /// The next `N` bytes, zero-padded past the end.
    pub fn bytes<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        for b in out.iter_mut() {
            *b = self.u8();
        }
        out
    }

    /// The next little-endian u64.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }

    /// The next f64, raw bits.
    pub fn f64_raw(&mut self) -> f64 {
        f64::from_le_bytes(self.bytes())
    }

    /// The next f32, raw bits.
    pub fn f32_raw(&mut self) -> f32 {
        f32::from_le_bytes(self.bytes())
    }

    /// A tag byte selects a special value (NaN, ±Inf, 0, -0, ±MAX, tiny, a small integer) or a
    /// raw f64 that follows.
    pub fn f64_mixed(&mut self) -> f64 {
        match self.u8() {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            3 => 0.0,
            4 => -0.0,
            5 => f64::MAX,
            6 => f64::MIN,
            7 => f64::MIN_POSITIVE,
            8..=63 => f64::from(self.u8() as i8) * 0.25,
            _ => self.f64_raw(),
        }
    }

    /// Like [`Input::f64_mixed`] for f32.
    pub fn f32_mixed(&mut self) -> f32 {
        match self.u8() {
            0 => f32::NAN,
            1 => f32::INFINITY,
            2 => f32::NEG_INFINITY,
            3 => 0.0,
            4 => -0.0,
            5 => f32::MAX,
            6 => f32::MIN,
            7 => f32::MIN_POSITIVE,
            8..=63 => f32::from(self.u8() as i8) * 0.05,
            _ => self.f32_raw(),
        }
    }
}
