//! A small kinematic PX4 stand-in for the realtime crate's tests, speaking real MAVLink over UDP
//! loopback (the full simulated PX4 lives in `hil`). It answers DO_SET_MODE / ARM / NAV_LAND with
//! COMMAND_ACK, tracks position setpoints with a first-order lag, lands at 1 m/s, and leaves
//! OFFBOARD when setpoints stop for 0.5 s (PX4's COM_OF_LOSS_T).
#![allow(dead_code)]

use firmware_io::codec::{Encoder, FrameParser, Parsed};
use firmware_io::common::*;
use firmware_io::Vec3;
use realtime::clock::SimClock;
use realtime::config::{configs_dir, Config};
use std::net::{SocketAddr, UdpSocket};

const OFFBOARD: u32 = 6 << 16;
const POSCTL: u32 = 3 << 16;
const AUTO_LAND: u32 = (4 << 16) | (6 << 24);
const AUTO_LOITER: u32 = (4 << 16) | (3 << 24);

/// The fake autopilot.
pub struct FakePx4 {
    sock: UdpSocket,
    peer: SocketAddr,
    enc: Encoder,
    parser: FrameParser,
    buf: Vec<u8>,
    pub p_enu_m: Vec3,
    pub v_enu_mps: Vec3,
    pub armed: bool,
    pub custom_mode: u32,
    pub target_enu_m: Option<Vec3>,
    pub v_ff_enu_mps: Vec3,
    last_setpoint_s: f64,
    pub setpoints_rx: u64,
    pub silent: bool,
    /// MAV_STATE of the onboard computer's last heartbeat.
    pub onboard_state: Option<MavState>,
    t_s: f64,
    last_hb_s: f64,
}

impl FakePx4 {
    /// A fake at rest on the ground at `p_enu_m`, talking to the stack's link at `peer`.
    pub fn new(peer: SocketAddr, p_enu_m: Vec3) -> FakePx4 {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        sock.set_nonblocking(true).expect("nonblocking");
        FakePx4 {
            sock,
            peer,
            enc: Encoder::new(1, 1, None),
            parser: FrameParser::new(),
            buf: vec![0u8; 65536],
            p_enu_m,
            v_enu_mps: Vec3::zeros(),
            armed: false,
            custom_mode: POSCTL,
            target_enu_m: None,
            v_ff_enu_mps: Vec3::zeros(),
            last_setpoint_s: f64::NEG_INFINITY,
            setpoints_rx: 0,
            silent: false,
            onboard_state: None,
            t_s: 0.0,
            last_hb_s: f64::NEG_INFINITY,
        }
    }

    pub fn offboard(&self) -> bool {
        self.custom_mode == OFFBOARD
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = self.enc.encode(msg, 0);
        let _ = self.sock.send_to(bytes, self.peer);
    }

    fn ack(&mut self, command: MavCmd) {
        let msg = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result: MavResult::MAV_RESULT_ACCEPTED,
            progress: 0,
            result_param2: 0,
            target_system: 1,
            target_component: 191,
        });
        self.send(&msg);
    }

    fn receive(&mut self) {
        let mut msgs = Vec::new();
        while let Ok(n) = self.sock.recv(&mut self.buf) {
            let data = self.buf[..n].to_vec();
            self.parser.push(&data);
            while let Some(p) = self.parser.next_frame() {
                if let Parsed::Frame(f) = p {
                    if let Ok(m) = f.decode() {
                        msgs.push(m);
                    }
                }
            }
        }
        for m in msgs {
            match m {
                MavMessage::SET_POSITION_TARGET_LOCAL_NED(s) => {
                    // NED -> ENU
                    self.target_enu_m =
                        Some(Vec3::new(f64::from(s.y), f64::from(s.x), -f64::from(s.z)));
                    self.v_ff_enu_mps =
                        Vec3::new(f64::from(s.vy), f64::from(s.vx), -f64::from(s.vz));
                    self.last_setpoint_s = self.t_s;
                    self.setpoints_rx += 1;
                }
                MavMessage::HEARTBEAT(h) => self.onboard_state = Some(h.system_status),
                MavMessage::COMMAND_LONG(c) => match c.command {
                    MavCmd::MAV_CMD_DO_SET_MODE => {
                        if self.t_s - self.last_setpoint_s < 0.5 {
                            self.custom_mode = OFFBOARD;
                        }
                        self.ack(c.command);
                    }
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                        self.armed = c.param1 > 0.5;
                        self.ack(c.command);
                    }
                    MavCmd::MAV_CMD_NAV_LAND => {
                        self.custom_mode = AUTO_LAND;
                        self.ack(c.command);
                    }
                    _ => {}
                },
                _ => {}
            }
        }
    }

    /// Advance `dt_s`: receive, move, send telemetry.
    pub fn step(&mut self, dt_s: f64) {
        self.t_s += dt_s;
        self.receive();
        if self.offboard() && self.t_s - self.last_setpoint_s > 0.5 {
            self.custom_mode = AUTO_LOITER;
        }
        let on_ground = self.p_enu_m.z <= 1e-3;
        self.v_enu_mps = if !self.armed {
            Vec3::zeros()
        } else if self.custom_mode == AUTO_LAND {
            if on_ground {
                self.armed = false;
            }
            Vec3::new(0.0, 0.0, -1.0)
        } else if self.offboard() {
            match self.target_enu_m {
                Some(t) => {
                    let v = self.v_ff_enu_mps + (t - self.p_enu_m) / 0.2;
                    if v.norm() > 5.0 {
                        v.normalize() * 5.0
                    } else {
                        v
                    }
                }
                None => Vec3::zeros(),
            }
        } else {
            Vec3::zeros()
        };
        self.p_enu_m += self.v_enu_mps * dt_s;
        if self.p_enu_m.z < 0.0 {
            self.p_enu_m.z = 0.0;
            self.v_enu_mps.z = 0.0;
        }
        if self.silent {
            return;
        }
        if self.t_s - self.last_hb_s >= 0.1 {
            self.last_hb_s = self.t_s;
            let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.custom_mode,
                mavtype: MavType::MAV_TYPE_QUADROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode: base,
                system_status: MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            self.send(&hb);
            let landed = if self.p_enu_m.z <= 1e-3 {
                MavLandedState::MAV_LANDED_STATE_ON_GROUND
            } else {
                MavLandedState::MAV_LANDED_STATE_IN_AIR
            };
            let ext = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: landed,
            });
            self.send(&ext);
        }
        let lp = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: (self.t_s * 1000.0) as u32,
            x: self.p_enu_m.y as f32,
            y: self.p_enu_m.x as f32,
            z: -self.p_enu_m.z as f32,
            vx: self.v_enu_mps.y as f32,
            vy: self.v_enu_mps.x as f32,
            vz: -self.v_enu_mps.z as f32,
        });
        self.send(&lp);
    }
}

