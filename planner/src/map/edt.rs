//! Exact 1-D squared Euclidean distance transforms (the building blocks of the 3-D ESDF).
//!
//! The 3-D transform is separable: a binary pass along x gives each cell the squared distance
//! to the nearest site on its x-line; then a lower-envelope pass (Felzenszwalb & Huttenlocher,
//! "Distance Transforms of Sampled Functions", 2012) along y and another along z turn it into
//! the exact squared 3-D distance. Everything is integer arithmetic (squared distances in
//! cells^2, parabola intersections compared by cross-multiplication), so the result is exactly
//! the brute-force minimum over sites, with no rounding and no division.

/// "No site on this line" (and, after all passes, "no site in the window").
pub(crate) const INF: u32 = u32::MAX;

/// Binary pass along a contiguous line: for each cell, the squared distance (cells^2) to the
/// nearest occupied cell (`out`) and to the nearest free cell (`inn`), [`INF`] when the line has
/// none. `occ` holds 0 (free) or 1 (occupied). Branch-free counters, then a squaring sweep.
pub(crate) fn binary_line(occ: &[u8], out: &mut [u32], inn: &mut [u32]) {
    debug_assert!(out.len() == occ.len() && inn.len() == occ.len());
    // "No site yet": far beyond any line length (lines are at most 2^14 cells), so that
    // FAR + n never overflows and anything >= FAR means "none on this line".
    const FAR: u32 = 1 << 20;
    // Rows without an occupied cell (most of a local map) and solid rows: a fill.
    let mut any_occ = 0u8;
    let mut all_occ = 1u8;
    for &o in occ {
        any_occ |= o;
        all_occ &= o;
    }
    if any_occ == 0 {
        out.fill(INF);
        inn.fill(0);
        return;
    }
    if all_occ != 0 {
        out.fill(0);
        inn.fill(INF);
        return;
    }
    let (mut d_occ, mut d_free) = (FAR, FAR);
    for ((&o, so), si) in occ.iter().zip(out.iter_mut()).zip(inn.iter_mut()) {
        let is_occ = o != 0;
        d_occ = if is_occ { 0 } else { d_occ + 1 };
        d_free = if is_occ { d_free + 1 } else { 0 };
        *so = d_occ;
        *si = d_free;
    }
    let (mut d_occ, mut d_free) = (FAR, FAR);
    for ((&o, so), si) in occ.iter().zip(out.iter_mut()).zip(inn.iter_mut()).rev() {
        let is_occ = o != 0;
        d_occ = if is_occ { 0 } else { d_occ + 1 };
        d_free = if is_occ { d_free + 1 } else { 0 };
        *so = square_or_inf((*so).min(d_occ), FAR);
        *si = square_or_inf((*si).min(d_free), FAR);
    }
}

#[inline]
fn square_or_inf(d: u32, far: u32) -> u32 {
    if d >= far {
        INF
    } else {
        d * d
    }
}

