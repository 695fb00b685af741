//! The scheduler options of the command lines that write array jobs (`eddy-sim cluster`,
//! `eddy-train sweep --slurm/--kubernetes`), as one clap struct each of them flattens
//! (`#[command(flatten)]`), and their translation into [`ArrayJob`], [`SlurmOptions`] and
//! [`KubernetesOptions`].
//!
//! Each program names its jobs: it sets the `--job-name` default with
//! `#[command(mut_arg("job_name", |a| a.default_value("...")))]` on the struct that flattens
//! this one (clap applies it after the flattened arguments are added), and can sharpen a help
//! text the same way.

use std::path::{Path, PathBuf};

use crate::{ArrayJob, KubernetesOptions, SlurmOptions, shell_quote};

/// Where and how an array job runs: Slurm, Kubernetes, or both.
#[derive(clap::Args, Clone, Debug, Default, PartialEq, Eq)]
pub struct SchedulerArgs {
    /// Write a Slurm batch script (one array task per index); sbatch it.
    #[arg(long, value_name = "FILE")]
    pub slurm: Option<PathBuf>,
    /// Write a Kubernetes Indexed Job manifest (needs --image); kubectl apply -f it.
    #[arg(long, value_name = "FILE", requires = "image")]
    pub kubernetes: Option<PathBuf>,
    /// CPUs per task.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// A further `#SBATCH` option, e.g. `--sbatch=--partition=cpu --sbatch=--time=2:00:00`.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// Slurm: at most this many tasks at once.
    #[arg(long)]
    pub max_running: Option<usize>,
    /// The program the tasks run (default: this one's absolute path; on Kubernetes this
    /// program's name, from the image's PATH).
    #[arg(long)]
    pub exe: Option<String>,
    /// Job name.
    #[arg(long, default_value = "eddy")]
    pub job_name: String,
    /// Kubernetes: the container image with this program.
    #[arg(long)]
    pub image: Option<String>,
    /// Kubernetes: the PersistentVolumeClaim (ReadWriteMany) holding inputs and results,
    /// mounted at --mount, the tasks' working directory.
    #[arg(long, default_value = "eddy-data")]
    pub claim: String,
    /// Kubernetes: where the claim is mounted; the job's paths are relative to it.
    #[arg(long, default_value = "/data")]
    pub mount: String,
    /// Kubernetes: pods at once.
    #[arg(long, default_value_t = 8)]
    pub parallelism: usize,
    /// Kubernetes: memory per pod.
    #[arg(long, default_value = "2Gi")]
    pub memory: String,
}

/// Retries of a failed Kubernetes index (`backoffLimitPerIndex`).
pub const KUBERNETES_RETRIES_PER_INDEX: usize = 3;

impl SchedulerArgs {
    /// Whether a job is to be written at all.
    pub fn writes(&self) -> bool {
        self.slurm.is_some() || self.kubernetes.is_some()
    }

    /// The program a Slurm task runs, quoted for `sh`: `--exe`, else `this` (this program's
    /// absolute path).
    pub fn slurm_exe(&self, this: &Path) -> String {
        shell_quote(&self.exe.clone().unwrap_or_else(|| this.display().to_string()))
    }

    /// The program a Kubernetes task runs, quoted for `sh`: `--exe`, else `name` (found on
    /// the image's PATH).
    pub fn kubernetes_exe(&self, name: &str) -> String {
        shell_quote(self.exe.as_deref().unwrap_or(name))
    }

    /// The array job of `tasks` indices running `task`, with `header` on top.
    pub fn array_job(&self, tasks: usize, header: Vec<String>, task: String) -> ArrayJob {
        ArrayJob { name: self.job_name.clone(), tasks, cpus: self.cpus_per_task, header, task }
    }

    /// Slurm's placement: tasks run in `chdir`, log to `log_dir`.
    pub fn slurm_options(&self, chdir: String, log_dir: String) -> SlurmOptions {
        SlurmOptions { chdir, log_dir, extra: self.sbatch.clone(), max_running: self.max_running }
    }

    /// The Kubernetes placement.
    pub fn kubernetes_options(&self) -> KubernetesOptions {
        KubernetesOptions {
            image: self.image.clone().unwrap_or_default(),
            claim: self.claim.clone(),
            mount: self.mount.clone(),
            parallelism: self.parallelism,
            retries_per_index: KUBERNETES_RETRIES_PER_INDEX,
            memory: self.memory.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::SchedulerArgs;

    #[derive(Parser, Debug)]
    #[command(mut_arg("job_name", |a| a.default_value("eddy-test")))]
    struct Cli {
        #[command(flatten)]
        scheduler: SchedulerArgs,
    }

    #[test]
    fn the_flattening_program_sets_the_job_name_default() {
        let cli = Cli::try_parse_from(["x", "--slurm", "a.sbatch"]).unwrap();
        assert_eq!(cli.scheduler.job_name, "eddy-test");
        assert_eq!(cli.scheduler.cpus_per_task, 2);
        assert!(cli.scheduler.writes());
        let cli = Cli::try_parse_from(["x", "--job-name", "mine", "--sbatch=--time=1:00:00"]).unwrap();
        assert_eq!(
            (cli.scheduler.job_name.as_str(), cli.scheduler.sbatch.as_slice()),
            ("mine", &["--time=1:00:00".to_owned()][..])
        );
        assert!(!cli.scheduler.writes());
    }

    #[test]
    fn kubernetes_needs_an_image() {
        assert!(Cli::try_parse_from(["x", "--kubernetes", "job.yaml"]).is_err());
        let cli = Cli::try_parse_from(["x", "--kubernetes", "job.yaml", "--image", "eddy:1"]).unwrap();
        let k8s = cli.scheduler.kubernetes_options();
        assert_eq!((k8s.image.as_str(), k8s.claim.as_str(), k8s.mount.as_str()), ("eddy:1", "eddy-data", "/data"));
        assert_eq!(cli.scheduler.kubernetes_exe("eddy-sim"), "eddy-sim");
    }
}
