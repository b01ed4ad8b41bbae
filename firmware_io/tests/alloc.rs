//! Steady-state encode and decode allocate nothing: a counting global allocator around many
//! cycles of telemetry send/receive/decode, setpoint and heartbeat encode+send, and the OFFBOARD
//! state machine, unsigned and signed.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use firmware_io::common::{
    MavMessage, ATTITUDE_QUATERNION_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
    SYS_STATUS_DATA,
};
use firmware_io::{
    Health, Link, LinkConfig, Offboard, OffboardConfig, Setpoint, SigningSetup, Vec3, VehicleState,
};

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
    static ON: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator; the bookkeeping touches only const-initialised
// thread-locals, which never allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as our caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as our caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if ON.with(|o| o.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        // SAFETY: same contract as our caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|c| c.set(0));
    ON.with(|o| o.set(true));
    let r = f();
    ON.with(|o| o.set(false));
    (r, COUNT.with(|c| c.get()))
}

fn telemetry(i: u32) -> [MavMessage; 5] {
    let t = i as f32 * 0.01;
    [
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0x0006_0000,
            ..HEARTBEAT_DATA::default()
        }),
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: i,
            x: t,
            y: 2.0 * t,
            z: -3.0,
            vx: 1.0,
            vy: 2.0,
            vz: 0.0,
        }),
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: i,
            q1: 1.0,
            ..ATTITUDE_QUATERNION_DATA::default()
        }),
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: u64::from(i) * 1000,
            q: [1.0, 0.0, 0.0, 0.0],
            ..ODOMETRY_DATA::default()
        }),
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            voltage_battery: 16_000,
            battery_remaining: 80,
            ..SYS_STATUS_DATA::default()
        }),
    ]
}

fn run(signing: Option<SigningSetup>) {
    let ours = LinkConfig {
        url: "udpin:127.0.0.1:0".into(),
        signing,
        heartbeat_rate_hz: 50.0,
        ..LinkConfig::default()
    };
    let mut link = Link::open(ours).unwrap();
    let port = link.local_addr().unwrap().port();
    let px4 = LinkConfig {
        url: format!("udpout:127.0.0.1:{port}"),
        system_id: 1,
        component_id: 1,
        signing,
        ..LinkConfig::default()
    };
    let mut ap = Link::open(px4).unwrap();
    let clock = common::Clock::new();
    let mut state = VehicleState::default();
    let mut scratch = VehicleState::default();
    let mut ob = Offboard::new(OffboardConfig::default());
    ob.start(clock.now_ns());
    let cycle = |link: &mut Link,
                 ap: &mut Link,
                 ob: &mut Offboard,
                 i: u32,
                 state: &mut VehicleState,
                 scratch: &mut VehicleState| {
        let now = clock.now_ns();
        for m in telemetry(i).iter() {
            ap.send_message(m, now).unwrap();
        }
        link.poll(now, state);
        ap.poll(now, scratch);
        let out = ob.step(now, state);
        let sp = Setpoint {
            p_enu_m: Vec3::new(1.0, 2.0, 3.0),
            v_enu_mps: Some(Vec3::zeros()),
            a_enu_mps2: None,
            yaw_enu_rad: Some(0.3),
            yaw_rate_enu_radps: None,
        };
        if out.stream_setpoints {
            link.send_setpoint(&sp, now).unwrap();
            ob.note_setpoint_sent(now);
        }
        if let Some((cmd, conf)) = out.command {
            link.send_command(cmd, conf, now).unwrap();
        }
        if link.heartbeat_due(now) {
            link.send_heartbeat(Health::Active, now).unwrap();
        }
    };
    for i in 0..200 {
        cycle(&mut link, &mut ap, &mut ob, i, &mut state, &mut scratch);
    }
    let before = *link.stats();
    let ((), allocs) = counted(|| {
        for i in 200..2200 {
            cycle(&mut link, &mut ap, &mut ob, i, &mut state, &mut scratch);
        }
    });
    // Let the last datagrams arrive, then check the loop really moved data.
    std::thread::sleep(std::time::Duration::from_millis(50));
    link.poll(clock.now_ns(), &mut state);
    let after = *link.stats();
    assert_eq!(
        allocs, 0,
        "steady-state link cycles allocated {allocs} times"
    );
    assert!(
        after.decoded - before.decoded > 5_000,
        "decoded only {}",
        after.decoded - before.decoded
    );
    assert!(after.tx_frames > before.tx_frames);
    assert_eq!(
        after.bad_signature + after.unsigned_rejected + after.bad_crc,
        0
    );
    assert_eq!(state.local_position.time_boot_ms, 2199);
}

#[test]
fn steady_state_link_allocates_nothing() {
    // Positive control: the counter sees an allocation.
    let (v, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert!(n >= 1 && v.len() == 16);
    run(None);
    run(Some(SigningSetup {
        key: [0x42; 32],
        link_id: 1,
        require_signed: true,
    }));
    // Decoding a captured stream allocates nothing either.
    let Some(path) = common::shared_data("tlog/px4_sitl_sih_offboard.tlog") else {
        return;
    };
    let data = firmware_io::tlog::read_tlog(&path).unwrap();
    let mut stream = Vec::new();
    for item in firmware_io::tlog::TlogReader::new(&data) {
        if let firmware_io::tlog::TlogItem::Frame { frame, .. } = item {
            stream.extend_from_slice(frame.bytes());
        }
    }
    let mut parser = firmware_io::codec::FrameParser::new();
    let mut st = VehicleState::default();
    let (s, allocs) =
        counted(|| firmware_io::telemetry::decode_stream(&stream, &mut parser, &mut st, (1, 1)));
    assert_eq!(allocs, 0);
    assert_eq!(s.frames, 42_795);
}
