//! A static bounding-volume hierarchy over axis-aligned boxes, for [`super::shapes::ShapeWorld`].
//!
//! ## Overview
//! [`Bvh::build`] sorts the boxes into a balanced binary tree (median split of the box centres
//! along the longest axis, at most [`LEAF_SIZE`] boxes a leaf) once, when the world is built.
//! [`Bvh::traverse`] walks it depth-first, nearer child first, with a caller-given lower bound of
//! a box (the ray's entry distance, the point's signed distance to the box, ...) and a threshold
//! the visitor lowers as it finds hits: a subtree whose box bound exceeds the threshold is
//! skipped. A query allocates nothing (a fixed stack of [`STACK`] entries; the tree's depth is at
//! most `ceil(log2(n / LEAF_SIZE)) + 1`, checked at build time).
//!
//! ## Why
//! The simulated LiDAR casts 2,880 rays ten times a second and the ground truth asks a distance
//! each tick; a linear scan made a 10,000-obstacle world fly 150x slower than an empty one.
//!
//! ## Exactness
//! The tree only decides which primitives are asked: the boxes are padded by [`pad_m`] (1 mm plus
//! a relative term) so that a primitive whose exact query (parry3d's, to within its tolerance)
//! could change the answer is never skipped. Callers make their answer independent of the visiting
//! order (a minimum, ties broken by primitive index), so it is bit-identical to a linear scan.

use crate::Vec3;

/// Most boxes in one leaf.
pub(crate) const LEAF_SIZE: usize = 4;

/// Capacity of the traversal stack (entries); a balanced tree needs its depth + 1.
const STACK: usize = 96;

/// Padding (m) added on every side of a box with coordinates up to `max_abs_m` in magnitude:
/// 1 mm, plus 1e-9 of the coordinate for large worlds (parry3d's GJK tolerances are ~1e-7 of the
/// shape-local distances, 2-3 orders of magnitude below).
pub(crate) fn pad_m(max_abs_m: f64) -> f64 {
    1e-3 + 1e-9 * max_abs_m
}

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: first item; inner node: index of the left child (the right one follows it).
    start: u32,
    /// Leaf: number of items (>= 1); inner node: 0.
    count: u32,
}

#[derive(Debug, Clone, Copy)]
struct Item {
    lo: [f64; 3],
    hi: [f64; 3],
    index: u32,
}

/// A static BVH over the padded AABBs of a list of primitives (see the module doc).
#[derive(Debug, Clone, Default)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    items: Vec<Item>,
}