/// Lower-envelope pass: `out[q] = min_p (q - p)^2 + f[p]` over the sites `p` with
/// `f[p] != INF`; all [`INF`] when there is none. `v` and `fv` are scratch of at least
/// `f.len()` entries. Exact (integer) arithmetic. Returns `false` when the output equals the
/// input (no site, or all values equal) and `out` was left untouched, so the caller can skip
/// writing it back.
pub(crate) fn envelope_line(f: &[u32], out: &mut [u32], v: &mut [i64], fv: &mut [i64]) -> bool {
    // Quick exits: a line without sites, and a line where every cell holds the same finite
    // value c (then min_p (q - p)^2 + c = c at p = q). The second covers free space seen by the
    // inside transform (all 0), solid seen by the outside one, and vertical structure (walls,
    // poles, a 2.5-D world) seen by the pass along z.
    let Some(&first) = f.first() else {
        return false;
    };
    let mut any_site = false;
    let mut all_equal = true;
    for &x in f {
        any_site |= x != INF;
        all_equal &= x == first;
    }
    if !any_site || all_equal {
        return false;
    }
    // Build the lower envelope of the parabolas y = (x - q)^2 + f[q]. `fv` holds
    // F(q) = f[q] + q^2; parabola b is hidden by a (left) and q (right) when the intersection
    // s(b, q) <= s(a, b), where s(a, b) = (F(b) - F(a)) / (2 (b - a)).
    // The top of the stack, (b, F(b)), and the one below it, (a, F(a)), live in registers
    // (`k` counts the entries, the top included; entries below the top are in `v`/`fv`).
    let mut k = 0usize;
    let (mut a, mut fa, mut b, mut fb) = (0i64, 0i64, 0i64, 0i64);
    for (q, &fq) in f.iter().enumerate() {
        if fq == INF {
            continue;
        }
        let qi = q as i64;
        let big_fq = i64::from(fq) + qi * qi;
        while k >= 2 && (big_fq - fb) * (b - a) <= (fb - fa) * (qi - b) {
            // Pop b: a becomes the top, the entry below a the new a.
            k -= 1;
            b = a;
            fb = fa;
            if k >= 2 {
                a = v[k - 2];
                fa = fv[k - 2];
            }
        }
        if k >= 1 {
            a = b;
            fa = fb;
        }
        b = qi;
        fb = big_fq;
        v[k] = qi;
        fv[k] = big_fq;
        k += 1;
    }
    // Walk the envelope: parabola j + 1 takes over from j at the first q where it is no
    // higher, i.e. (q - v1)^2 + f1 <= (q - v0)^2 + f0, i.e. F1 - F0 <= 2 q (v1 - v0). The
    // intersections of a lower envelope increase, so one forward sweep suffices; integer
    // arithmetic only (no division), hence exact.
    // The current parabola (vj, F(vj)) and the next one live in registers; past the last one
    // the next is a sentinel that never takes over (F far above anything 2 q (v1 - v0) reaches
    // for lines of at most 2^14 cells).
    const NEVER: i64 = i64::MAX / 4;
    let (v, fv) = (&v[..k], &fv[..k]);
    let (mut vj, mut fj) = (v[0], fv[0]);
    let (mut vn, mut fn_) = if k > 1 {
        (v[1], fv[1])
    } else {
        (vj + 1, NEVER)
    };
    let mut j = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        let qi = q as i64;
        while fn_ - fj <= 2 * qi * (vn - vj) {
            j += 1;
            (vj, fj) = (vn, fn_);
            (vn, fn_) = if j + 1 < k {
                (v[j + 1], fv[j + 1])
            } else {
                (vj + 1, NEVER)
            };
        }
        let d = qi - vj;
        *o = (d * d + fj - vj * vj) as u32;
    }
    true
}

/// "No site" in the 16-bit lockstep pass ([`envelope_lanes`]).
pub(crate) const LANE_INF: i16 = i16::MAX;

