//! Several seeds of one learner as parallel processes (`eddy-train sweep`).
//!
//! Each seed runs `eddy-train train ... --out OUT/seed_S` (or `--resume OUT/seed_S` when that
//! directory already holds a run, so a sweep that was stopped continues), with its output in
//! `OUT/seed_S.log`; at most `jobs` run at once. With configurations (`--variant NAME=ARGS`),
//! every (configuration, seed) pair runs, in `OUT/NAME/seed_S`. The same tasks as a Slurm
//! array or a Kubernetes Indexed Job: [`crate::sweep_cluster`].

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};

use crate::config::{Algo, config_path};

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
    /// Configurations: a name and its `train` arguments (empty: one unnamed configuration).
    pub variants: Vec<(String, Vec<String>)>,
    /// Further `train` arguments (for example `--steps 3000000 --target-rule authors`).
    pub train_args: Vec<String>,
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Task {
    /// Seed.
    pub seed: u64,
    /// Run directory.
    pub dir: PathBuf,
    /// The `train` arguments of a new run, after `--algo A --seed S --out DIR`.
    pub args: Vec<String>,
}

/// Parses `--variant NAME=ARGS` (ARGS: `train` arguments separated by spaces, no quoting).
pub fn parse_variant(text: &str) -> Result<(String, Vec<String>)> {
    let Some((name, args)) = text.split_once('=') else {
        bail!("--variant {text:?}: give NAME=ARGS, e.g. authors='--target-rule authors'");
    };
    let name = name.trim();
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) || name.starts_with('.')
    {
        bail!("--variant {text:?}: the name {name:?} becomes a directory: letters, digits, '-', '_', '.'");
    }
    if args.contains(['\'', '"', '\\']) {
        bail!("--variant {text:?}: the arguments are split at spaces, quotes are not understood");
    }
    Ok((name.to_owned(), args.split_whitespace().map(str::to_owned).collect()))
}

impl Sweep {
    /// The runs, configuration by configuration, seed by seed (a Slurm array's index order).
    pub fn tasks(&self) -> Vec<Task> {
        let plain = [(String::new(), Vec::new())];
        let variants: &[(String, Vec<String>)] = if self.variants.is_empty() { &plain } else { &self.variants };
        let mut tasks = Vec::new();
        for (name, args) in variants {
            for &seed in &self.seeds {
                let parent = if name.is_empty() { self.out.clone() } else { self.out.join(name) };
                let args = args.iter().chain(&self.train_args).cloned().collect();
                tasks.push(Task { seed, dir: parent.join(format!("seed_{seed}")), args });
            }
        }
        tasks
    }

    /// The learner's name as `--algo` takes it.
    pub fn algo_name(&self) -> &'static str {
        match self.algo {
            Algo::Iqn => "iqn",
            Algo::Dqn => "dqn",
            Algo::MultiIqn => "multi-iqn",
            Algo::MultiDqn => "multi-dqn",
        }
    }

    /// The `train` command line of a new run of `task`.
    pub fn new_run_args(&self, task: &Task) -> Vec<String> {
        let head = ["--algo", self.algo_name(), "--seed", &task.seed.to_string(), "--out"].map(str::to_owned);
        head.into_iter().chain([task.dir.display().to_string()]).chain(task.args.iter().cloned()).collect()
    }
}

fn spawn(exe: &Path, sweep: &Sweep, task: &Task) -> Result<Child> {
    let dir = &task.dir;
    let log = dir.with_extension("log");
    if let Some(parent) = dir.parent() {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    // Appended to, never truncated: a resumed seed keeps the log of its earlier sessions.
    let log_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    let mut cmd = Command::new(exe);
    cmd.arg("train");
    if config_path(dir).exists() {
        cmd.arg("--resume").arg(dir);
    } else {
        cmd.args(sweep.new_run_args(task));
    }
    cmd.stdin(Stdio::null()).stdout(log_file.try_clone()?).stderr(log_file);
    cmd.spawn().with_context(|| format!("cannot start {}", exe.display()))
}

/// Runs the sweep with `exe` (this program); fails if any seed failed, naming them.
pub fn run(exe: &Path, sweep: &Sweep) -> Result<()> {
    std::fs::create_dir_all(&sweep.out).with_context(|| format!("cannot create {}", sweep.out.display()))?;
    let mut queue: Vec<Task> = sweep.tasks().into_iter().rev().collect();
    let mut running: Vec<(String, Child)> = Vec::new();
    let mut failed = Vec::new();
    while !queue.is_empty() || !running.is_empty() {
        while running.len() < sweep.jobs.max(1) {
            let Some(task) = queue.pop() else { break };
            let name = task.dir.display().to_string();
            eprintln!("{name}: started (log {})", task.dir.with_extension("log").display());
            running.push((name, spawn(exe, sweep, &task)?));
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut still = Vec::new();
        for (name, mut child) in running {
            match child.try_wait()? {
                Some(status) => {
                    eprintln!("{name}: {status}");
                    if !status.success() {
                        failed.push(name);
                    }
                }
                None => still.push((name, child)),
            }
        }
        running = still;
    }
    if !failed.is_empty() {
        bail!("runs {failed:?} failed (see their .log files)");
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

    #[test]
    fn tasks_cover_every_configuration_and_seed() {
        let mut sweep = Sweep {
            algo: Algo::Dqn,
            seeds: vec![3, 4],
            jobs: 1,
            out: PathBuf::from("out"),
            variants: Vec::new(),
            train_args: vec!["--steps".into(), "9".into()],
        };
        let dirs = |s: &Sweep| s.tasks().iter().map(|t| t.dir.display().to_string()).collect::<Vec<_>>();
        assert_eq!(dirs(&sweep), ["out/seed_3", "out/seed_4"]);
        sweep.variants = vec![parse_variant("a=--target-update 5").unwrap(), parse_variant("b=").unwrap()];
        assert_eq!(dirs(&sweep), ["out/a/seed_3", "out/a/seed_4", "out/b/seed_3", "out/b/seed_4"]);
        let tasks = sweep.tasks();
        assert_eq!(
            sweep.new_run_args(&tasks[1]).join(" "),
            "--algo dqn --seed 4 --out out/a/seed_4 --target-update 5 --steps 9"
        );
        assert_eq!(tasks[2].args, ["--steps", "9"]);
        for bad in ["noequals", "=x", "../up=x", "q=--eval-config 'a b'"] {
            assert!(parse_variant(bad).is_err(), "{bad}");
        }
    }
}