fn union(items: &[Item]) -> ([f64; 3], [f64; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for it in items {
        for a in 0..3 {
            lo[a] = lo[a].min(it.lo[a]);
            hi[a] = hi[a].max(it.hi[a]);
        }
    }
    (lo, hi)
}

impl Bvh {
    /// Builds the tree over `boxes` (min, max corners, finite); item `i` is `boxes[i]`, padded.
    ///
    /// # Panics
    /// For more than `u32::MAX` boxes (a world that size does not fit in memory anyway).
    pub(crate) fn build(boxes: &[(Vec3, Vec3)]) -> Bvh {
        assert!(boxes.len() < u32::MAX as usize, "too many primitives");
        let mut items: Vec<Item> = boxes
            .iter()
            .enumerate()
            .map(|(i, (lo, hi))| {
                let m = lo.amax().max(hi.amax());
                let p = pad_m(m);
                Item {
                    lo: [lo.x - p, lo.y - p, lo.z - p],
                    hi: [hi.x + p, hi.y + p, hi.z + p],
                    index: i as u32,
                }
            })
            .collect();
        let mut nodes = Vec::with_capacity(2 * items.len());
        if !items.is_empty() {
            nodes.push(Node {
                lo: [0.0; 3],
                hi: [0.0; 3],
                start: 0,
                count: 0,
            });
            let depth = build_node(&mut nodes, &mut items, 0, 0);
            assert!(depth < STACK, "BVH depth {depth} over the stack");
        }
        Bvh { nodes, items }
    }

    /// Visits the items whose box bound does not exceed the threshold, nearer subtrees first.
    ///
    /// `bound(lo, hi)` is a lower bound of what the query can find inside the box (`+inf` for
    /// nothing); `visit(index)` asks primitive `index` and returns the new threshold (it only
    /// ever lowers it). The walk starts with `threshold`. Allocates nothing.
    pub(crate) fn traverse<B, V>(&self, mut threshold: f64, bound: B, mut visit: V)
    where
        B: Fn(&[f64; 3], &[f64; 3]) -> f64,
        V: FnMut(usize) -> f64,
    {
        let Some(root) = self.nodes.first() else {
            return;
        };
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut top = 0usize;
        let b = bound(&root.lo, &root.hi);
        if b > threshold {
            return;
        }
        stack[0] = (0, b);
        top += 1;
        while top > 0 {
            top -= 1;
            let (n, b) = stack[top];
            if b > threshold {
                continue;
            }
            let node = &self.nodes[n as usize];
            if node.count > 0 {
                let s = node.start as usize;
                for it in &self.items[s..s + node.count as usize] {
                    if bound(&it.lo, &it.hi) > threshold {
                        continue;
                    }
                    threshold = visit(it.index as usize);
                }
                continue;
            }
            let l = node.start;
            let (ln, rn) = (&self.nodes[l as usize], &self.nodes[l as usize + 1]);
            let bl = bound(&ln.lo, &ln.hi);
            let br = bound(&rn.lo, &rn.hi);
            // push the farther first so that the nearer is walked first; ties: left first
            let (near, far) = if br < bl {
                ((l + 1, br), (l, bl))
            } else {
                ((l, bl), (l + 1, br))
            };
            // the depth check at build time keeps `top + 2 <= STACK`
            if far.1 <= threshold {
                stack[top] = far;
                top += 1;
            }
            if near.1 <= threshold {
                stack[top] = near;
                top += 1;
            }
        }
    }

    /// Levels of the tree (0 when empty, 1 for a single leaf).
    #[cfg(test)]
    pub(crate) fn depth(&self) -> usize {
        fn levels(nodes: &[Node], n: usize) -> usize {
            let node = &nodes[n];
            if node.count > 0 {
                1
            } else {
                let l = node.start as usize;
                1 + levels(nodes, l).max(levels(nodes, l + 1))
            }
        }
        if self.nodes.is_empty() {
            0
        } else {
            levels(&self.nodes, 0)
        }
    }
}

/// Fills `nodes[at]` from `items` (which start at `offset` in the whole list); returns the depth
/// of the subtree (1 for a leaf).
fn build_node(nodes: &mut Vec<Node>, items: &mut [Item], offset: usize, at: usize) -> usize {
    let (lo, hi) = union(items);
    nodes[at].lo = lo;
    nodes[at].hi = hi;
    if items.len() <= LEAF_SIZE {
        nodes[at].start = offset as u32;
        nodes[at].count = items.len() as u32;
        return 1;
    }
    // split axis: the longest extent of the box centres (lowest axis on a tie)
    let mut c_lo = [f64::INFINITY; 3];
    let mut c_hi = [f64::NEG_INFINITY; 3];
    for it in items.iter() {
        for a in 0..3 {
            let c = 0.5 * (it.lo[a] + it.hi[a]);
            c_lo[a] = c_lo[a].min(c);
            c_hi[a] = c_hi[a].max(c);
        }
    }
    let mut axis = 0;
    for a in 1..3 {
        if c_hi[a] - c_lo[a] > c_hi[axis] - c_lo[axis] {
            axis = a;
        }
    }
    let mid = items.len() / 2;
    // a total order (centre, then index): the split is the same on every run and machine
    items.select_nth_unstable_by(mid, |x, y| {
        let cx = x.lo[axis] + x.hi[axis];
        let cy = y.lo[axis] + y.hi[axis];
        cx.total_cmp(&cy).then(x.index.cmp(&y.index))
    });
    let left = nodes.len();
    let blank = nodes[at];
    nodes.push(blank);
    nodes.push(blank);
    nodes[at].start = left as u32;
    nodes[at].count = 0;
    let (a, b) = items.split_at_mut(mid);
    let dl = build_node(nodes, a, offset, left);
    let dr = build_node(nodes, b, offset + mid, left + 1);
    1 + dl.max(dr)
}

/// Entry distance (m) of the ray `o + t d` (t >= 0) into the box, `+inf` when it misses.
/// `inv_d` is `1 / d` per axis (infinite for a zero component).
#[inline]
pub(crate) fn ray_box_entry(o: &Vec3, d: &Vec3, inv_d: &Vec3, lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let mut t0 = 0.0f64;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return f64::INFINITY;
            }
            continue;
        }
        let ta = (lo[a] - o[a]) * inv_d[a];
        let tb = (hi[a] - o[a]) * inv_d[a];
        let (near, far) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        t0 = t0.max(near);
        t1 = t1.min(far);
        if t0 > t1 {
            return f64::INFINITY;
        }
    }
    t0
}

