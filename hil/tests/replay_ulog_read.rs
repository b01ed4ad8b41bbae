//! The ULog reader on the real logs: complete reads, values equal to the independent `px4-ulog`
//! parser and to pyulog, and corruption giving an error with its byte offset or a clean partial
//! read, never a panic.

mod replay_common;

use std::path::Path;

use px4_ulog::stream_parser::{read_file_with_simple_callback, Message, SimpleCallbackResult};
use realtime::ulog::read::{read_bytes, read_file, state_stream, LogEnd, ReadOptions, UlogError};

#[test]
fn every_real_log_reads_completely_with_all_three_topics() {
    let logs = replay_common::all_logs();
    assert!(!logs.is_empty(), "the fixtures/ logs are always present");
    for p in logs {
        let s = read_file(&p, ReadOptions::default())
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(s.end, LogEnd::Complete, "{}", p.display());
        assert!(!s.local_position.is_empty(), "{}", p.display());
        assert!(!s.attitude.is_empty(), "{}", p.display());
        assert!(!s.nav_state.is_empty(), "{}", p.display());
        assert!(s.local_position.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        assert_eq!(s.info.get("sys_name").map(String::as_str), Some("PX4"));
        let states = state_stream(&s);
        assert_eq!(states.len(), s.local_position.len());
    }
}

/// (timestamp, x, y, z) of vehicle_local_position and (timestamp, q) of vehicle_attitude,
/// instance 0, as the px4-ulog crate reads them.
type Oracle = (Vec<(u64, [f32; 3])>, Vec<(u64, [f32; 4])>);

fn px4_ulog_oracle(p: &Path) -> Oracle {
    let mut lpos = Vec::new();
    let mut att = Vec::new();
    let mut cb = |m: &Message| {
        if let Message::Data(d) = m {
            if d.multi_id.value() != 0 {
                return SimpleCallbackResult::KeepReading;
            }
            let f = d.flattened_format;
            let ts = f
                .timestamp_field
                .as_ref()
                .map(|t| t.parse_timestamp(d.data));
            let get =
                |name: &str| -> f32 { f.get_field_parser::<f32>(name).unwrap().parse(d.data) };
            match f.message_name() {
                "vehicle_local_position" => {
                    lpos.push((ts.unwrap(), [get("x"), get("y"), get("z")]))
                }
                "vehicle_attitude" => att.push((
                    ts.unwrap(),
                    [get("q[0]"), get("q[1]"), get("q[2]"), get("q[3]")],
                )),
                _ => {}
            }
        }
        SimpleCallbackResult::KeepReading
    };
    read_file_with_simple_callback(p.to_str().unwrap(), &mut cb).unwrap();
    lpos.sort_by_key(|s| s.0);
    att.sort_by_key(|s| s.0);
    (lpos, att)
}

#[test]
fn values_equal_the_px4_ulog_crate() {
    for p in replay_common::all_logs() {
        let s = read_file(&p, ReadOptions::default()).unwrap();
        let (lpos, att) = px4_ulog_oracle(&p);
        assert_eq!(lpos.len(), s.local_position.len(), "{}", p.display());
        assert_eq!(att.len(), s.attitude.len(), "{}", p.display());
        for (o, m) in lpos.iter().zip(&s.local_position) {
            assert_eq!(o.0, m.t_us);
            for k in 0..3 {
                assert_eq!(
                    f64::from(o.1[k]).to_bits(),
                    m.p_ned_m[k].to_bits(),
                    "{}",
                    p.display()
                );
            }
        }
        for (o, m) in att.iter().zip(&s.attitude) {
            assert_eq!(o.0, m.t_us);
            for k in 0..4 {
                assert_eq!(f64::from(o.1[k]).to_bits(), m.q_wxyz[k].to_bits());
            }
        }
    }
}

#[test]
fn nav_state_and_validity_equal_pyulog() {
    let Some(py) = replay_common::oracle::python() else {
        return;
    };
    // Line 1: nav_state as timestamp:value; line 2: xy_valid, z_valid counts of
    // vehicle_local_position instance 0.
    let script = "import sys\nfrom pyulog import ULog\n\
                  u = ULog(sys.argv[1], ['vehicle_status', 'vehicle_local_position'])\n\
                  d = u.get_dataset('vehicle_status').data\n\
                  print(' '.join('%d:%d' % (t, n) for t, n in zip(d['timestamp'], d['nav_state'])))\n\
                  l = u.get_dataset('vehicle_local_position', 0).data\n\
                  print(sum(int(v) for v in l['xy_valid']), sum(int(v) for v in l['z_valid']))";
    for p in replay_common::all_logs() {
        let out = std::process::Command::new(&py)
            .arg("-c")
            .arg(script)
            .arg(&p)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let mut lines = text.lines();
        let mut want: Vec<(u64, u8)> = lines
            .next()
            .unwrap()
            .split_whitespace()
            .map(|t| {
                let (a, b) = t.split_once(':').unwrap();
                (a.parse().unwrap(), b.parse().unwrap())
            })
            .collect();
        want.sort_by_key(|w| w.0);
        let s = read_file(&p, ReadOptions::default()).unwrap();
        let got: Vec<(u64, u8)> = s.nav_state.iter().map(|n| (n.t_us, n.nav_state)).collect();
        assert_eq!(got, want, "{}", p.display());
        let valid: Vec<usize> = lines
            .next()
            .unwrap()
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        let xy = s
            .local_position
            .iter()
            .filter(|l| l.xy_valid == Some(true))
            .count();
        let z = s
            .local_position
            .iter()
            .filter(|l| l.z_valid == Some(true))
            .count();
        assert_eq!(
            vec![xy, z],
            valid,
            "{}: xy_valid, z_valid counts",
            p.display()
        );
    }
}

fn check_error_names_its_offset(e: &UlogError, len: usize) {
    let off = e.offset().expect("content errors carry an offset");
    assert!(off <= len as u64, "offset {off} beyond file length {len}");
    assert!(e.to_string().contains(&format!("byte offset {off}")), "{e}");
}

#[test]
fn truncation_gives_an_offset_error_or_a_clean_partial_read() {
    for p in replay_common::fixture_logs() {
        let bytes = std::fs::read(&p).unwrap();
        let full = read_bytes(&bytes, ReadOptions::default()).unwrap();
        let n = bytes.len();
        for cut in [
            0,
            1,
            7,
            15,
            16,
            17,
            18,
            100,
            n / 7,
            n / 3,
            n / 2,
            n - 2,
            n - 1,
        ] {
            let part = &bytes[..cut];
            match read_bytes(part, ReadOptions::default()) {
                Ok(s) => assert_eq!(s.end, LogEnd::Complete), // cut on a message boundary
                Err(e) => {
                    check_error_names_its_offset(&e, cut);
                    assert!(matches!(
                        e,
                        UlogError::Truncated { .. } | UlogError::Corrupt { .. }
                    ));
                }
            }
            if let Ok(s) = read_bytes(part, ReadOptions { keep_partial: true }) {
                assert!(s.local_position.len() <= full.local_position.len());
                // The prefix is exactly the full log's first samples.
                for (a, b) in s.local_position.iter().zip(&full.local_position) {
                    assert_eq!(a, b);
                }
            }
        }
        // Cut mid-way through the data: the error is a truncation at the last message's offset.
        let e = read_bytes(&bytes[..n - 1], ReadOptions::default()).unwrap_err();
        assert!(matches!(e, UlogError::Truncated { .. }), "{e}");
    }
}

#[test]
fn corruption_gives_an_offset_error_or_a_clean_read_never_a_panic() {
    // Header magic.
    let p = replay_common::fixture_logs().into_iter().next().unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let mut bad = bytes.clone();
    bad[3] ^= 0xff;
    let e = read_bytes(&bad, ReadOptions::default()).unwrap_err();
    assert_eq!(e.offset(), Some(0));
    // The type byte of the first message (right after the 16-byte header).
    let mut bad = bytes.clone();
    bad[18] = 0xee;
    let e = read_bytes(&bad, ReadOptions::default()).unwrap_err();
    assert_eq!(e.offset(), Some(16), "{e}");
    assert!(e.to_string().contains("byte offset 16"), "{e}");

    // Deterministic pseudo-random single-byte flips over every fixture, half of them in the
    // definitions (formats, subscriptions), the rest anywhere.
    let mut rng: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let (mut errors, mut clean) = (0, 0);
    for p in replay_common::fixture_logs() {
        let bytes = std::fs::read(&p).unwrap();
        for i in 0..40 {
            let span = if i % 2 == 0 {
                bytes.len().min(64 * 1024)
            } else {
                bytes.len()
            };
            let at = (next() % span as u64) as usize;
            let mut bad = bytes.clone();
            bad[at] ^= (next() % 255 + 1) as u8;
            match read_bytes(&bad, ReadOptions::default()) {
                Ok(_) => clean += 1,
                Err(e) => {
                    errors += 1;
                    check_error_names_its_offset(&e, bad.len());
                }
            }
            let partial = read_bytes(&bad, ReadOptions { keep_partial: true });
            if let Ok(s) = partial {
                if let LogEnd::Partial { offset, reason } = &s.end {
                    assert!(reason.contains(&format!("byte offset {offset}")));
                }
            }
        }
    }
    eprintln!("byte flips: {errors} errors, {clean} clean reads");
    assert!(errors > 0, "some flips must break the framing");
}