/// The sim deployment config with the link on an ephemeral loopback port.
pub fn sim_config() -> Config {
    let mut cfg = Config::load(&configs_dir().join("sim.toml")).expect("configs/sim.toml");
    cfg.link.url = "udpin:127.0.0.1:0".to_string();
    cfg
}

/// The sim deployment for `fly::run` on threads: the link on a free loopback port (returned),
/// the flight log under `dir/logs`, the control socket at `dir/control/ctl.sock` (a folder `fly`
/// creates with mode 0700).
pub fn threaded_config(dir: &std::path::Path) -> (Config, u16) {
    let mut cfg = sim_config();
    let port = UdpSocket::bind("127.0.0.1:0")
        .expect("probe")
        .local_addr()
        .expect("addr")
        .port();
    cfg.link.url = format!("udpin:127.0.0.1:{port}");
    cfg.log.dir = dir.join("logs");
    cfg.control.socket_path = dir.join("control").join("ctl.sock");
    (cfg, port)
}

/// The stand-in on its own thread, stepped at 100 Hz of wall time until `stop`, talking to the
/// stack on `port`; `each` runs after every step, `finish` makes the thread's result.
pub fn spawn_fake_px4<T: Send + 'static>(
    port: u16,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    mut each: impl FnMut(&FakePx4) + Send + 'static,
    finish: impl FnOnce(FakePx4) -> T + Send + 'static,
) -> std::thread::JoinHandle<T> {
    std::thread::spawn(move || {
        let mut px4 = FakePx4::new(
            format!("127.0.0.1:{port}").parse().expect("addr"),
            Vec3::zeros(),
        );
        let t0 = std::time::Instant::now();
        let mut k = 0u32;
        while !stop.load(std::sync::atomic::Ordering::Acquire) {
            k += 1;
            px4.step(0.01);
            each(&px4);
            let next = t0 + std::time::Duration::from_millis(10 * u64::from(k));
            if let Some(d) = next.checked_duration_since(std::time::Instant::now()) {
                std::thread::sleep(d);
            }
        }
        finish(px4)
    })
}

/// A stepped pair: the clock, the stack and the fake.
pub struct Rig {
    pub clock: SimClock,
    pub stack: realtime::stack::Stack,
    pub px4: FakePx4,
    pub dt_ns: u64,
}

impl Rig {
    pub fn new(cfg: &Config, opts: realtime::stack::StackOptions) -> Rig {
        let clock = SimClock::new(1_000_000_000);
        let stack = realtime::stack::Stack::new(cfg, std::sync::Arc::new(clock.clone()), opts)
            .expect("stack");
        let addr = stack.link_local_addr().expect("udp link");
        let peer: SocketAddr = format!("127.0.0.1:{}", addr.port()).parse().expect("addr");
        let dt_ns = stack.tick_period_ns();
        Rig {
            clock,
            stack,
            px4: FakePx4::new(peer, Vec3::zeros()),
            dt_ns,
        }
    }

    /// One lockstep period: the fake PX4 moves and reports, then the stack steps.
    pub fn step(&mut self) {
        self.clock.advance_ns(self.dt_ns);
        self.px4.step(self.dt_ns as f64 * 1e-9);
        self.stack.step();
    }

    /// The simulated clock's time, ns.
    pub fn clock_now(&self) -> u64 {
        use realtime::clock::Clock;
        self.clock.now_ns()
    }

    /// Steps until `pred` holds or `max_steps` pass; returns the steps taken.
    pub fn run_until(
        &mut self,
        max_steps: usize,
        mut pred: impl FnMut(&Rig) -> bool,
    ) -> Option<usize> {
        for i in 0..max_steps {
            if pred(self) {
                return Some(i);
            }
            self.step();
        }
        None
    }
}
