//! `imagineuav`: the ImagineUAV onboard stack's command line.
//!
//! Run `imagineuav --help` for the commands, `imagineuav <command> --help` for each.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[path = "imagineuav/fly_cmd.rs"]
mod fly_cmd;
use fly_cmd::cmd_fly;

#[derive(Parser)]
#[command(
    name = "imagineuav",
    version,
    about = "ImagineUAV onboard flight stack: fly PX4 in OFFBOARD from imagined reference paths",
    long_about = "ImagineUAV onboard flight stack.\n\n\
        An instruction-conditioned world model imagines the next seconds of flight, an action\n\
        extractor turns the imagined clip into a reference path, and a kinodynamic B-spline\n\
        planner turns that path into a collision-free, feasible trajectory that PX4 flies in\n\
        OFFBOARD mode over MAVLink.\n\n\
        Start here:  imagineuav sim            (a flight of the default scenario, no hardware)\n\
        Then:        imagineuav sim --suite scenarios --compare\n\
        On PX4 SITL: imagineuav fly --config configs/px4_sitl.toml\n\
        On a vehicle: imagineuav bench all     (latency figures of this computer)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Log filter (tracing syntax), e.g. `info`, `debug`, `realtime=debug`. Default: `info` for
    /// `fly` (the console says what the vehicle is doing), `warn` for the other commands.
    #[arg(long, global = true)]
    log: Option<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Fly scenarios against the built-in simulated PX4 over loopback MAVLink and write a report.
    /// Exits 1 when a scenario flown with the planner fails or one cannot be flown (with
    /// --no-planner alone: when any fails).
    ///
    /// With no arguments it flies the default scenario (scenarios/pass_unseen_sign.toml):
    /// take-off, follow the imagined path around an obstacle the camera never saw, land.
    Sim(SimArgs),
    /// Fly a real PX4 (SITL over UDP, or a flight controller over serial) with a deployment file.
    ///
    /// Waits for the autopilot's heartbeat (console: "waiting for the autopilot on <url>"),
    /// streams setpoints, switches PX4 to OFFBOARD, arms, takes off, follows the reference and
    /// lands; exits once PX4 has disarmed. The first Ctrl-C (SIGINT) or SIGTERM in the air lands
    /// where the vehicle is (`[failsafe] on_signal`, or `hold`) and keeps streaming until it has
    /// landed and disarmed; a second one exits at once. See docs/px4.md.
    ///
    /// Exit status: 0 mission completed and landed; 1 runtime error; 2 usage or config error
    /// (also: nothing to fly, no --scenario with inference off); 3 autopilot never found within
    /// --wait-autopilot-s; 4 autopilot lost in flight; 5 mission aborted (PX4 or the pilot left
    /// OFFBOARD, or PX4 refused the handshake); 6 stopped by a signal after a safe stop; 7
    /// stopped at once by a second signal; 8 --max-duration-s reached.
    Fly(FlyArgs),
    /// Check a deployment file as `fly` would: the schema (every key's type, unit and range;
    /// TOML errors with line and column), then every start-up check (link URL and ports, the
    /// signing key and its mode, the log and socket folders, the map's memory against its limit,
    /// models and frames when inference is enabled). Prints each value with its unit and each
    /// check; exits 1 when anything would stop `fly`.
    CheckConfig {
        /// The deployment file.
        config: PathBuf,
    },
    /// Replay a real PX4 ULog: its vehicle_local_position/vehicle_attitude become the state stream
    /// on a simulated clock; the planner and setpoint generation run against a reference built
    /// from the flown path ahead. Prints latencies and an output digest (same log -> same digest).
    ///
    /// Each log gets its own row: ok, partial (with --allow-truncated: replayed up to the byte
    /// offset where the read stopped) or FAILED with the reason; a failed log does not stop the
    /// others. A log with no vehicle_local_position sample fails, naming the topic.
    ///
    /// Exit status: 0 when every log replayed (ok or partial); 1 when one or more logs failed
    /// (every log's row is still printed); 2 for a command-line error.
    Replay {
        /// The .ulg files.
        #[arg(required = true)]
        logs: Vec<PathBuf>,
        /// Print one JSON object per log instead of the table: `path`, `status` (ok, partial,
        /// failed), `error` and `error_at_byte` when failed, the report's fields when it ran.
        #[arg(long)]
        json: bool,
        /// Write the deterministic output stream (setpoints, outcomes) next to each log name here.
        #[arg(long)]
        outputs: Option<PathBuf>,
        /// Replay the readable part of a truncated or corrupt log (the messages before the first
        /// one that cannot be read) and report the byte offset where it stopped, instead of
        /// failing the log.
        #[arg(long)]
        allow_truncated: bool,
    },
    /// Latency benchmarks of this computer: n, median, p99, p99.9 and unit of each figure.
    Bench {
        /// replan | esdf | link | loop | inference | all
        what: String,
        /// One JSON object instead of the table.
        #[arg(long)]
        json: bool,
        /// Samples per figure.
        #[arg(long, default_value_t = 2000)]
        n: usize,
        /// `loop` only: the planner loop sleeps until this long before each deadline and
        /// busy-waits the rest (`loop.spin_guard_us` of the deployment files; 0 = plain sleeps).
        #[arg(long, default_value_t = 300.0)]
        spin_guard_us: f64,
    },
    /// Send an instruction to a running stack (`fly`) over its control socket.
    ///
    /// The socket is `--socket`, else `[control].socket_path` of `--config`, else the default
    /// private path `fly` uses ($XDG_RUNTIME_DIR/imagineuav/control.sock, else
    /// /run/imagineuav/control.sock for root, else /tmp/imagineuav-<uid>/control.sock). The
    /// server must run as us or as root (checked with SO_PEERCRED before anything is sent).
    Instruct {
        /// The instruction, e.g. "fly through the corridor and rise above the shelf".
        text: String,
        #[command(flatten)]
        target: SocketArgs,
    },
    /// Ask a running stack for its status, or to hold or land.
    ///
    /// The socket is chosen as for `instruct`: `--socket`, else the `--config` file's, else the
    /// default private path; a server of another user is refused.
    Control {
        /// status | hold | land
        request: String,
        #[command(flatten)]
        target: SocketArgs,
    },
    /// The fault-injection flight suite on the simulated PX4: link cut, odometry dropout, pilot
    /// takeover, inference stall, NaN/garbage polylines, infeasible reference, hung loop, CPU hog,
    /// telemetry clock jumps. Prints fault, reaction time and outcome; fails if any case fails.
    Faults {
        /// Write each case's ULog flight log into this folder (and check it with pyulog).
        #[arg(long, default_value = "reports/faults")]
        logs: PathBuf,
    },
    /// Compare the simulated PX4 with the real PX4 SITL response data
    /// (`../shared/data/px4_response`): step delays, rise times, yaw step, take-off, circle lag.
    Px4Response {
        /// The px4_response folder.
        #[arg(long, default_value = "../shared/data/px4_response")]
        data: PathBuf,
    },
}