/// Lockstep lower-envelope pass over `w` adjacent lines in 16-bit arithmetic, for windows small
/// enough that every finite squared distance is below [`LANE_INF`]. `inp` holds `n` rows of
/// `w` values (row `i` = position `i` along the pass axis, one lane per line, [`LANE_INF`] for
/// no site); `acc` receives `acc[q][x] = min_p (q - p)^2 + inp[p][x]` (saturating at
/// [`LANE_INF`]).
///
/// Exact brute force with an exact early exit: offsets `d = 1, 2, ...` are tried for a whole
/// row at once (saturating add and min, which vectorise), and a row stops once `d^2` reaches
/// its largest value, since no farther site can lower any lane then. Near obstacles (dense
/// clouds) this takes a few offsets per cell and no branch per cell; the caller keeps the
/// envelope pass for lines that need none (constant lines).
pub(crate) fn envelope_lanes(
    inp: &[i16],
    acc: &mut [i16],
    w: usize,
    n: usize,
    s: &mut LaneFallback<'_>,
) {
    debug_assert!(w <= MAX_LANE_BLOCKS * LANE_BLOCK);
    let (inp, acc) = (&inp[..w * n], &mut acc[..w * n]);
    acc.copy_from_slice(inp);
    // Blocks whose early exit comes too late (sparse sites: far from every site) are done by
    // the envelope pass instead, once for their whole lines.
    let mut slow = [false; MAX_LANE_BLOCKS];
    for (q, row) in acc.chunks_exact_mut(w).enumerate() {
        // Blocks of LANE_BLOCK lanes stop on their own: the largest value of a few adjacent
        // lines is usually far below that of the whole row.
        for ((bi, block), slow) in row.chunks_mut(LANE_BLOCK).enumerate().zip(&mut slow) {
            if !*slow {
                *slow = !lanes_block(inp, block, w, n, q, bi * LANE_BLOCK);
            }
        }
    }
    for (bi, _) in slow.iter().enumerate().filter(|(_, &b)| b) {
        for x in bi * LANE_BLOCK..((bi + 1) * LANE_BLOCK).min(w) {
            let f = &mut s.f[..n];
            for (i, v) in f.iter_mut().enumerate() {
                let l = inp[i * w + x];
                *v = if l == LANE_INF { INF } else { l as u32 };
            }
            let out = &mut s.out[..n];
            if !envelope_line(f, out, s.v, s.fv) {
                out.copy_from_slice(f);
            }
            for (i, &v) in out.iter().enumerate() {
                acc[i * w + x] = v.min(LANE_INF as u32) as i16;
            }
        }
    }
}

/// Line scratch for the blocks [`envelope_lanes`] hands to [`envelope_line`].
pub(crate) struct LaneFallback<'a> {
    /// Input line.
    pub f: &'a mut [u32],
    /// Output line.
    pub out: &'a mut [u32],
    /// Envelope stack, positions.
    pub v: &'a mut [i64],
    /// Envelope stack, F values.
    pub fv: &'a mut [i64],
}

/// Most blocks in a row of [`envelope_lanes`]: lines of up to 182 cells fit 16 bits at all.
const MAX_LANE_BLOCKS: usize = 12;

/// Largest offset a block of [`envelope_lanes`] tries before it falls back to the envelope
/// pass (about where the brute force starts to cost more per cell).
const LANE_MAX_OFFSET: usize = 16;

/// Lanes handled together by one early exit of [`envelope_lanes`] (two SSE2 registers of i16).
const LANE_BLOCK: usize = 16;

