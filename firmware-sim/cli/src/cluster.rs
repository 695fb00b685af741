//! Past one machine: `eddy-sim eval --shard I/N` parts ([`part_info`]), `eddy-sim merge`
//! ([`merge`]) and `eddy-sim cluster` ([`write_job`]: a Slurm array batch script or a
//! Kubernetes Indexed Job running the shards). The data side (slices, part format, merging,
//! the checks) is `eddy_sim::shard`; the job text `eddy_jobs`.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use eddy_jobs::args::SchedulerArgs;
use eddy_jobs::{kubernetes_manifest, shell_quote, shell_words};
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::protocol::{table_ii_vs_paper, tables};
use eddy_sim::shard::{Merger, PartInfo, PartPlanner, Shard, compare, file_sha256};
use eddy_sim::{Mode, TestCase, paper};

type Failure = Box<dyn std::error::Error>;

/// The `"shard"` object of a part of `command` in `mode`: the planners with their weight
/// files' SHA-256 (sets are added as they are loaded).
pub fn part_info(shard: Shard, command: String, mode: Mode, planners: &[LoadedPlanner]) -> Result<PartInfo, Failure> {
    let mut list = Vec::new();
    for p in planners {
        let weights_sha256 = match p.weights_path() {
            Some(path) => Some(file_sha256(path).map_err(|e| format!("{}: {e}", path.display()))?),
            None => None,
        };
        list.push(PartPlanner { spec: p.spec.text.clone(), weights_sha256 });
    }
    Ok(PartInfo::new(shard, command, mode.name(), list))
}

/// `eddy-sim merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The merged JSON to write (the unsharded run's `--json` layout).
    pub out: PathBuf,
    /// The parts, in any order (every shard once, all of one command).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Compare the merged result with an unsharded run's JSON: every value bit for bit but the
    /// wall-clock decision times; fails at the first difference.
    #[arg(long, value_name = "FULL.json")]
    pub expect: Option<PathBuf>,
}

pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(serde_json::from_str(&text).map_err(|e| format!("{}: not JSON: {e}", path.display()))?)
}

/// Merges parts: prints the unsharded run's tables, writes its JSON, optionally compares.
pub fn merge(args: &MergeArgs) -> Result<(), Failure> {
    // One part in memory at a time: a 100,000-scenario part set is gigabytes as JSON values.
    let mut merger = Merger::default();
    for path in &args.parts {
        merger.add(&path.display().to_string(), &read_json(path)?)?;
    }
    let merged = merger.finish()?;
    let mut stdout = std::io::stdout().lock();
    let mode = merged.info.mode.as_str();
    for set in &merged.sets {
        let case = match set.paper_case.as_deref() {
            Some("tc1") => Some(TestCase::Tc1),
            Some("tc2") => Some(TestCase::Tc2),
            _ => None,
        };
        if let Some(case) = case {
            let kinds: Vec<Option<PlannerSpec>> = merged.labels.iter().map(|l| l.parse().ok()).collect();
            let rows: Vec<_> = kinds.iter().map(|k| k.as_ref().and_then(|s| paper::paper_row(case, &s.kind))).collect();
            let note = if mode == "compat" { "" } else { " (the paper's numbers are compat-mode ones)" };
            writeln!(
                stdout,
                "{}",
                table_ii_vs_paper(&format!("{}, {mode} mode{note}", set.title), &set.summaries, &rows)
            )?;
        }
        writeln!(stdout, "{}", tables(&format!("{}, {mode} mode", set.title), &set.summaries))?;
    }
    let value = merged.to_json();
    let episodes: usize = merged.sets.iter().map(|s| s.results.len()).sum();
    drop(merged);
    std::fs::write(&args.out, serde_json::to_string(&value)?).map_err(|e| format!("{}: {e}", args.out.display()))?;
    eprintln!("merged {} parts ({episodes} episodes) into {}", args.parts.len(), args.out.display());
    if let Some(full) = &args.expect {
        // The document written (its floats' text reads back to the same bits: serde_json's
        // shortest round-trip printing and float_roundtrip parsing).
        let values = compare(&value, &read_json(full)?)
            .map_err(|e| format!("{} differs from {}: {e}", args.out.display(), full.display()))?;
        eprintln!(
            "{} equals {} bit for bit: {values} values (the wall-clock decision times excepted)",
            args.out.display(),
            full.display()
        );
    }
    Ok(())
}