/// Which control socket a client talks to.
#[derive(clap::Args)]
struct SocketArgs {
    /// The deployment file `fly` runs with: its `[control].socket_path` (or that key's default).
    #[arg(long, conflicts_with = "socket")]
    config: Option<PathBuf>,
    /// The control socket itself.
    #[arg(long)]
    socket: Option<PathBuf>,
}

impl SocketArgs {
    /// `--socket`, else the `--config` file's socket, else the default `fly` uses without one.
    fn resolve(self) -> Result<PathBuf> {
        if let Some(s) = self.socket {
            return Ok(s);
        }
        match self.config {
            Some(c) => Ok(realtime::config::Config::load(&workspace_path(&c))?
                .control
                .socket_path),
            None => Ok(realtime::control::default_socket_path()),
        }
    }
}

#[derive(clap::Args)]
struct SimArgs {
    /// One scenario file.
    #[arg(long, conflicts_with = "suite")]
    scenario: Option<PathBuf>,
    /// A folder of scenario files (*.toml), flown one after another.
    #[arg(long, conflicts_with = "uavflow")]
    suite: Option<PathBuf>,
    /// The UAV-Flow-Sim reference paths (e.g. ../shared/data/uavflow, read in place): each path
    /// flown as the imagined polyline in free space and with a pole across it.
    #[arg(long, conflicts_with = "scenario")]
    uavflow: Option<PathBuf>,
    /// With --uavflow: at most this many tasks per category.
    #[arg(long, default_value_t = usize::MAX)]
    per_category: usize,
    /// Execute the reference waypoints directly, without the planner (the paper's ablation).
    #[arg(long)]
    no_planner: bool,
    /// Fly every scenario twice, with and without the planner, and print both tables.
    #[arg(long, conflicts_with = "no_planner")]
    compare: bool,
    /// Report folder (default: reports/sim-<scenario or suite>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Deployment file.
    #[arg(long, default_value = "configs/sim.toml")]
    config: PathBuf,
    /// Seed of the simulated sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the results as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Talk to the simulated PX4 over a pty pair (the serial path, via socat) instead of UDP.
    #[arg(long)]
    pty: bool,
}

