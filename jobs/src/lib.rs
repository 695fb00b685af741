//! # eddy-jobs
//!
//! Array jobs for the schedulers clusters already run: a Slurm batch script (`sbatch
//! --array`) and a Kubernetes Indexed Job, each running one shell task per index. The text
//! only; `eddy-sim cluster` (sharded evaluations) and `eddy-train sweep --slurm` (seeds and
//! configurations) fill in the task.
//!
//! A task is a POSIX `sh` fragment that reads the index from `$i` and the CPUs it may use
//! from `$threads`; the Slurm script sets them from `SLURM_ARRAY_TASK_ID` and
//! `SLURM_CPUS_PER_TASK`, the Kubernetes Job from `JOB_COMPLETION_INDEX` and its CPU request.
//!
//! [`args::SchedulerArgs`] is the command-line side (clap), flattened by both programs.

use std::fmt::Write as _;

pub mod args;

/// Quotes `text` for `sh` (single quotes; a single quote inside becomes `'\''`). Plain words
/// (letters, digits and `-_./:=,+@%`) are left as they are.
pub fn shell_quote(text: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./:=,+@%".contains(c);
    if !text.is_empty() && text.chars().all(plain) {
        text.to_owned()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

/// A words list quoted for `sh`, space-separated.
pub fn shell_words<S: AsRef<str>>(words: &[S]) -> String {
    words.iter().map(|w| shell_quote(w.as_ref())).collect::<Vec<_>>().join(" ")
}

/// One array job.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArrayJob {
    /// Job name (`--job-name`, the Kubernetes Job's name).
    pub name: String,
    /// Tasks, indices `0..tasks`.
    pub tasks: usize,
    /// CPUs per task (`--cpus-per-task`, the container's CPU request); `$threads` in the task.
    pub cpus: usize,
    /// Comment lines at the top (what it runs, how to submit, how to collect).
    pub header: Vec<String>,
    /// The task (POSIX `sh`, uses `$i` and `$threads`).
    pub task: String,
}

/// Slurm's placement of the job.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SlurmOptions {
    /// Working directory of every task (`--chdir`, absolute): relative paths of the task
    /// resolve here, as where the script was written.
    pub chdir: String,
    /// Directory of the per-task logs (`slurm-JOB_TASK.out`; relative to `chdir`).
    pub log_dir: String,
    /// Further `#SBATCH` options, each as `sbatch` takes it (`--partition=cpu`, `--time=4:00:00`).
    pub extra: Vec<String>,
    /// At most this many tasks at once (`--array=0-N%MAX`).
    pub max_running: Option<usize>,
}

/// The Slurm batch script of `job`: an array `0..tasks`, requeued after preemption or node
/// failure (`--requeue`; logs appended across restarts), the task run under `bash -e`.
pub fn slurm_script(job: &ArrayJob, slurm: &SlurmOptions) -> String {
    let mut out = String::from("#!/bin/bash\n");
    for line in &job.header {
        let _ = writeln!(out, "# {line}");
    }
    let last = job.tasks.saturating_sub(1);
    let throttle = slurm.max_running.map(|m| format!("%{m}")).unwrap_or_default();
    let _ = writeln!(out, "#SBATCH --job-name={}", job.name);
    let _ = writeln!(out, "#SBATCH --array=0-{last}{throttle}");
    let _ = writeln!(out, "#SBATCH --ntasks=1");
    let _ = writeln!(out, "#SBATCH --cpus-per-task={}", job.cpus);
    let _ = writeln!(out, "#SBATCH --chdir={}", slurm.chdir);
    let _ = writeln!(out, "#SBATCH --output={}/slurm-%A_%a.out", slurm.log_dir);
    let _ = writeln!(out, "#SBATCH --open-mode=append");
    let _ = writeln!(out, "#SBATCH --requeue");
    for option in &slurm.extra {
        let _ = writeln!(out, "#SBATCH {option}");
    }
    out.push_str(
        "set -euo pipefail\n\
         i=${SLURM_ARRAY_TASK_ID:?this script runs as a Slurm array task: sbatch it}\n\
         threads=${SLURM_CPUS_PER_TASK:-1}\n\
         echo \"task $i of job ${SLURM_ARRAY_JOB_ID:-?} on $(hostname), restart ${SLURM_RESTART_COUNT:-0}, $threads CPUs\"\n",
    );
    out.push_str(&job.task);
    if !job.task.ends_with('\n') {
        out.push('\n');
    }
    out
}

/// Where the Kubernetes Job runs.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct KubernetesOptions {
    /// Container image holding the eddy binaries.
    pub image: String,
    /// A PersistentVolumeClaim (ReadWriteMany) that holds inputs and outputs, mounted at
    /// `mount`, the tasks' working directory.
    pub claim: String,
    /// Mount path of the claim.
    pub mount: String,
    /// Pods at once.
    pub parallelism: usize,
    /// Retries per index (`backoffLimitPerIndex`, Kubernetes 1.29+, GA in 1.33; pods evicted
    /// or preempted, condition `DisruptionTarget`, are retried without counting; a retried index starts
    /// again in the same working directory).
    pub retries_per_index: usize,
    /// Memory request and limit (`4Gi`).
    pub memory: String,
}

fn yaml_string(text: &str) -> String {
    // A JSON string is a YAML double-quoted scalar.
    serde_json::Value::from(text).to_string()
}

