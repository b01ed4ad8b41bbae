//! Entry points for throughput measurement (`benches/link.rs`, `imagineuav bench link`), behind
//! the feature `bench`. The decode side times [`crate::telemetry::decode_stream`].

use crate::codec::Encoder;
use crate::frames::Vec3;
use crate::setpoint::Setpoint;

/// The setpoint used by the encode benchmark (pos + vel + acc + yaw).
pub fn bench_setpoint(i: u32) -> Setpoint {
    let t = f64::from(i) * 0.02;
    Setpoint {
        p_enu_m: Vec3::new(3.0 * t.cos(), 3.0 * t.sin(), 3.0),
        v_enu_mps: Some(Vec3::new(-1.5 * t.sin(), 1.5 * t.cos(), 0.0)),
        a_enu_mps2: Some(Vec3::new(-0.75 * t.cos(), -0.75 * t.sin(), 0.0)),
        yaw_enu_rad: Some(t),
        yaw_rate_enu_radps: None,
    }
}

/// Encodes `n` setpoints with `enc`; returns the total bytes produced.
pub fn encode_setpoints(enc: &mut Encoder, n: u32) -> usize {
    let mut total = 0;
    for i in 0..n {
        let msg = bench_setpoint(i).to_message(i, 1, 1);
        total += enc.encode(&msg, u64::from(i)).len();
    }
    total
}
