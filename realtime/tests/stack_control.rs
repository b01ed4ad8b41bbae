//! The control socket on the lockstep stack: the same tick core as `fly` takes `hold` and `land`
//! from a real `ControlServer` (with the confirmed replies `fly` serves) while it flies a mission
//! against a kinematic PX4 over real MAVLink (UDP loopback): `status` names the phase, `hold`
//! answers ok once the loop holds and the vehicle stops, `land` once PX4 acknowledged NAV_LAND,
//! and the mission lands.

mod stack_support;

use firmware_io::Vec3;
use realtime::control::{client_request, ControlServer, Request, StatusSnapshot};
use realtime::mission::Phase;
use realtime::slot::LatestSlot;
use realtime::stack::StackOptions;
use stack_support::{sim_config, Rig};
use std::os::unix::fs::PermissionsExt;
use std::sync::Arc;

/// Sends `req` on a side thread while the lockstep rig keeps stepping (the reply waits on what
/// the loop publishes); returns the response.
fn request_while_flying(
    rig: &mut Rig,
    sock: &std::path::Path,
    req: Request,
) -> realtime::control::Response {
    let sock = sock.to_path_buf();
    let h = std::thread::spawn(move || client_request(&sock, &req));
    for _ in 0..20_000 {
        if h.is_finished() {
            break;
        }
        rig.step();
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    h.join().expect("client thread").expect("request")
}

#[test]
fn hold_and_land_through_the_socket_on_the_lockstep_stack() {
    let dir = tempfile::Builder::new()
        .permissions(std::fs::Permissions::from_mode(0o700))
        .tempdir()
        .expect("temporary folder");
    let sock = dir.path().join("ctl.sock");
    let cfg = sim_config();
    let mut rig = Rig::new(&cfg, StackOptions::default());
    let slot = Arc::new(LatestSlot::new(StatusSnapshot::default()));
    let (_server, inbox) = ControlServer::start(&sock, slot.clone(), 8).expect("control server");
    rig.stack.set_control(Some(slot), Some(inbox));
    let reference: Vec<Vec3> = (0..=40)
        .map(|i| Vec3::new(0.5 * i as f64, 0.0, 2.0))
        .collect();
    rig.stack.set_reference(&reference).expect("reference");
    rig.run_until(20_000, |r| {
        r.stack.status().phase == Phase::Follow && r.px4.p_enu_m.x > 3.0
    })
    .expect("following");

    let r = request_while_flying(&mut rig, &sock, Request::Status);
    let s = r.status.expect("status");
    assert_eq!(s["phase"], "follow", "{s}");
    assert_eq!(s["px4_mode"], "OFFBOARD", "{s}");

    let r = request_while_flying(&mut rig, &sock, Request::Hold);
    assert!(r.ok, "hold: {r:?}");
    // held: after 3 s to brake, the vehicle stays where it is
    for _ in 0..300 {
        rig.step();
    }
    let p0 = rig.px4.p_enu_m;
    for _ in 0..100 {
        rig.step();
    }
    let moved = (rig.px4.p_enu_m - p0).norm();
    assert!(moved < 0.2, "moved {moved:.2} m in 1 s after hold");
    assert!(
        rig.px4.p_enu_m.x < 15.0,
        "held short of the reference's end"
    );

    let r = request_while_flying(&mut rig, &sock, Request::Land);
    assert!(r.ok, "land: {r:?}");
    let st = rig.stack.status();
    assert!(
        matches!(st.phase, Phase::Landing | Phase::Landed),
        "{:?}",
        st.phase
    );
    rig.run_until(20_000, |r| r.stack.finished())
        .expect("landed");
    assert_eq!(rig.stack.status().phase, Phase::Landed);
    assert!(rig.px4.p_enu_m.z < 0.05);
}