/// The Kubernetes Indexed Job of `job` (YAML): `completions = tasks`, `completionMode:
/// Indexed`, the index from `JOB_COMPLETION_INDEX`, the task under `sh -c`.
pub fn kubernetes_manifest(job: &ArrayJob, k8s: &KubernetesOptions) -> String {
    let mut out = String::new();
    for line in &job.header {
        let _ = writeln!(out, "# {line}");
    }
    let script = format!(
        "set -eu\ni=\"${{JOB_COMPLETION_INDEX:?not an Indexed Job pod}}\"\nthreads={}\n\
         echo \"task $i on $(hostname), $threads CPUs\"\n{}",
        job.cpus, job.task
    );
    let _ = write!(
        out,
        "apiVersion: batch/v1\n\
         kind: Job\n\
         metadata:\n  name: {name}\n\
         spec:\n  completionMode: Indexed\n  completions: {tasks}\n  parallelism: {parallelism}\n  \
         backoffLimitPerIndex: {retries}\n  maxFailedIndexes: {tasks}\n  \
         podFailurePolicy:\n    rules:\n    - action: Ignore\n      onPodConditions:\n      - type: DisruptionTarget\n  \
         template:\n    spec:\n      restartPolicy: Never\n      containers:\n      - name: eddy\n        \
         image: {image}\n        workingDir: {mount}\n        command: [\"/bin/sh\", \"-c\", {script}]\n        \
         resources:\n          requests: {{cpu: \"{cpus}\", memory: {memory}}}\n          \
         limits: {{cpu: \"{cpus}\", memory: {memory}}}\n        \
         volumeMounts:\n        - name: data\n          mountPath: {mount}\n      \
         volumes:\n      - name: data\n        persistentVolumeClaim:\n          claimName: {claim}\n",
        name = yaml_string(&job.name),
        tasks = job.tasks,
        parallelism = k8s.parallelism.max(1),
        retries = k8s.retries_per_index,
        image = yaml_string(&k8s.image),
        mount = yaml_string(&k8s.mount),
        script = yaml_string(&script),
        cpus = job.cpus,
        memory = yaml_string(&k8s.memory),
        claim = yaml_string(&k8s.claim),
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_survives_the_shell() {
        for word in ["plain", "two words", "it's", "$HOME", "a\"b", "", "iqn:w.eddy,phi=0.5", "back\\slash"] {
            let out = std::process::Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", shell_quote(word)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8(out.stdout).unwrap(), word);
        }
        assert_eq!(shell_quote("iqn:w.eddy,phi=0.5"), "iqn:w.eddy,phi=0.5");
    }

    fn job() -> ArrayJob {
        ArrayJob {
            name: "eddy-test".into(),
            tasks: 4,
            cpus: 2,
            header: vec!["a test".into()],
            task: "echo \"index $i threads $threads\"\n".into(),
        }
    }

    #[test]
    fn the_slurm_script_runs_its_task_with_the_array_index() {
        let options = SlurmOptions {
            chdir: "/tmp".into(),
            log_dir: "logs".into(),
            extra: vec!["--time=1:00:00".into()],
            max_running: Some(2),
        };
        let script = slurm_script(&job(), &options);
        for line in
            ["#SBATCH --array=0-3%2", "#SBATCH --requeue", "#SBATCH --time=1:00:00", "#SBATCH --cpus-per-task=2"]
        {
            assert!(script.lines().any(|l| l == line), "{line} missing:\n{script}");
        }
        let run = |env: &[(&str, &str)]| {
            let mut cmd = std::process::Command::new("bash");
            cmd.arg("-c").arg(&script).env_remove("SLURM_ARRAY_TASK_ID").env_remove("SLURM_CPUS_PER_TASK");
            for (k, v) in env {
                cmd.env(k, v);
            }
            cmd.output().unwrap()
        };
        let out = run(&[("SLURM_ARRAY_TASK_ID", "3"), ("SLURM_CPUS_PER_TASK", "2")]);
        assert!(String::from_utf8_lossy(&out.stdout).contains("index 3 threads 2"), "{out:?}");
        // Outside Slurm it refuses to run.
        assert!(!run(&[]).status.success());
    }

    #[test]
    fn the_kubernetes_task_reads_the_completion_index() {
        let k8s = KubernetesOptions {
            image: "registry.example/eddy:1".into(),
            claim: "eddy-data".into(),
            mount: "/data".into(),
            parallelism: 2,
            retries_per_index: 3,
            memory: "2Gi".into(),
        };
        let manifest = kubernetes_manifest(&job(), &k8s);
        for line in ["  completionMode: Indexed", "  completions: 4", "  parallelism: 2", "  backoffLimitPerIndex: 3"] {
            assert!(manifest.lines().any(|l| l == line), "{line} missing:\n{manifest}");
        }
        // The script is the command's third word, a JSON (= YAML double-quoted) string.
        let command = manifest.lines().find_map(|l| l.trim().strip_prefix("command: ")).unwrap();
        let words: Vec<String> = serde_json::from_str(command).unwrap();
        assert_eq!(&words[..2], ["/bin/sh", "-c"]);
        let out = std::process::Command::new("sh")
            .arg("-c")
            .arg(&words[2])
            .env("JOB_COMPLETION_INDEX", "1")
            .output()
            .unwrap();
        assert!(String::from_utf8_lossy(&out.stdout).contains("index 1 threads 2"), "{out:?}");
    }
}