/// [`envelope_lanes`] for row `q`, lanes `x0 .. x0 + block.len()`; `false` (block unfinished)
/// when it would need offsets beyond [`LANE_MAX_OFFSET`].
#[inline]
fn lanes_block(inp: &[i16], block: &mut [i16], w: usize, n: usize, q: usize, x0: usize) -> bool {
    let bw = block.len();
    let mut m = block.iter().copied().max().unwrap_or(0);
    let mut d = 1usize;
    // d <= n - 1 and (n - 1)^2 < LANE_INF (caller), so d^2 fits an i16.
    while d < n && ((d * d) as i32) < i32::from(m) {
        if d > LANE_MAX_OFFSET {
            return false;
        }
        let dd = (d * d) as i16;
        let mut mx = 0i16;
        match (q.checked_sub(d), q + d < n) {
            (Some(lo), true) => {
                let lo = &inp[lo * w + x0..][..bw];
                let hi = &inp[(q + d) * w + x0..][..bw];
                for ((a, &l), &h) in block.iter_mut().zip(lo).zip(hi) {
                    *a = (*a).min(l.min(h).saturating_add(dd));
                    mx = mx.max(*a);
                }
            }
            (Some(lo), false) => {
                for (a, &l) in block.iter_mut().zip(&inp[lo * w + x0..][..bw]) {
                    *a = (*a).min(l.saturating_add(dd));
                    mx = mx.max(*a);
                }
            }
            (None, true) => {
                for (a, &h) in block.iter_mut().zip(&inp[(q + d) * w + x0..][..bw]) {
                    *a = (*a).min(h.saturating_add(dd));
                    mx = mx.max(*a);
                }
            }
            (None, false) => break,
        }
        m = mx;
        d += 1;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(f: &[u32]) -> Vec<u32> {
        (0..f.len())
            .map(|q| {
                f.iter()
                    .enumerate()
                    .filter(|(_, &x)| x != INF)
                    .map(|(p, &x)| {
                        let d = q as i64 - p as i64;
                        (d * d) as u32 + x
                    })
                    .min()
                    .unwrap_or(INF)
            })
            .collect()
    }

    #[test]
    fn envelope_matches_brute_force() {
        // A small deterministic LCG so the unit test needs no dev-dependency.
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 33) as u32
        };
        for trial in 0..2000 {
            let n = 1 + (trial % 40);
            let f: Vec<u32> = (0..n)
                .map(|_| if next() % 3 == 0 { INF } else { next() % 200 })
                .collect();
            let mut out = vec![0; n];
            let (mut v, mut fv) = (vec![0; n], vec![0; n]);
            if !envelope_line(&f, &mut out, &mut v, &mut fv) {
                out.copy_from_slice(&f);
            }
            assert_eq!(out, brute(&f), "f = {f:?}");
        }
    }

    #[test]
    fn lanes_match_brute_force() {
        let mut s: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 33) as u32
        };
        for trial in 0..300 {
            let (n, w) = (1 + trial % 45, 1 + trial % 13);
            let inf_pct = [0, 10, 50, 90, 100][trial % 5];
            let cols: Vec<Vec<u32>> = (0..w)
                .map(|_| {
                    (0..n)
                        .map(|_| {
                            if next() % 100 < inf_pct {
                                INF
                            } else {
                                next() % 3000
                            }
                        })
                        .collect()
                })
                .collect();
            let mut inp = vec![0i16; n * w];
            for (x, c) in cols.iter().enumerate() {
                for (i, &v) in c.iter().enumerate() {
                    inp[i * w + x] = if v == INF { LANE_INF } else { v as i16 };
                }
            }
            let mut acc = vec![0i16; n * w];
            let (mut f, mut out, mut v, mut fv) = (vec![0; n], vec![0; n], vec![0; n], vec![0; n]);
            let mut fb = LaneFallback {
                f: &mut f,
                out: &mut out,
                v: &mut v,
                fv: &mut fv,
            };
            envelope_lanes(&inp, &mut acc, w, n, &mut fb);
            for (x, c) in cols.iter().enumerate() {
                let want: Vec<u32> = brute(c)
                    .into_iter()
                    .map(|v| v.min(LANE_INF as u32))
                    .collect();
                let got: Vec<u32> = (0..n).map(|i| acc[i * w + x] as u32).collect();
                assert_eq!(got, want, "column {c:?}");
            }
        }
    }

    #[test]
    fn binary_line_both_sides() {
        let occ = [0u8, 0, 1, 0, 0, 0, 1, 1, 1, 0];
        let mut out = [0; 10];
        let mut inn = [0; 10];
        binary_line(&occ, &mut out, &mut inn);
        assert_eq!(out, [4, 1, 0, 1, 4, 1, 0, 0, 0, 1]);
        assert_eq!(inn, [0, 0, 1, 0, 0, 0, 1, 4, 1, 0]);
        let mut out = [0; 3];
        let mut inn = [0; 3];
        binary_line(&[0, 0, 0], &mut out, &mut inn);
        assert_eq!(out, [INF; 3]);
        assert_eq!(inn, [0; 3]);
    }
}
