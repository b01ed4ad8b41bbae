//! `imagineuav fly`: the deployment file and its start-up checks, the arguments, the reference
//! from `--scenario` (anchored where the vehicle stands unless the file says `frame = "local"`),
//! the run, the summary and the exit status of [`realtime::summary::Outcome`].

use crate::{usage, workspace_path, FlyArgs, UsageError};
use anyhow::{bail, Result};

pub(crate) fn cmd_fly(a: FlyArgs) -> Result<u8> {
    use std::io::IsTerminal;
    let config = a.config;
    let cfg = usage(
        realtime::config::Config::load(&workspace_path(&config)).map_err(anyhow::Error::from),
    )?;
    // The checks `check-config` prints, before anything is opened.
    if let Some(e) = realtime::preflight::first_error(&realtime::preflight::checks(&cfg)) {
        return Err(UsageError(anyhow::anyhow!(
            "{}: {e} (imagineuav check-config {} lists every check)",
            config.display(),
            config.display()
        ))
        .into());
    }
    for (name, v) in [
        ("--wait-autopilot-s", a.wait_autopilot_s),
        ("--max-duration-s", a.max_duration_s),
    ] {
        if v.is_some_and(|s| !(s.is_finite() && s >= 0.0)) {
            return Err(UsageError(anyhow::anyhow!(
                "{name}: must be a finite number of seconds >= 0"
            ))
            .into());
        }
    }
    if a.scenario.is_none() && !cfg.inference.enabled {
        // Flying anyway would take off and hover at the take-off height with nothing to follow
        // (and `instruct` could not change that): refuse before anything is opened.
        return Err(UsageError(anyhow::anyhow!(
            "nothing to fly: no --scenario and [inference] enabled = false in {}; give a \
             scenario (e.g. --scenario scenarios/land_ahead.toml) or enable the inference worker",
            config.display()
        ))
        .into());
    }
    let mut opts = realtime::fly::FlyOptions {
        wait_autopilot_s: a.wait_autopilot_s,
        max_duration_s: a.max_duration_s,
        progress: a.progress || std::io::stdout().is_terminal(),
        link_url: a.link_url,
        on_signal: realtime::loop_core::StopAction::from_config(&cfg),
        ..realtime::fly::FlyOptions::default()
    };
    if let Some(f) = a.scenario {
        let s =
            usage(hil::scenario::Scenario::load(&workspace_path(&f)).map_err(anyhow::Error::from))?;
        let (poly, frame) = s.fly_reference().ok_or_else(|| {
            UsageError(anyhow::anyhow!(
                "scenario {}: only polyline imagination can be flown with --scenario",
                s.name
            ))
        })?;
        let frame = match frame {
            hil::scenario::ScenarioFrame::Local => realtime::reference::ReferenceFrame::Local,
            hil::scenario::ScenarioFrame::MissionStart => {
                realtime::reference::ReferenceFrame::MissionStart
            }
        };
        opts.references = Some(Box::new(
            realtime::fly::RecordedReferences::new(vec![(0.0, poly)]).in_frame(frame),
        ));
        opts.mission.takeoff_altitude_m = s.start.takeoff_alt_m;
    }
    let summary = realtime::fly::run(&cfg, opts)?;
    println!("{}", summary.report());
    if let Some(e) = &summary.log_error {
        bail!("the flight log failed during the flight: {e}");
    }
    let outcome = summary
        .outcome
        .unwrap_or(realtime::summary::Outcome::Completed);
    if outcome == realtime::summary::Outcome::Completed {
        println!("{}", outcome.describe());
    } else {
        eprintln!(
            "imagineuav: {} (exit {})",
            outcome.describe(),
            outcome.exit_code()
        );
    }
    Ok(outcome.exit_code())
}
