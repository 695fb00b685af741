//! A sweep as an array job (`eddy-train sweep --slurm FILE` / `--kubernetes FILE`): one
//! (configuration, seed) run per array index, in the order of [`Sweep::tasks`]. A task whose
//! run directory already holds a run continues it with `train --resume` (Slurm requeues a
//! preempted or failed task with `--requeue`; a Kubernetes index is retried up to
//! `backoffLimitPerIndex` times), so a killed task loses at most the steps since its last
//! checkpoint and ends with the bits of an uninterrupted run (the checkpoint holds the whole
//! state: networks, Adam, replay buffer, every generator; `tests/training.rs`,
//! `scripts/slurm-test.sh`). The job text is `eddy_jobs`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use eddy_jobs::{ArrayJob, KubernetesOptions, SlurmOptions, kubernetes_manifest, shell_quote, shell_words};

use crate::sweep::Sweep;

/// Where and how the array job runs.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ClusterOptions {
    /// Write a Slurm batch script (one array task per configuration and seed) instead of
    /// running the sweep here; sbatch it.
    #[arg(long, value_name = "FILE")]
    pub slurm: Option<PathBuf>,
    /// Write a Kubernetes Indexed Job manifest instead of running here (needs --image).
    #[arg(long, value_name = "FILE", requires = "image")]
    pub kubernetes: Option<PathBuf>,
    /// CPUs per task.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// A further `#SBATCH` option, e.g. `--sbatch=--partition=cpu --sbatch=--time=2-00:00:00`.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Slurm: at most this many tasks at once.
    #[arg(long)]
    pub max_running: Option<usize>,
    /// The eddy-train the tasks run (default: this one's absolute path; on Kubernetes
    /// `eddy-train` from the image's PATH).
    #[arg(long)]
    pub exe: Option<String>,
    /// Job name.
    #[arg(long, default_value = "eddy-sweep")]
    pub job_name: String,
    /// Kubernetes: the container image with eddy-train.
    #[arg(long)]
    pub image: Option<String>,
    /// Kubernetes: the PersistentVolumeClaim (ReadWriteMany) holding the runs, mounted at
    /// --mount, the tasks' working directory.
    #[arg(long, default_value = "eddy-data")]
    pub claim: String,
    /// Kubernetes: where the claim is mounted; OUT and scenario files are relative to it.
    #[arg(long, default_value = "/data")]
    pub mount: String,
    /// Kubernetes: pods at once.
    #[arg(long, default_value_t = 8)]
    pub parallelism: usize,
    /// Kubernetes: memory per pod (a 1,000,000-transition replay buffer needs about 0.3 GB).
    #[arg(long, default_value = "2Gi")]
    pub memory: String,
}

impl ClusterOptions {
    /// Whether a job is to be written rather than the sweep run here.
    pub fn writes(&self) -> bool {
        self.slurm.is_some() || self.kubernetes.is_some()
    }
}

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
pub fn write(exe: &Path, sweep: &Sweep, options: &ClusterOptions) -> Result<()> {
    let tasks = sweep.tasks().len();
    if let Some(path) = &options.slurm {
        let exe = shell_quote(&options.exe.clone().unwrap_or_else(|| exe.display().to_string()));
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
        let job = ArrayJob {
            name: options.job_name.clone(),
            tasks,
            cpus: options.cpus_per_task,
            header,
            task: task(sweep, &exe),
        };
        let slurm = SlurmOptions {
            chdir,
            log_dir: sweep.out.display().to_string(),
            extra: options.sbatch.clone(),
            max_running: options.max_running,
        };
        write_file(path, &eddy_jobs::slurm_script(&job, &slurm))?;
        eprintln!("wrote {} ({tasks} array tasks): sbatch it", path.display());
    }
    if let Some(path) = &options.kubernetes {
        let exe = shell_quote(options.exe.as_deref().unwrap_or("eddy-train"));
        let mut header = header(sweep, "a Kubernetes Indexed Job");
        header.push(format!("Paths are relative to the claim {} mounted at {}.", options.claim, options.mount));
        header.push(format!(
            "Apply: kubectl apply -f {}; a failed index is retried (3 times) and resumes.",
            path.display()
        ));
        let job = ArrayJob {
            name: options.job_name.clone(),
            tasks,
            cpus: options.cpus_per_task,
            header,
            task: task(sweep, &exe),
        };
        let k8s = KubernetesOptions {
            image: options.image.clone().unwrap_or_default(),
            claim: options.claim.clone(),
            mount: options.mount.clone(),
            parallelism: options.parallelism,
            retries_per_index: 3,
            memory: options.memory.clone(),
        };
        write_file(path, &kubernetes_manifest(&job, &k8s))?;
        eprintln!("wrote {} ({tasks} indices): kubectl apply -f it", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sweep::parse_variant;
    use crate::train::Algo;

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