/// Signed distance (m) from `p` to the box: positive outside, minus the depth inside. It is a
/// lower bound of the signed distance to any convex body inside the box.
#[inline]
pub(crate) fn point_box_signed(p: &Vec3, lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let mut s = 0.0;
    let mut depth = f64::INFINITY;
    let mut inside = true;
    for a in 0..3 {
        let e = (lo[a] - p[a]).max(p[a] - hi[a]);
        if e > 0.0 {
            inside = false;
            s += e * e;
        } else {
            depth = depth.min(-e);
        }
    }
    if inside {
        -depth
    } else {
        s.sqrt()
    }
}

/// Distance (m) between two boxes (0 when they overlap).
#[inline]
pub(crate) fn box_box_distance(alo: &Vec3, ahi: &Vec3, lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let mut s = 0.0;
    for a in 0..3 {
        let e = (lo[a] - ahi[a]).max(alo[a] - hi[a]).max(0.0);
        s += e * e;
    }
    s.sqrt()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::Vec3;

    /// SplitMix64 in [0, 1) (the shape tests' generator too).
    pub(crate) fn rng(state: &mut u64) -> f64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn boxes(n: usize, seed: u64) -> Vec<(Vec3, Vec3)> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                let c = Vec3::new(
                    rng(&mut s) * 100.0 - 50.0,
                    rng(&mut s) * 100.0 - 50.0,
                    rng(&mut s) * 10.0,
                );
                let h = Vec3::new(rng(&mut s), rng(&mut s), rng(&mut s)) * 2.0 + Vec3::repeat(0.05);
                (c - h, c + h)
            })
            .collect()
    }

    #[test]
    fn every_box_is_reached_by_an_unbounded_walk_once() {
        for n in [0usize, 1, 3, 4, 5, 17, 1000] {
            let b = Bvh::build(&boxes(n, n as u64));
            let mut seen = vec![0u32; n];
            b.traverse(
                f64::INFINITY,
                |_, _| 0.0,
                |i| {
                    seen[i] += 1;
                    f64::INFINITY
                },
            );
            assert!(seen.iter().all(|&k| k == 1), "n = {n}");
            // balanced: the median split halves the boxes at each level
            let levels = if n == 0 {
                0
            } else {
                1 + (n.div_ceil(LEAF_SIZE)).next_power_of_two().trailing_zeros() as usize
            };
            assert!(
                b.depth() <= levels,
                "n = {n}: depth {} > {levels}",
                b.depth()
            );
        }
    }

    #[test]
    fn pruned_walks_visit_every_box_within_the_bound() {
        let bx = boxes(500, 7);
        let b = Bvh::build(&bx);
        let mut s = 99u64;
        for _ in 0..200 {
            let p = Vec3::new(
                rng(&mut s) * 120.0 - 60.0,
                rng(&mut s) * 120.0 - 60.0,
                rng(&mut s) * 12.0 - 1.0,
            );
            let r = rng(&mut s) * 10.0;
            let mut visited = vec![false; bx.len()];
            b.traverse(
                r,
                |lo, hi| point_box_signed(&p, lo, hi),
                |i| {
                    visited[i] = true;
                    r
                },
            );
            for (i, (lo, hi)) in bx.iter().enumerate() {
                let d = point_box_signed(&p, &[lo.x, lo.y, lo.z], &[hi.x, hi.y, hi.z]);
                if d <= r {
                    assert!(visited[i], "box {i} at {d} m within {r} m was skipped");
                }
            }
        }
    }

    #[test]
    fn slab_entry_matches_cases() {
        let lo = [1.0, -1.0, -1.0];
        let hi = [2.0, 1.0, 1.0];
        let o = Vec3::zeros();
        let d = Vec3::x();
        let inv = Vec3::new(1.0, f64::INFINITY, f64::INFINITY);
        assert_eq!(ray_box_entry(&o, &d, &inv, &lo, &hi), 1.0);
        let back = -Vec3::x();
        let invb = Vec3::new(-1.0, f64::INFINITY, f64::INFINITY);
        assert_eq!(ray_box_entry(&o, &back, &invb, &lo, &hi), f64::INFINITY);
        let inside = Vec3::new(1.5, 0.0, 0.0);
        assert_eq!(ray_box_entry(&inside, &back, &invb, &lo, &hi), 0.0);
        let above = Vec3::new(0.0, 0.0, 1.5);
        assert_eq!(ray_box_entry(&above, &d, &inv, &lo, &hi), f64::INFINITY);
        assert_eq!(point_box_signed(&inside, &lo, &hi), -0.5);
        assert_eq!(point_box_signed(&o, &lo, &hi), 1.0);
    }
}
