//! Several seeds of one learner as parallel processes (`eddy-train sweep`).
//!
//! Each seed runs `eddy-train train ... --out OUT/seed_S` (or `--resume OUT/seed_S` when that
//! directory already holds a run, so a sweep that was stopped continues), with its output in
//! `OUT/seed_S.log`; at most `jobs` run at once.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};

use crate::train::{Algo, config_path};

/// Parses `0..5` (5 excluded), `0..=4`, `1,3,7` or `3`.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let number = |s: &str| s.trim().parse::<u64>().with_context(|| format!("seeds {text:?}: {s:?} is not a number"));
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..=") {
        (number(a)?..=number(b)?).collect()
    } else if let Some((a, b)) = text.split_once("..") {
        (number(a)?..number(b)?).collect()
    } else {
        text.split(',').map(number).collect::<Result<_>>()?
    };
    if seeds.is_empty() {
        bail!("seeds {text:?}: the range is empty");
    }
    Ok(seeds)
}

/// What to sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The learner.
    pub algo: Algo,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Processes at once.
    pub jobs: usize,
    /// Parent directory of the runs.
    pub out: PathBuf,
    /// Further `train` arguments (for example `--steps 3000000 --target-rule authors`).
    pub train_args: Vec<String>,
}

fn spawn(exe: &Path, sweep: &Sweep, seed: u64) -> Result<Child> {
    let dir = sweep.out.join(format!("seed_{seed}"));
    let log = sweep.out.join(format!("seed_{seed}.log"));
    // Appended to, never truncated: a resumed seed keeps the log of its earlier sessions.
    let log_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("train");
    if config_path(&dir).exists() {
        cmd.arg("--resume").arg(&dir);
    } else {
        let algo = match sweep.algo {
            Algo::Iqn => "iqn",
            Algo::Dqn => "dqn",
        };
        cmd.args(["--algo", algo, "--seed", &seed.to_string()]).arg("--out").arg(&dir).args(&sweep.train_args);
    }
    cmd.stdin(Stdio::null()).stdout(log_file.try_clone()?).stderr(log_file);
    cmd.spawn().with_context(|| format!("cannot start {}", exe.display()))
}

/// Runs the sweep with `exe` (this program); fails if any seed failed, naming them.
pub fn run(exe: &Path, sweep: &Sweep) -> Result<()> {
    std::fs::create_dir_all(&sweep.out).with_context(|| format!("cannot create {}", sweep.out.display()))?;
    let mut queue: Vec<u64> = sweep.seeds.iter().rev().copied().collect();
    let mut running: Vec<(u64, Child)> = Vec::new();
    let mut failed = Vec::new();
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < sweep.jobs.max(1) {
            let Some(seed) = queue.pop() else { break };
            eprintln!("seed {seed}: started (log {})", sweep.out.join(format!("seed_{seed}.log")).display());
            running.push((seed, spawn(exe, sweep, seed)?));
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut still = Vec::new();
        for (seed, mut child) in running {
            match child.try_wait()? {
                Some(status) => {
                    eprintln!("seed {seed}: {status}");
                    if !status.success() {
                        failed.push(seed);
                    }
                }
                None => still.push((seed, child)),
            }
        }
        running = still;
    }
    if !failed.is_empty() {
        bail!("seeds {failed:?} failed (see their logs in {})", sweep.out.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_syntax() {
        assert_eq!(parse_seeds("0..5").unwrap(), vec![0, 1, 2, 3, 4]);
        assert_eq!(parse_seeds("2..=3").unwrap(), vec![2, 3]);
        assert_eq!(parse_seeds("1,3, 7").unwrap(), vec![1, 3, 7]);
        assert!(parse_seeds("5..5").is_err());
        assert!(parse_seeds("a").is_err());
    }
}
