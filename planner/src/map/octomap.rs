//! A reader for OctoMap binary occupancy files (`.bt`, `id OcTree`), written from the format
//! description (not from OctoMap code).
//!
//! ## Format
//! A text header, line by line: `# Octomap OcTree binary file` first, then `#` comments and
//! `id <type>`, `size <nodes>`, `res <metres>` in any order, ended by a line `data`. The binary
//! tree follows: each inner node is 2 bytes holding 2 bits per child `i` (0..8), bits `2i` and
//! `2i + 1` of the 16-bit little-endian word: (0, 1) occupied leaf, (1, 0) free leaf,
//! (1, 1) inner child (its own 2 bytes follow, depth first), (0, 0) unknown. The tree is 16
//! levels deep; child `i` takes the upper half of its parent's key range along x when bit 0 of
//! `i` is set, along y for bit 1, along z for bit 2. A voxel at depth 16 with key `k` has its
//! centre at `(k - 32768 + 0.5) * res`; a leaf at a shallower depth covers a cube of
//! `2^(16 - depth)` voxels.
//!
//! ## Errors
//! Every error names the byte offset where the input stopped making sense; truncated or
//! garbage input returns an error and never panics. Bytes after the tree are an error, and so
//! is a node count that differs from the header's `size`.

use super::grid::LocalMap;
use crate::Vec3;

/// Depth of an OctoMap tree.
pub const TREE_DEPTH: u32 = 16;
/// Key of the voxel whose lower corner is at the origin.
pub const KEY_OFFSET: i64 = 32768;

const MAGIC: &str = "# Octomap OcTree binary file";

/// One occupied leaf: a cube of `size_m` centred at `center_enu_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OctoLeaf {
    /// Centre of the cube (m).
    pub center_enu_m: Vec3,
    /// Edge length of the cube (m): `res * 2^(16 - depth)`.
    pub size_m: f64,
    /// Depth of the leaf in the tree (16 = a single voxel).
    pub depth: u8,
}

/// A decoded OctoMap: its resolution, node counts and occupied leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct OctoMap {
    /// Voxel edge length at depth 16 (m).
    pub resolution_m: f64,
    /// Node count from the header (`size`).
    pub header_size: usize,
    /// Inner nodes read (the root included).
    pub inner_nodes: usize,
    /// Free leaves read.
    pub free_leaves: usize,
    /// Occupied leaves, in file order.
    pub occupied: Vec<OctoLeaf>,
}

impl OctoMap {
    /// Total nodes read: inner + occupied + free.
    pub fn node_count(&self) -> usize {
        self.inner_nodes + self.free_leaves + self.occupied.len()
    }

    /// Bounds (min corner, max corner) of the occupied leaves' cubes (m); `None` when no leaf
    /// is occupied.
    pub fn occupied_bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.occupied.iter();
        let first = it.next()?;
        let h = Vec3::repeat(first.size_m * 0.5);
        let (mut lo, mut hi) = (first.center_enu_m - h, first.center_enu_m + h);
        for l in it {
            let h = Vec3::repeat(l.size_m * 0.5);
            lo = lo.inf(&(l.center_enu_m - h));
            hi = hi.sup(&(l.center_enu_m + h));
        }
        Some((lo, hi))
    }

    /// Volume of the occupied leaves (m^3).
    pub fn occupied_volume_m3(&self) -> f64 {
        self.occupied.iter().map(|l| l.size_m.powi(3)).sum()
    }

    /// Marks occupied, in `map`, every cell that overlaps an occupied leaf's cube grown by the
    /// map's `inflation_m` on every side (a conservative box approximation of the inflation
    /// sphere). Leaves outside the window are skipped. Returns the number of leaves that touched
    /// the window. Call [`LocalMap::update_esdf`] afterwards.
    pub fn load_into(&self, map: &mut LocalMap) -> usize {
        let grow = map.config().inflation_m;
        let mut touched = 0;
        for l in &self.occupied {
            let h = Vec3::repeat(l.size_m * 0.5 + grow);
            if map.set_occupied_box(&(l.center_enu_m - h), &(l.center_enu_m + h)) > 0 {
                touched += 1;
            }
        }
        touched
    }
}

