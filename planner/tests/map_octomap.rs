//! OctoMap `.bt` reader on the real Freiburg corridor map (fixtures/octomap_geb079.bt, BSD-3):
//! counts and bounds against the independent check in ../shared/data/README.md, corrupt
//! inputs, and loading into a LocalMap window.

#[path = "../../tests/src/oracle.rs"]
mod oracle;

use std::path::Path;

use planner::map::octomap::{read_bt, OctoMapError};
use planner::map::{LocalMap, MapConfig};
use planner::{DistanceField, Vec3};

fn fixture() -> Vec<u8> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/octomap_geb079.bt");
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn counts_and_bounds_match_the_independent_reader() {
    let m = read_bt(&fixture()).unwrap();
    assert_eq!(m.resolution_m, 0.08);
    assert_eq!(m.header_size, 532_566);
    assert_eq!(m.node_count(), 532_566);
    assert_eq!(m.inner_nodes, 104_422);
    assert_eq!(m.occupied.len(), 143_729);
    assert_eq!(m.free_leaves, 284_415);
    let (lo, hi) = m.occupied_bounds().unwrap();
    // README: x -8.0..31.0, y -7.5..7.4, z -0.3..2.8 m (one decimal).
    let want_lo = Vec3::new(-8.0, -7.5, -0.3);
    let want_hi = Vec3::new(31.0, 7.4, 2.8);
    for a in 0..3 {
        assert!((lo[a] - want_lo[a]).abs() <= 0.1, "min {lo:?}");
        assert!((hi[a] - want_hi[a]).abs() <= 0.1, "max {hi:?}");
    }
    // "The occupied cells fill about 95 m^3".
    let v = m.occupied_volume_m3();
    assert!((v - 95.0).abs() < 2.0, "volume {v}");
}

#[test]
fn the_copy_in_shared_data_is_the_same_file() {
    let Some(p) = oracle::shared_data("maps/octomap_geb079.bt") else {
        return;
    };
    assert_eq!(std::fs::read(&p).unwrap(), fixture());
}

#[test]
fn truncated_file_names_the_offset() {
    let b = fixture();
    let data = b.windows(5).position(|w| w == b"data\n").unwrap() + 5;
    let cut = data + 1001;
    match read_bt(&b[..cut]) {
        Err(OctoMapError::Truncated { offset, .. }) => {
            assert!(
                offset <= cut && offset + 2 > cut,
                "offset {offset} cut {cut}"
            );
        }
        other => panic!("expected Truncated, got {other:?}"),
    }
    let msg = read_bt(&b[..cut]).unwrap_err().to_string();
    assert!(msg.starts_with("byte "), "{msg}");
    // Every truncation point is an error, never a panic.
    for cut in (0..b.len()).step_by(997) {
        assert!(read_bt(&b[..cut]).is_err(), "cut {cut}");
    }
    // Trailing bytes.
    let mut extra = b.clone();
    extra.extend_from_slice(b"xx");
    assert!(matches!(
        read_bt(&extra),
        Err(OctoMapError::TrailingBytes { extra: 2, .. })
    ));
}

#[test]
fn corrupt_headers_and_garbage_are_errors() {
    assert_eq!(read_bt(b""), Err(OctoMapError::BadMagic));
    assert_eq!(read_bt(b"hello\nworld\n"), Err(OctoMapError::BadMagic));
    let hdr = |body: &str| format!("# Octomap OcTree binary file\n{body}");
    assert!(matches!(
        read_bt(hdr("id ColorOcTree\nsize 0\nres 0.1\ndata\n").as_bytes()),
        Err(OctoMapError::UnsupportedType { .. })
    ));
    assert!(matches!(
        read_bt(hdr("id OcTree\nsize 0\ndata\n").as_bytes()),
        Err(OctoMapError::MissingKey { key: "res", .. })
    ));
    assert!(matches!(
        read_bt(hdr("id OcTree\nsize x\nres 0.1\ndata\n").as_bytes()),
        Err(OctoMapError::BadHeader { offset: 39, .. })
    ));
    assert!(matches!(
        read_bt(hdr("id OcTree\nsize 1\nres -1\ndata\n").as_bytes()),
        Err(OctoMapError::BadHeader { .. })
    ));
    assert!(matches!(
        read_bt(hdr("id OcTree\nsize 1\nres 0.1\n").as_bytes()),
        Err(OctoMapError::MissingKey { key: "data", .. })
    ));
    // An empty tree is fine.
    let e = read_bt(hdr("id OcTree\nsize 0\nres 0.1\ndata\n").as_bytes()).unwrap();
    assert_eq!(e.node_count(), 0);
    // A chain of inner nodes deeper than 16 levels.
    let mut deep = hdr("id OcTree\nsize 100\nres 0.1\ndata\n").into_bytes();
    for _ in 0..20 {
        deep.extend_from_slice(&[0b11, 0]);
    }
    assert!(matches!(
        read_bt(&deep),
        Err(OctoMapError::TooDeep { depth: 16, .. })
    ));
    // A wrong node count.
    let mut one = hdr("id OcTree\nsize 5\nres 0.1\ndata\n").into_bytes();
    one.extend_from_slice(&[0b10, 0]);
    assert!(matches!(
        read_bt(&one),
        Err(OctoMapError::SizeMismatch {
            read: 2,
            expected: 5,
            ..
        })
    ));
    // Random garbage after a valid header, and random byte flips in the real tree: errors or
    // maps, never panics.
    let b = fixture();
    let data = b.windows(5).position(|w| w == b"data\n").unwrap() + 5;
    let mut s: u64 = 12345;
    let mut rnd = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 33) as usize
    };
    for _ in 0..20 {
        let mut g = b[..data].to_vec();
        let n = rnd() % 5000;
        g.extend((0..n).map(|_| rnd() as u8));
        let _ = read_bt(&g);
        let mut f = b.clone();
        for _ in 0..5 {
            let i = data + rnd() % (b.len() - data);
            f[i] ^= 1 << (rnd() % 8);
        }
        let _ = read_bt(&f);
    }
}

#[test]
fn corridor_loads_into_a_window() {
    let m = read_bt(&fixture()).unwrap();
    let mut map = LocalMap::new(MapConfig {
        size_m: Vec3::new(8.0, 8.0, 3.2),
        resolution_m: 0.1,
        inflation_m: 0.0,
    })
    .unwrap();
    map.recenter(&Vec3::new(2.0, 0.0, 1.2));
    let touched = m.load_into(&mut map);
    assert!(touched > 1000, "{touched}");
    map.update_esdf();
    // Every occupied leaf inside the window lies in an occupied cell, and reads <= 0.
    let mut inside = 0;
    for l in &m.occupied {
        if map.contains(&l.center_enu_m) {
            inside += 1;
            assert!(map.is_occupied(&l.center_enu_m));
            let c = map.cell_of(&l.center_enu_m).unwrap();
            assert!(map.cell_distance_m(c).unwrap() < 0.0);
        }
    }
    assert_eq!(inside, touched.min(inside));
    assert!(inside > 1000);
    // The corridor has free space with clearance somewhere in the window.
    let [nx, ny, nz] = map.dims();
    let mut best = f64::NEG_INFINITY;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                best = best.max(map.cell_distance_m([x, y, z]).unwrap());
            }
        }
    }
    assert!(best > 0.3, "max clearance {best}");
    assert!(map.distance(&Vec3::new(2.0, 0.0, 1.2)).is_finite());
}
