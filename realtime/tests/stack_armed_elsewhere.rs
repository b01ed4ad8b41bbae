//! An autopilot found armed under a mode that is not ours (a pilot flying it in POSCTL) is
//! never taken over: no setpoint, no mode change, no ARM, however long the stack runs; the
//! status says `armed_elsewhere`. Lockstep stack against the kinematic PX4 over UDP loopback.

mod stack_support;

use firmware_io::Vec3;
use realtime::stack::StackOptions;
use realtime::status::Autopilot;
use stack_support::{sim_config, Rig};

#[test]
fn a_vehicle_flying_under_another_mode_is_never_taken_over() {
    let cfg = sim_config();
    let mut rig = Rig::new(&cfg, StackOptions::default());
    rig.px4.armed = true; // the pilot flies it (custom_mode stays POSCTL)
    rig.px4.p_enu_m = Vec3::new(3.0, -2.0, 5.0);
    let reference: Vec<Vec3> = (0..=8)
        .map(|i| Vec3::new(0.5 * i as f64, 0.0, 2.0))
        .collect();
    rig.stack.set_reference(&reference).expect("reference");
    // 20 s of lockstep: more than prestream + mode + arm would take several times over
    for _ in 0..2_000 {
        rig.step();
    }
    let st = rig.stack.status();
    assert_eq!(rig.stack.autopilot(), Autopilot::ArmedElsewhere, "{st:#?}");
    assert!(!rig.px4.offboard(), "PX4 was switched to OFFBOARD");
    assert_eq!(rig.px4.setpoints_rx, 0, "setpoints reached PX4");
    assert_eq!(st.setpoints_sent, 0, "{st:#?}");
    assert_eq!(st.commands_sent, 0, "commands sent: {st:#?}");
}
