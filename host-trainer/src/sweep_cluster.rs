//! A sweep as an array job (`eddy-train sweep --slurm FILE` / `--kubernetes FILE`): one
//! (configuration, seed) run per array index, in the order of [`Sweep::tasks`]. A task whose
//! run directory already holds a run continues it with `train --resume` (Slurm requeues a
//! preempted or failed task with `--requeue`; a Kubernetes index is retried up to
//! `backoffLimitPerIndex` times), so a killed task loses at most the steps since its last
//! checkpoint and ends with the bits of an uninterrupted run (the checkpoint holds the whole
//! state: networks, Adam, replay buffer, every generator; `tests/training.rs`,
//! `scripts/slurm-test.sh`). The job text is `eddy_jobs`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use eddy_jobs::args::{KUBERNETES_RETRIES_PER_INDEX, SchedulerArgs};
use eddy_jobs::{kubernetes_manifest, shell_quote, shell_words};

use crate::sweep::Sweep;

/// The task of every index: `case` picks the seed, run directory and new-run arguments; then
/// resume or start.
fn task(sweep: &Sweep, exe: &str) -> String {
    let mut out = String::from("case \"$i\" in\n");
    for (index, task) in sweep.tasks().iter().enumerate() {
        let words = [task.seed.to_string(), task.dir.display().to_string()];
        let _ =
            writeln!(out, "  {index}) set -- {} ;;", shell_words(&words.iter().chain(&task.args).collect::<Vec<_>>()));
    }
    let _ = write!(
        out,
        "  *) echo \"no run for index $i\" >&2; exit 2 ;;\n\
         esac\n\
         seed=$1; dir=$2; shift 2\n\
         mkdir -p \"$(dirname \"$dir\")\"\n\
         if [ -e \"$dir/config.json\" ]; then\n  \
           echo \"$dir holds a run: resuming it\"\n  \
           exec {exe} train --resume \"$dir\"\n\
         fi\n\
         exec {exe} train --algo {algo} --seed \"$seed\" --out \"$dir\" \"$@\"\n",
        algo = sweep.algo_name(),
    );
    out
}

fn header(sweep: &Sweep, what: &str) -> Vec<String> {
    let tasks = sweep.tasks();
    let mut lines = vec![format!(
        "eddy-train sweep, {} runs of {} ({} seeds x {} configurations) as {what} (written by `eddy-train sweep`).",
        tasks.len(),
        sweep.algo_name(),
        sweep.seeds.len(),
        sweep.variants.len().max(1),
    )];
    lines.push(format!("Runs: {}/[NAME/]seed_S; a task whose directory holds a run resumes it.", sweep.out.display()));
    if !sweep.train_args.is_empty() {
        lines.push(format!("Common train arguments: {}", shell_words(&sweep.train_args)));
    }
    for (name, args) in &sweep.variants {
        lines.push(format!("Configuration {name}: {}", shell_words(args)));
    }
    lines
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Writes the Slurm script and/or Kubernetes manifest of `sweep`; `exe` is this program.
pub fn write(exe: &Path, sweep: &Sweep, options: &SchedulerArgs) -> Result<()> {
    let tasks = sweep.tasks().len();
    if let Some(path) = &options.slurm {
        let exe = options.slurm_exe(exe);
        std::fs::create_dir_all(&sweep.out).with_context(|| format!("cannot create {}", sweep.out.display()))?;
        let chdir = std::env::current_dir().context("the current directory")?.display().to_string();
        let mut header = header(sweep, "a Slurm array job");
        header.push(format!(
            "Submit: sbatch {}; logs: {}/slurm-JOB_INDEX.out",
            shell_quote(&path.display().to_string()),
            sweep.out.display()
        ));
        header
            .push("A requeued task (preemption, node failure, scontrol requeue) continues from its checkpoint.".into());
        let job = options.array_job(tasks, header, task(sweep, &exe));
        let slurm = options.slurm_options(chdir, sweep.out.display().to_string());
        write_file(path, &eddy_jobs::slurm_script(&job, &slurm))?;
        eprintln!("wrote {} ({tasks} array tasks): sbatch it", path.display());
    }
    if let Some(path) = &options.kubernetes {
        let exe = options.kubernetes_exe("eddy-train");
        let mut header = header(sweep, "a Kubernetes Indexed Job");
        header.push(format!("Paths are relative to the claim {} mounted at {}.", options.claim, options.mount));
        header.push(format!(
            "Apply: kubectl apply -f {}; a failed index is retried ({KUBERNETES_RETRIES_PER_INDEX} times) and resumes.",
            path.display()
        ));
        let job = options.array_job(tasks, header, task(sweep, &exe));
        write_file(path, &kubernetes_manifest(&job, &options.kubernetes_options()))?;
        eprintln!("wrote {} ({tasks} indices): kubectl apply -f it", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Algo;
    use crate::sweep::parse_variant;

    /// The script's task with a stand-in for eddy-train that prints its arguments.
    #[test]
    fn each_index_starts_or_resumes_its_run() {
        let root = std::env::temp_dir().join(format!("eddy-sweep-cluster-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let sweep = Sweep {
            algo: Algo::Iqn,
            seeds: vec![0, 7],
            jobs: 1,
            out: root.join("out"),
            variants: vec![parse_variant("fast=--steps 100").unwrap(), parse_variant("slow=--steps 200").unwrap()],
            train_args: vec!["--eval-tiny".into(), "3".into()],
        };
        let script = format!("i=$1\n{}", task(&sweep, "echo"));
        let run = |i: usize| {
            let out =
                std::process::Command::new("sh").arg("-c").arg(&script).arg("sh").arg(i.to_string()).output().unwrap();
            (out.status.success(), String::from_utf8(out.stdout).unwrap())
        };
        let out = root.join("out").display().to_string();
        assert_eq!(
            run(1),
            (true, format!("train --algo iqn --seed 7 --out {out}/fast/seed_7 --steps 100 --eval-tiny 3\n"))
        );
        assert_eq!(run(2).1, format!("train --algo iqn --seed 0 --out {out}/slow/seed_0 --steps 200 --eval-tiny 3\n"));
        std::fs::write(root.join("out/slow/seed_0/config.json"), "{}").unwrap_or_else(|_| {
            std::fs::create_dir_all(root.join("out/slow/seed_0")).unwrap();
            std::fs::write(root.join("out/slow/seed_0/config.json"), "{}").unwrap();
        });
        assert!(run(2).1.ends_with(&format!("train --resume {out}/slow/seed_0\n")), "{}", run(2).1);
        assert!(!run(4).0);
        std::fs::remove_dir_all(&root).ok();
    }
}