/// Why a `.bt` file could not be read. Every variant names the byte offset.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OctoMapError {
    /// The first line is not `# Octomap OcTree binary file`.
    #[error("byte 0: not an OctoMap binary file (first line must be `{MAGIC}`)")]
    BadMagic,
    /// A header line is malformed, unknown or not text.
    #[error("byte {offset}: bad header line: {why}")]
    BadHeader {
        /// Offset of the line's first byte.
        offset: usize,
        /// What is wrong.
        why: &'static str,
    },
    /// The header ended (or the file ended) without a required key.
    #[error("byte {offset}: header has no `{key}` line before `data`")]
    MissingKey {
        /// Offset where the header ended.
        offset: usize,
        /// The missing key.
        key: &'static str,
    },
    /// The tree type is not `OcTree`.
    #[error("byte {offset}: tree type is not `OcTree`")]
    UnsupportedType {
        /// Offset of the `id` line.
        offset: usize,
    },
    /// The file ended inside the tree.
    #[error("byte {offset}: file truncated inside the tree (node {node} needs 2 bytes)")]
    Truncated {
        /// Offset where the next node's 2 bytes were expected.
        offset: usize,
        /// Index of the node being read.
        node: usize,
    },
    /// An inner node at the deepest level claims children.
    #[error("byte {offset}: node at depth {depth} has children (the tree is 16 deep)")]
    TooDeep {
        /// Offset of the node.
        offset: usize,
        /// Its depth.
        depth: u32,
    },
    /// The tree holds a different number of nodes than the header's `size`.
    #[error("byte {offset}: tree has {read} nodes, header says {expected}")]
    SizeMismatch {
        /// Offset just after the tree.
        offset: usize,
        /// Nodes read.
        read: usize,
        /// Header `size`.
        expected: usize,
    },
    /// Bytes follow the tree.
    #[error("byte {offset}: {extra} unexpected bytes after the tree")]
    TrailingBytes {
        /// Offset just after the tree.
        offset: usize,
        /// How many bytes follow.
        extra: usize,
    },
}

struct Header {
    resolution_m: f64,
    size: usize,
    data_offset: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, OctoMapError> {
    let mut pos = 0usize;
    let mut first = true;
    let (mut id_ok, mut res, mut size) = (false, None, None);
    loop {
        let line_start = pos;
        let Some(nl) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            if first {
                return Err(OctoMapError::BadMagic);
            }
            return Err(OctoMapError::MissingKey {
                offset: bytes.len(),
                key: "data",
            });
        };
        pos += nl + 1;
        let bad = |why| OctoMapError::BadHeader {
            offset: line_start,
            why,
        };
        let Ok(line) = std::str::from_utf8(&bytes[line_start..line_start + nl]) else {
            return Err(if first {
                OctoMapError::BadMagic
            } else {
                bad("not UTF-8 text")
            });
        };
        let line = line.trim_end_matches('\r').trim();
        if first {
            if !line.starts_with(MAGIC) {
                return Err(OctoMapError::BadMagic);
            }
            first = false;
            continue;
        }
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let key = parts.next().unwrap_or("");
        let value = parts.next();
        match (key, value) {
            ("data", None) => break,
            ("id", Some(v)) => {
                if v != "OcTree" {
                    return Err(OctoMapError::UnsupportedType { offset: line_start });
                }
                id_ok = true;
            }
            ("size", Some(v)) => {
                size = Some(
                    v.parse::<usize>()
                        .map_err(|_| bad("`size` is not a count"))?,
                );
            }
            ("res", Some(v)) => {
                let r = v.parse::<f64>().map_err(|_| bad("`res` is not a number"))?;
                if !(r.is_finite() && r > 0.0) {
                    return Err(bad("`res` must be finite and > 0"));
                }
                res = Some(r);
            }
            _ => return Err(bad("expected `id`, `size`, `res` or `data`")),
        }
    }
    if !id_ok {
        return Err(OctoMapError::MissingKey {
            offset: pos,
            key: "id",
        });
    }
    let size = size.ok_or(OctoMapError::MissingKey {
        offset: pos,
        key: "size",
    })?;
    let resolution_m = res.ok_or(OctoMapError::MissingKey {
        offset: pos,
        key: "res",
    })?;
    Ok(Header {
        resolution_m,
        size,
        data_offset: pos,
    })
}