#[derive(clap::Args)]
struct FlyArgs {
    /// Deployment file, e.g. configs/px4_sitl.toml or configs/orin_nx.toml.
    #[arg(long)]
    config: PathBuf,
    /// A scenario file whose imagined polyline is the reference, placed relative to the
    /// vehicle's pose at mission start (unless the file says `frame = "local"`); otherwise the
    /// reference comes from inference and the control socket's `instruct`.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Give up (exit 3) when no autopilot heartbeat arrived within this long, s. Default: wait.
    #[arg(long, value_name = "S")]
    wait_autopilot_s: Option<f64>,
    /// Stop (exit 8) after this long, s, whatever the mission is doing (tests, bench flights).
    #[arg(long, value_name = "S")]
    max_duration_s: Option<f64>,
    /// Print a one-line status every second (default when stdout is a terminal).
    #[arg(long)]
    progress: bool,
    /// Replace `[link].url` (e.g. `udpin:127.0.0.1:14541` for a second SITL instance).
    #[arg(long, value_name = "URL")]
    link_url: Option<String>,
}

/// An error of the user's input (config, scenario, arguments): exit status 2.
#[derive(Debug)]
struct UsageError(anyhow::Error);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", error_line(&self.0))
    }
}

impl std::error::Error for UsageError {}

fn usage<T>(r: Result<T>) -> Result<T> {
    r.map_err(|e| UsageError(e).into())
}

fn workspace_path(p: &std::path::Path) -> PathBuf {
    // relative inputs also resolve below the home (IMAGINEUAV_HOME, a checkout, an install);
    // when neither exists, say where we looked and let the open that follows name the file
    realtime::paths::input(p).unwrap_or_else(|e| {
        eprintln!("imagineuav: {e}");
        p.to_path_buf()
    })
}