/// `eddy-sim cluster`.
#[derive(Args, Debug)]
#[command(
    mut_arg("job_name", |a| a.default_value("eddy-eval")),
    mut_arg("slurm", |a| a.required_unless_present("kubernetes")),
    mut_arg("cpus_per_task", |a| a.help("CPUs per task (the evaluation's --threads)")),
)]
pub struct ClusterArgs {
    /// Shards (array tasks).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub shards: u32,
    /// The merged result; the parts go to its directory's `NAME.parts/` (created now, with
    /// the Slurm logs).
    #[arg(long, value_name = "OUT.json")]
    pub json: PathBuf,
    /// Where the job runs (--slurm FILE, --kubernetes FILE: one at least) and how.
    #[command(flatten)]
    pub scheduler: SchedulerArgs,
    /// The evaluation, as `eddy-sim eval` takes it, after `--` (without --json, --shard,
    /// --threads, --quiet: each task sets them).
    #[arg(last = true, required = true, value_name = "EVAL ARGS")]
    pub eval: Vec<String>,
}

/// The parts' directory of a merged result `OUT.json`: `OUT.parts` beside it.
pub fn parts_dir(out: &Path) -> PathBuf {
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "eval".to_owned());
    out.with_file_name(format!("{stem}.parts"))
}

/// Writes the Slurm script and/or the Kubernetes manifest of `args`.
pub fn write_job(args: &ClusterArgs) -> Result<(), Failure> {
    for word in &args.eval {
        let flag = word.split('=').next().unwrap_or("");
        if ["--json", "--shard", "--threads", "--quiet"].contains(&flag) {
            return Err(format!("leave {flag} out of the evaluation after `--`: every task sets it").into());
        }
    }
    let parts = parts_dir(&args.json);
    std::fs::create_dir_all(&parts).map_err(|e| format!("{}: {e}", parts.display()))?;
    let n = args.shards;
    let eval = shell_words(&args.eval);
    let (parts_q, out_q) = (shell_quote(&parts.display().to_string()), shell_quote(&args.json.display().to_string()));
    let task = |exe: &str| {
        format!(
            "mkdir -p {parts_q}\n\
             part={parts_q}/$(printf 'part-%05d.json' \"$i\")\n\
             {exe} eval {eval} --shard \"$i/{n}\" --threads \"$threads\" --quiet --json \"$part.tmp\"\n\
             mv -f \"$part.tmp\" \"$part\"\n\
             echo \"wrote $part\"\n"
        )
    };
    let merge = |exe: &str| format!("{exe} merge {out_q} {parts_q}/part-*.json");
    let scheduler = &args.scheduler;
    if let Some(path) = &scheduler.slurm {
        let exe = scheduler.slurm_exe(&std::env::current_exe()?);
        let chdir = std::env::current_dir()?.display().to_string();
        let header = vec![
            format!("eddy-sim evaluation in {n} shards (written by `eddy-sim cluster`):"),
            format!("  eddy-sim eval {eval}"),
            "Submit, then merge when every task is done:".to_owned(),
            format!("  job=$(sbatch --parsable {})", shell_quote(&path.display().to_string())),
            format!(
                "  sbatch --dependency=afterok:$job --chdir={} --wrap {}",
                shell_quote(&chdir),
                shell_quote(&merge(&exe))
            ),
            format!("Parts and logs: {}/ (a task rewrites its part when requeued).", parts.display()),
        ];
        let job = scheduler.array_job(n as usize, header, task(&exe));
        let slurm = scheduler.slurm_options(chdir, parts.display().to_string());
        write_file(path, &eddy_jobs::slurm_script(&job, &slurm))?;
        eprintln!("wrote {}: sbatch it, then: {}", path.display(), merge(&exe));
    }
    if let Some(path) = &scheduler.kubernetes {
        let exe = scheduler.kubernetes_exe("eddy-sim");
        let header = vec![
            format!("eddy-sim evaluation in {n} shards as a Kubernetes Indexed Job (written by `eddy-sim cluster`):"),
            format!("  eddy-sim eval {eval}"),
            format!("Paths are relative to the claim {} mounted at {}.", scheduler.claim, scheduler.mount),
            format!(
                "Apply: kubectl apply -f {}; wait: kubectl wait --for=condition=complete job/{} --timeout=24h",
                path.display(),
                scheduler.job_name
            ),
            format!("Then merge (in a pod on the claim): {}", merge(&exe)),
        ];
        let job = scheduler.array_job(n as usize, header, task(&exe));
        write_file(path, &kubernetes_manifest(&job, &scheduler.kubernetes_options()))?;
        eprintln!("wrote {}: kubectl apply -f it, then: {}", path.display(), merge(&exe));
    }
    Ok(())
}

fn write_file(path: &Path, text: &str) -> Result<(), Failure> {
    Ok(std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?)
}
