//! Writes the scale-test scenario of [`hil::world::field_scenario_toml`]: a 30 m flight through a
//! field of N obstacles (not committed: 10,000 obstacles are ~1 MB of TOML).
//!
//! `cargo run --release -p hil --example obstacle_field -- N FILE [--half-size M] [--seed S]
//! [--near-only]`, then `target/release/imagineuav sim --scenario FILE` (docs/suite.md,
//! "Large worlds").

use anyhow::{bail, Context, Result};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: obstacle_field N FILE [--half-size M (200)] [--seed S (1)] [--near-only]";
    let mut pos = Vec::new();
    let (mut half, mut seed, mut near) = (200.0f64, 1u64, false);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--half-size" => {
                let v = it.next().context(usage)?;
                half = v
                    .parse()
                    .with_context(|| format!("--half-size {v}: not a number"))?;
            }
            "--seed" => {
                let v = it.next().context(usage)?;
                seed = v
                    .parse()
                    .with_context(|| format!("--seed {v}: not an integer"))?;
            }
            "--near-only" => near = true,
            _ => pos.push(a.clone()),
        }
    }
    let [n, file] = pos.as_slice() else {
        bail!("{usage}");
    };
    let n: usize = n.parse().with_context(|| format!("N = {n}: not a count"))?;
    if !(half.is_finite() && half > 40.0) {
        bail!("--half-size {half}: must be a finite number > 40 m (the flight is 30 m)");
    }
    std::fs::write(file, hil::world::field_scenario_toml(n, half, seed, near))
        .with_context(|| format!("cannot write {file}"))?;
    Ok(())
}