fn cmd_sim(a: SimArgs) -> Result<()> {
    use hil::scenario::{load_suite, Scenario};
    use hil::sim::{run_scenario, SimOptions};
    let (label, scenarios) = if let Some(dir) = &a.uavflow {
        let dir = workspace_path(dir);
        let (tasks, skipped) = hil::uavflow::load_tasks(&dir).map_err(|e| anyhow::anyhow!(e))?;
        eprintln!(
            "uavflow: {} tasks with translation, {} skipped (Turn/Rotate or no translation)",
            tasks.len(),
            skipped.len()
        );
        let mut per_cat = std::collections::BTreeMap::new();
        let mut list = Vec::new();
        for t in &tasks {
            let n = per_cat.entry(t.category).or_insert(0usize);
            if *n >= a.per_category {
                continue;
            }
            *n += 1;
            list.push(hil::uavflow::scenario_of(t, false));
            if let Some(p) = hil::uavflow::pole_scenario_of(t) {
                list.push(p);
            }
        }
        ("uavflow".to_string(), list)
    } else if let Some(dir) = &a.suite {
        let dir = workspace_path(dir);
        let label = dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| "suite".into());
        (
            label,
            load_suite(&dir)?
                .into_iter()
                .map(|(_, s)| s)
                .collect::<Vec<_>>(),
        )
    } else {
        let file = a
            .scenario
            .clone()
            .unwrap_or_else(|| hil::scenario::builtin_suite_dir().join("pass_unseen_sign.toml"));
        let s = Scenario::load(&workspace_path(&file))?;
        (s.name.clone(), vec![s])
    };
    let out_dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("reports").join(format!("sim-{label}")));
    let modes: Vec<bool> = if a.compare {
        vec![false, true]
    } else {
        vec![a.no_planner]
    };
    let mut all = Vec::new();
    let mut errors = 0usize;
    for no_planner in modes {
        let opts = SimOptions {
            config_path: workspace_path(&a.config),
            no_planner,
            seed: a.seed,
            transport: if a.pty {
                hil::sim::SimTransport::Pty
            } else {
                hil::sim::SimTransport::Udp
            },
            ..SimOptions::default()
        };
        for (i, s) in scenarios.iter().enumerate() {
            if scenarios.len() > 1 && !a.json {
                eprint!(
                    "\r[{:>3}/{}] {:<32} {}",
                    i + 1,
                    scenarios.len(),
                    s.name,
                    if no_planner { "(no planner)" } else { "" }
                );
            }
            let dir = out_dir.join(if no_planner {
                format!("{}-no-planner", s.name)
            } else {
                s.name.clone()
            });
            let run_opts = SimOptions {
                flight_log: (scenarios.len() <= 64).then(|| dir.join("flight.ulg")),
                ..opts.clone()
            };
            let (result, trace) = match run_scenario(s, &run_opts) {
                Ok(r) => r,
                // one bad scenario of a batch is reported and the batch goes on
                Err(e) if scenarios.len() > 1 => {
                    eprintln!("\nimagineuav: scenario {} not flown: {e}", s.name);
                    errors += 1;
                    continue;
                }
                Err(e) => return Err(e).with_context(|| format!("scenario {}", s.name)),
            };
            if scenarios.len() <= 64 {
                hil::report::write_scenario_report(&dir, s, &result, &trace)
                    .with_context(|| format!("writing the report into {}", dir.display()))?;
            }
            all.push(result);
        }
        if scenarios.len() > 1 && !a.json {
            eprintln!();
        }
    }
    hil::report::write_summary(&out_dir, &all)
        .with_context(|| format!("writing {}", out_dir.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        print!("{}", hil::report::results_table(&all));
        if errors > 0 {
            println!("{errors} scenario(s) could not be flown (see above)");
        }
        println!("report: {}", out_dir.display());
    }
    // Exit 1 when a scenario could not be flown or failed with the planner; the ablation's
    // failures (--compare) are its result, not an error. --no-planner alone: any failure.
    let failed = all
        .iter()
        .filter(|r| !r.success && (r.planner || a.no_planner))
        .count();
    if errors > 0 || failed > 0 {
        bail!("{failed} scenario(s) failed and {errors} could not be flown");
    }
    Ok(())
}

fn cmd_check_config(path: PathBuf) -> Result<()> {
    use std::io::Write;
    let path = workspace_path(&path);
    // Schema errors name the key, the value, the unit and the range; TOML errors the line.
    let cfg = realtime::config::Config::load(&path)?;
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let findings = realtime::preflight::checks(&cfg);
    let errors = findings.iter().filter(|f| !f.ok).count();
    let mut out = format!(
        "{}: deployment \"{}\"\nvalues (as written; absent keys take their defaults):\n",
        path.display(),
        cfg.deployment.name
    );
    for line in realtime::preflight::values(&text) {
        out.push_str(&line);
        out.push('\n');
    }
    out.push_str("start-up checks (the same ones `fly` runs before it opens anything):\n");
    for f in &findings {
        out.push_str(&format!(
            "  {:<5} {}: {}\n",
            if f.ok { "ok" } else { "ERROR" },
            f.subject,
            f.text
        ));
    }
    if errors == 0 {
        out.push_str(&format!("{}: valid\n", path.display()));
    }
    // A closed pipe (`check-config F | head -1`) is not an error of the check.
    let mut so = std::io::stdout().lock();
    match so.write_all(out.as_bytes()).and_then(|()| so.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
        r => r.context("writing to stdout")?,
    }
    if errors > 0 {
        bail!(
            "{}: {errors} start-up check(s) failed; the first: {}",
            path.display(),
            realtime::preflight::first_error(&findings).unwrap_or_default()
        );
    }
    Ok(())
}

