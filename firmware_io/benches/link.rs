//! Link throughput: setpoint encode (+ UDP send) and telemetry decode of a real PX4 capture.
//! The same frames are timed in pymavlink by `tests/peer/bench_pymavlink.py`; figures and the
//! ratio are in `docs/firmware_io.md`.

use std::net::UdpSocket;
use std::path::Path;

use divan::counter::{BytesCount, ItemsCount};
use divan::Bencher;
use firmware_io::bench_api::{bench_setpoint, encode_setpoints};
use firmware_io::codec::{Encoder, FrameParser};
use firmware_io::telemetry::decode_stream;
use firmware_io::tlog::{read_tlog, TlogItem, TlogReader};
use firmware_io::{Link, LinkConfig, VehicleState};

fn main() {
    divan::main();
}

/// The frames PX4 SITL sent (timestamps stripped), or the ArduSub fixture's when absent.
fn capture() -> Vec<u8> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let px4 = root.join("../shared/data/tlog/px4_sitl_sih_offboard.tlog");
    let path = if px4.exists() {
        px4
    } else {
        root.join("fixtures/ardusub_log_tools_small.tlog")
    };
    let data = read_tlog(&path).expect("read capture");
    let mut out = Vec::new();
    for item in TlogReader::new(&data) {
        if let TlogItem::Frame {
            frame,
            verified: true,
            ..
        } = item
        {
            out.extend_from_slice(frame.bytes());
        }
    }
    out
}

#[divan::bench]
fn telemetry_decode(b: Bencher) {
    let stream = capture();
    let mut parser = FrameParser::new();
    let frames = decode_stream(&stream, &mut parser, &mut VehicleState::default(), (1, 1)).frames;
    b.counter(ItemsCount::new(frames as usize))
        .counter(BytesCount::new(stream.len()))
        .bench_local(|| {
            let mut st = VehicleState::default();
            divan::black_box(decode_stream(
                divan::black_box(&stream),
                &mut parser,
                &mut st,
                (1, 1),
            ))
        });
}

#[divan::bench]
fn setpoint_encode(b: Bencher) {
    let mut enc = Encoder::new(1, 191, None);
    b.counter(ItemsCount::new(1000usize))
        .bench_local(|| divan::black_box(encode_setpoints(&mut enc, 1000)));
}

#[divan::bench]
fn setpoint_encode_signed(b: Bencher) {
    let mut enc = Encoder::new(1, 191, Some(([7u8; 32], 1)));
    b.counter(ItemsCount::new(1000usize))
        .bench_local(|| divan::black_box(encode_setpoints(&mut enc, 1000)));
}

#[divan::bench]
fn setpoint_encode_send_udp(b: Bencher) {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_nonblocking(true).unwrap();
    let port = sink.local_addr().unwrap().port();
    let mut link = Link::open(LinkConfig {
        url: format!("udpout:127.0.0.1:{port}"),
        ..LinkConfig::default()
    })
    .unwrap();
    let mut buf = [0u8; 2048];
    let mut i = 0u32;
    b.counter(ItemsCount::new(1usize)).bench_local(|| {
        i = i.wrapping_add(1);
        let sent = link
            .send_setpoint(&bench_setpoint(i), u64::from(i) * 20_000_000)
            .unwrap();
        // Drain so the receive buffer never fills.
        while sink.recv(&mut buf).is_ok() {}
        divan::black_box(sent)
    });
}