/// Decodes an OctoMap `.bt` file held in memory.
///
/// # Errors
/// [`OctoMapError`] with the byte offset for a bad header, a truncated or malformed tree, a
/// node count that differs from the header, or trailing bytes.
pub fn read_bt(bytes: &[u8]) -> Result<OctoMap, OctoMapError> {
    let h = parse_header(bytes)?;
    let mut map = OctoMap {
        resolution_m: h.resolution_m,
        header_size: h.size,
        inner_nodes: 0,
        free_leaves: 0,
        occupied: Vec::new(),
    };
    let mut pos = h.data_offset;
    if h.size > 0 {
        // Explicit stack instead of recursion: (children word, next child, key lower corner,
        // depth). At most 17 entries.
        let mut stack: Vec<(u16, u8, [i64; 3], u32)> = Vec::with_capacity(TREE_DEPTH as usize + 1);
        let root = read_word(bytes, &mut pos, 0)?;
        map.inner_nodes = 1;
        stack.push((root, 0, [0; 3], 0));
        while let Some(top) = stack.last_mut() {
            let (word, child, lo, depth) = *top;
            if child == 8 {
                stack.pop();
                continue;
            }
            top.1 += 1;
            let bits = (word >> (2 * child)) & 0b11;
            if bits == 0 {
                continue;
            }
            // Key range of the child: half the parent's along each axis.
            let half = 1i64 << (TREE_DEPTH - depth - 1);
            let mut clo = lo;
            for (a, k) in clo.iter_mut().enumerate() {
                if child & (1 << a) != 0 {
                    *k += half;
                }
            }
            match bits {
                0b10 => {
                    // bit 2i + 1 set only: occupied leaf.
                    let size_m = half as f64 * h.resolution_m;
                    let c = |k: i64| (k - KEY_OFFSET) as f64 * h.resolution_m + 0.5 * size_m;
                    map.occupied.push(OctoLeaf {
                        center_enu_m: Vec3::new(c(clo[0]), c(clo[1]), c(clo[2])),
                        size_m,
                        depth: (depth + 1) as u8,
                    });
                }
                0b01 => map.free_leaves += 1,
                _ => {
                    let node_offset = pos;
                    if depth + 1 >= TREE_DEPTH {
                        return Err(OctoMapError::TooDeep {
                            offset: node_offset,
                            depth: depth + 1,
                        });
                    }
                    let node = map.node_count();
                    let w = read_word(bytes, &mut pos, node)?;
                    map.inner_nodes += 1;
                    stack.push((w, 0, clo, depth + 1));
                }
            }
        }
    }
    let read = map.node_count();
    if read != h.size {
        return Err(OctoMapError::SizeMismatch {
            offset: pos,
            read,
            expected: h.size,
        });
    }
    if pos != bytes.len() {
        return Err(OctoMapError::TrailingBytes {
            offset: pos,
            extra: bytes.len() - pos,
        });
    }
    Ok(map)
}

fn read_word(bytes: &[u8], pos: &mut usize, node: usize) -> Result<u16, OctoMapError> {
    match bytes.get(*pos..*pos + 2) {
        Some(b) => {
            *pos += 2;
            Ok(u16::from_le_bytes([b[0], b[1]]))
        }
        None => Err(OctoMapError::Truncated { offset: *pos, node }),
    }
}