/// Replays every log, one result row each; fails (exit 1) after the rows when any log failed.
fn cmd_replay(
    logs: Vec<PathBuf>,
    json: bool,
    outputs: Option<PathBuf>,
    allow_truncated: bool,
) -> Result<()> {
    use hil::replay::{LogResult, LogStatus, ReplayError, ReplayOptions};
    let opts = ReplayOptions {
        read: realtime::ulog::read::ReadOptions {
            keep_partial: allow_truncated,
        },
        ..ReplayOptions::default()
    };
    let mut results = Vec::new();
    for log in &logs {
        let run = hil::replay::run(log, opts);
        // Past the file header (offset 0), the messages before the bad one can be replayed.
        let hint = !allow_truncated
            && matches!(&run, Err(ReplayError::Log { source, .. })
                if source.offset().is_some_and(|o| o > 0));
        let mut res = LogResult::new(log, run);
        if hint {
            if let Some(e) = res.error.as_mut() {
                e.push_str(" (--allow-truncated replays the messages before it)");
            }
        }
        if let (Some(dir), Some(r)) = (&outputs, &res.report) {
            let name = log
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "log".into());
            let path = dir.join(format!("{name}.replay.csv"));
            let written = std::fs::create_dir_all(dir).and_then(|()| r.write_outputs(&path));
            if let Err(e) = written {
                res = LogResult::failed(
                    res.path,
                    None,
                    format!("writing the outputs to {}: {e}", path.display()),
                );
            }
        }
        if json {
            println!("{}", serde_json::to_string(&res)?);
        }
        results.push(res);
    }
    if !json {
        print!("{}", hil::replay::format_results(&results));
    }
    let failed = results
        .iter()
        .filter(|r| r.status == LogStatus::Failed)
        .count();
    if failed > 0 {
        bail!(
            "replay: {failed} of {} log(s) failed (see their rows)",
            results.len()
        );
    }
    Ok(())
}

fn cmd_bench(what: &str, json: bool, n: usize, spin_guard_us: f64) -> Result<()> {
    use hil::bench;
    let n = n.max(10);
    let all = what == "all";
    let mut figures = Vec::new();
    let mut ran = false;
    let mut run_one = |name: &str,
                       f: &dyn Fn() -> std::result::Result<Vec<hil::figures::Figure>, String>|
     -> Result<()> {
        if all || what == name {
            ran = true;
            if !json {
                eprintln!("bench {name} ...");
            }
            figures.extend(f().map_err(|e| anyhow::anyhow!("bench {name}: {e}"))?);
        }
        Ok(())
    };
    run_one("replan", &|| bench::bench_replan(n))?;
    run_one("esdf", &|| bench::bench_esdf(n / 10))?;
    run_one("link", &|| bench::bench_link(n))?;
    run_one("loop", &|| bench::bench_loop(n, spin_guard_us))?;
    run_one("inference", &|| bench::bench_inference(n / 100))?;
    if !ran {
        bail!(
            "unknown bench `{what}`; choose one of: {}",
            bench::WHAT.join(", ")
        );
    }
    if json {
        println!("{}", hil::figures::json(what, &figures));
    } else {
        println!("machine: {}", hil::figures::machine_description());
        print!("{}", hil::figures::table(&figures));
    }
    Ok(())
}

fn cmd_control(request: realtime::control::Request, target: SocketArgs) -> Result<()> {
    let socket = target.resolve()?;
    // The error names the socket path already.
    let r = realtime::control::client_request(&socket, &request)?;
    println!("{}", serde_json::to_string_pretty(&r)?);
    if !r.ok {
        bail!("refused: {}", r.error.unwrap_or_default());
    }
    Ok(())
}

fn cmd_px4_response(data: PathBuf) -> Result<()> {
    use hil::px4sim::response::{
        comparison, comparison_markdown, replay_into_sim, response_figures,
    };
    use hil::px4sim::response_data::load_px4_response;
    let data_dir = workspace_path(&data);
    let d =
        load_px4_response(&data_dir).with_context(|| format!("reading {}", data_dir.display()))?;
    let real = response_figures(&d.real, &d.setpoints)?;
    let mut cfg = hil::px4sim::SimPx4Config::default();
    cfg.vehicle.noise = hil::px4sim::NoiseConfig::none();
    let trace = replay_into_sim(&d, cfg, 77.0);
    let sim = response_figures(&trace, &d.setpoints)?;
    print!("{}", comparison_markdown(&comparison(&real, &sim)));
    Ok(())
}

fn run(cli: Cli) -> Result<u8> {
    use realtime::control::Request;
    let done: Result<()> = match cli.command {
        Command::Sim(a) => cmd_sim(a),
        Command::Fly(a) => return cmd_fly(a),
        Command::CheckConfig { config } => cmd_check_config(config),
        Command::Replay {
            logs,
            json,
            outputs,
            allow_truncated,
        } => cmd_replay(logs, json, outputs, allow_truncated),
        Command::Bench {
            what,
            json,
            n,
            spin_guard_us,
        } => cmd_bench(&what, json, n, spin_guard_us),
        Command::Instruct { text, target } => cmd_control(Request::Instruct { text }, target),
        Command::Control { request, target } => {
            let r = match request.as_str() {
                "status" => Request::Status,
                "hold" => Request::Hold,
                "land" => Request::Land,
                other => bail!("unknown control request `{other}`; choose status, hold or land"),
            };
            cmd_control(r, target)
        }
        Command::Px4Response { data } => cmd_px4_response(data),
        Command::Faults { logs } => {
            let py = realtime::paths::python().inspect_err(|e| eprintln!("faults: {e}"));
            let opts = hil::faults::FaultOptions {
                log_dir: Some(logs),
                python: py.ok(),
                ..hil::faults::FaultOptions::default()
            };
            let results = hil::faults::run_fault_suite(&opts);
            print!("{}", hil::faults::fault_table(&results));
            let mut failed = results.iter().filter(|r| !r.passed).count();
            let mut total = results.len();
            // the process-level cases: this very binary as `fly`, against the simulated PX4
            let exe = std::env::current_exe().context("the path of this imagineuav")?;
            // two at a time: each case mostly waits on wall-clock events (boot, take-off,
            // timeouts), on its own ports and folder
            let fly = hil::faults::fly_process::run_fly_cases(&exe, 2);
            print!("{}", hil::faults::fly_case_table(&fly));
            failed += fly.iter().filter(|r| !r.passed).count();
            total += fly.len();
            if failed > 0 {
                bail!("{failed} of {total} fault cases failed");
            }
            Ok(())
        }
    };
    done.map(|()| 0)
}

/// The error and its causes on one line, each cause once: error types that already print their
/// source (`"...: {0}"`) would otherwise repeat it for every level of the chain.
fn error_line(e: &anyhow::Error) -> String {
    let mut line = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !line.contains(&c) {
            line.push_str(": ");
            line.push_str(&c);
        }
    }
    line
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let default_log = if matches!(cli.command, Command::Fly(_)) {
        "info"
    } else {
        "warn"
    };
    let filter = tracing_subscriber::EnvFilter::try_new(cli.log.as_deref().unwrap_or(default_log))
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    match run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("imagineuav: error: {}", error_line(&e));
            if e.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
