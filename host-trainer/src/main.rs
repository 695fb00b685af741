//! `eddy-train`: import PyTorch weights, train IQN/DQN, export to eddy-core, plot, sweep.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use eddy_core::NetworkWeights;
use eddy_trainer::config::{Algo, DEFAULT_EVAL_SEED, EvalSet, TrainConfig, Validation};
use eddy_trainer::env::Curriculum;
use eddy_trainer::export::{encode, export_checkpoint, write_weight_file};
use eddy_trainer::import::{import_dqn, import_iqn};
use eddy_trainer::learner::{GradientPath, TargetRule};
use eddy_trainer::train::{Extension, RunOptions, Trainer};
use eddy_trainer::{choose, curves, sweep, sweep_cluster};

#[derive(Parser)]
#[command(name = "eddy-train", version, about = "IQN and DQN training for eddy (burn, CPU)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a PyTorch state dict (.pth) into an eddy-core weight file.
    Import {
        /// The .pth file (IQN: the authors' network_params.pth; DQN: SB3's policy.pth).
        #[arg(long)]
        pytorch: PathBuf,
        /// Which network it holds.
        #[arg(long, value_enum)]
        arch: Algo,
        /// The .eddy file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Export a training checkpoint to an eddy-core weight file plus NAME.json metadata.
    Export {
        /// A run directory or its checkpoint.bin.
        #[arg(long)]
        checkpoint: PathBuf,
        /// The .eddy file to write (NAME.json goes next to it).
        #[arg(long)]
        out: PathBuf,
    },
    /// Train a learner (SPEC section 6), or continue a killed run with --resume.
    Train(TrainArgs),
    /// Rank the validated snapshots of runs of one learner by their validation results
    /// (never the test scenarios): TC2 success, then TC1, then out of bounds (or, with
    /// --energy-tie, success within a tolerance and then energy). Export the best.
    Choose {
        /// Run directories, all of one learner, trained with --validate.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The .eddy file to write the chosen snapshot to (NAME.json next to it); without
        /// it, only the ranking is printed.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also rank each run's element-wise mean of its last K snapshots (validated here);
        /// several K (`--average 5 9`) give one mean each.
        #[arg(long, value_name = "K", num_args = 1..)]
        average: Vec<usize>,
        /// Rows of the ranking to print (each run's best is printed as well).
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Write every candidate's validation results as JSON.
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        /// A second stage: validate the first ranking's best --confirm-top candidates again
        /// on these independent validation files (another seed of scripts/validation-sets.sh)
        /// and ship the best by success pooled over both stages (less of the winner's curse
        /// of taking the maximum of many noisy candidates).
        #[arg(long, value_name = "FILE", num_args = 1..)]
        confirm: Vec<PathBuf>,
        /// Success first, then energy (issue 28): candidates whose success is within T of
        /// the best (their largest lag behind the best over TC1 and TC2, against the least
        /// such lag) are tied and ordered by energy per successful episode, lowest first.
        /// About one standard error of a validation success rate (0.01-0.02) is a sensible T.
        #[arg(long, value_name = "T")]
        energy_tie: Option<f64>,
        /// Candidates (distinct weights) the second stage validates.
        #[arg(long, value_name = "N", default_value_t = 20)]
        confirm_top: usize,
        /// Threads for the second stage (one candidate each; the figures do not depend on
        /// it); default: the machine's cores.
        #[arg(long, value_name = "N")]
        threads: Option<usize>,
    },
    /// Validate a weight file on validation scenario files (as training's --validate does).
    Validate {
        /// The .eddy file.
        #[arg(long)]
        weights: PathBuf,
        /// Its learner.
        #[arg(long, value_enum)]
        algo: Algo,
        /// Scenario files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// Plot learning curves (mean and standard error over seeds) to PNG or SVG.
    Curves {
        /// Run directories, or directories of runs such as a sweep's OUT (grouped by learner
        /// from their config.json).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output file, .png or .svg.
        #[arg(long, default_value = "curves.png")]
        out: PathBuf,
    },
    /// Run several seeds (and configurations) as parallel processes, or write them as a Slurm
    /// array job (--slurm) or a Kubernetes Indexed Job (--kubernetes), one run per index.
    #[command(
        mut_arg("job_name", |a| a.default_value("eddy-sweep")),
        mut_arg("slurm", |a| a.help(SWEEP_HELP_SLURM)),
        mut_arg("kubernetes", |a| a.help(SWEEP_HELP_KUBERNETES)),
        mut_arg("memory", |a| a.help(SWEEP_HELP_MEMORY)),
    )]
    Sweep {
        /// The learner.
        #[arg(long, value_enum)]
        algo: Algo,
        /// Seeds: `0..5`, `0..=4` or `1,3,7`.
        #[arg(long, default_value = "0..5")]
        seeds: String,
        /// Processes at once.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Parent directory; seed S goes to OUT/seed_S (with --variant: OUT/NAME/seed_S).
        #[arg(long)]
        out: PathBuf,
        /// A configuration, NAME=ARGS (train arguments separated by spaces); repeat for several:
        /// every configuration runs every seed.
        #[arg(long = "variant", value_name = "NAME=ARGS")]
        variants: Vec<String>,
        #[command(flatten)]
        cluster: eddy_jobs::args::SchedulerArgs,
        /// Further `train` arguments, after `--`.
        #[arg(last = true)]
        train_args: Vec<String>,
    },
}

// The sweep's own words for three of eddy-jobs' scheduler options.
const SWEEP_HELP_SLURM: &str = "Write a Slurm batch script (one array task per configuration and seed) instead of running the sweep here; sbatch it";
const SWEEP_HELP_KUBERNETES: &str = "Write a Kubernetes Indexed Job manifest instead of running here (needs --image)";
const SWEEP_HELP_MEMORY: &str = "Kubernetes: memory per pod (a 1,000,000-transition replay buffer needs about 0.3 GB)";

#[derive(clap::Args)]
struct TrainArgs {
    /// Continue the run in this directory from its last checkpoint (every other option is
    /// taken from the run, except --stop-after, --extend-to and --quiet).
    #[arg(long, conflicts_with_all = ["algo", "out"])]
    resume: Option<PathBuf>,
    /// The learner.
    #[arg(long, value_enum, required_unless_present = "resume")]
    algo: Option<Algo>,
    /// Seed of everything random in the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Environment steps.
    #[arg(long, default_value_t = 3_000_000)]
    steps: u64,
    /// Run directory (config.json, eval.jsonl, checkpoint.bin).
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// IQN target: the paper's equation or the authors' per-fraction max [default: paper;
    /// multi-vessel: authors, as their trainer].
    #[arg(long, value_enum)]
    target_rule: Option<TargetRule>,
    /// The code that computes the gradient step's network passes: host (matrixmultiply, the
    /// backward pass written out; new runs) or burn (burn's autodiff, the path of the runs
    /// made before it; the same gradients up to rounding, tests/host_gradient.rs). A run
    /// keeps its path when resumed.
    #[arg(long, value_enum, conflicts_with = "resume")]
    gradient: Option<GradientPath>,
    /// Training worlds [default: paper; multi-vessel: multi-paper].
    #[arg(long, value_enum)]
    curriculum: Option<Curriculum>,
    /// Training-evaluation scenarios from a file (the authors' eval_config.json layout, e.g.
    /// ../shared/reference/iqn_seed3/eval_config.json; a multi-vessel scenario file for a
    /// multi-vessel learner). Default: 30 generated scenarios of the same kind (10 per
    /// curriculum stage, seed 348), no file needed; multi-vessel: the authors' training
    /// evaluation (10 of each of their 6 eval_schedule counts, env seed 253).
    #[arg(long, conflicts_with = "eval_tiny")]
    eval_config: Option<PathBuf>,
    /// Evaluate on N generated tiny-curriculum scenarios instead.
    #[arg(long)]
    eval_tiny: Option<u64>,
    /// Validation scenario files (`eddy-sim scenarios` output: drawn like the test, at seeds
    /// other than the test's; scripts/validation-sets.sh). Each validation writes
    /// DIR/snapshots/step-N.eddy and a line of DIR/validation.jsonl.
    #[arg(long, num_args = 1.., value_name = "FILE")]
    validate: Vec<PathBuf>,
    /// Validation period in steps.
    #[arg(long, default_value_t = 50_000)]
    validate_every: u64,
    /// First validated step.
    #[arg(long, default_value_t = 1_500_000)]
    validate_from: u64,
    /// Boundary-aware training (beyond the paper): the map's boundary is on in training
    /// worlds, leaving it ends the episode and adds this reward (e.g. -50, as a collision).
    #[arg(long, allow_hyphen_values = true, value_name = "REWARD")]
    boundary_penalty: Option<f64>,
    /// Energy-aware training (beyond the paper): every action's reward loses this times the
    /// action's energy as the test counts it (|a/0.4| + |w/(pi/6)|: 0, 1 or 2), in [0, 100].
    #[arg(long, value_name = "WEIGHT")]
    energy_penalty: Option<f64>,
    /// Evaluation period in steps [default: the recipe's, 10,000; multi-vessel 60,000].
    #[arg(long)]
    eval_every: Option<u64>,
    /// Checkpoint period in steps [default: 100,000].
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Steps before the first gradient step [default: the recipe's, 10,000; multi-vessel 2,000].
    #[arg(long)]
    learning_starts: Option<u64>,
    /// Replay capacity [default: 1,000,000].
    #[arg(long)]
    buffer_size: Option<usize>,
    /// Hard target copy period in steps [default: 10,000].
    #[arg(long)]
    target_update: Option<u64>,
    /// With --resume: lengthen the run to this many steps in total (a longer last curriculum
    /// stage, at the final epsilon). Copy the run directory first to keep the shorter run.
    #[arg(long, value_name = "STEPS")]
    extend_to: Option<u64>,
    /// With --extend-to: the learning rate of the added steps (an annealed last stage; the
    /// run's own rate otherwise).
    #[arg(long, value_name = "RATE", requires = "extend_to")]
    extend_learning_rate: Option<f64>,
    /// With --extend-to: the energy penalty of the added steps' rewards (0: the paper's
    /// reward; the run's own penalty otherwise).
    #[arg(long, value_name = "W", requires = "extend_to")]
    extend_energy_penalty: Option<f64>,
    /// With --extend-to, multi-vessel runs: from now on, episodes take the authors' five
    /// evaluation schedules (3/4/4 .. 7/8/8 vessels/cores/obstacles) in turn instead of the
    /// curriculum's last stage (7/8/10 alone).
    #[arg(long, requires = "extend_to")]
    extend_mix_schedules: bool,
    /// Multi-vessel runs: episodes reset at or after this step take the authors' five
    /// evaluation schedules in turn instead of the curriculum's stage.
    #[arg(long, value_name = "STEP", conflicts_with = "resume")]
    mix_schedules_from: Option<u64>,
    /// Stop (with a checkpoint) after this many steps; --resume continues.
    #[arg(long)]
    stop_after: Option<u64>,
    /// No progress bar or log lines.
    #[arg(long)]
    quiet: bool,
    /// Print where the training steps' time went at the end (per phase, before and while
    /// learning; evaluations and checkpoints excluded). `EDDY_TRAIN_PROFILE=1` does the same.
    #[arg(long)]
    profile: bool,
}

fn import(pytorch: &Path, arch: Algo, out: &Path) -> Result<()> {
    let (bytes, params) = match arch {
        Algo::Iqn => {
            let w = import_iqn(pytorch)?;
            (encode(w.as_ref(), &mut Box::new(eddy_core::IqnWeights::zeroed()))?, eddy_core::IqnWeights::PARAMS)
        }
        Algo::Dqn => {
            let w = import_dqn(pytorch)?;
            (encode(w.as_ref(), &mut Box::new(eddy_core::DqnWeights::zeroed()))?, eddy_core::DqnWeights::PARAMS)
        }
        Algo::MultiIqn | Algo::MultiDqn => bail!(
            "the authors' multi-vessel networks come as JSON: `eddy-sim weights import-json --arch {}`",
            if arch == Algo::MultiIqn { "multi-iqn" } else { "multi-dqn" }
        ),
    };
    let sha = write_weight_file(out, &bytes)?;
    println!("{}: {params} parameters, {} bytes, sha256 {sha}", out.display(), bytes.len());
    Ok(())
}

fn train(args: TrainArgs) -> Result<()> {
    if args.profile {
        eddy_trainer::profile::enable();
    } else {
        eddy_trainer::profile::enable_from_env();
    }
    let options = RunOptions { stop_after: args.stop_after, quiet: args.quiet };
    let mut trainer = if let Some(dir) = &args.resume {
        let mut trainer = Trainer::resume(dir)?;
        if let Some(total) = args.extend_to {
            let extension = Extension {
                learning_rate: args.extend_learning_rate,
                energy_penalty: args.extend_energy_penalty,
                mix_schedules: args.extend_mix_schedules,
            };
            trainer.extend_to(total, &extension)?;
        }
        if !args.quiet {
            eprintln!("resuming {} at step {} of {}", dir.display(), trainer.step(), trainer.config().total_steps);
        }
        trainer
    } else {
        if args.extend_to.is_some() {
            bail!("--extend-to lengthens an existing run: use it with --resume DIR");
        }
        let (Some(algo), Some(out)) = (args.algo, &args.out) else {
            bail!("--algo and --out are required for a new run");
        };
        // Absolute, so that --resume works from any directory.
        let absolute = |path: &Path, what: &str| {
            std::fs::canonicalize(path).with_context(|| format!("{what} {}: cannot open", path.display()))
        };
        let eval_set = match (&args.eval_config, args.eval_tiny) {
            (Some(path), _) => EvalSet::File { path: absolute(path, "evaluation scenarios")? },
            (None, Some(count)) => EvalSet::Tiny { count, seed: 1_000_003 },
            // The multi-vessel default: the authors' training evaluation (env seed 253).
            (None, None) if algo.is_multi() => EvalSet::Generated { seed: eddy_trainer::multi_env::MULTI_EVAL_SEED },
            (None, None) => EvalSet::Generated { seed: DEFAULT_EVAL_SEED },
        };
        let mut config = TrainConfig::spec(algo, args.seed, args.steps, eval_set);
        config.boundary_penalty = args.boundary_penalty;
        config.energy_penalty = args.energy_penalty;
        config.schedule_mix_from = args.mix_schedules_from;
        if !args.validate.is_empty() {
            let files = args.validate.iter().map(|f| absolute(f, "validation scenarios")).collect::<Result<_>>()?;
            config.validation = Some(Validation { files, every: args.validate_every, from: args.validate_from });
        }
        if let Some(curriculum) = args.curriculum {
            config.curriculum = curriculum;
        }
        if let Some(rule) = args.target_rule {
            config.learn.target_rule = rule;
        }
        if let Some(gradient) = args.gradient {
            config.learn.gradient = gradient;
        }
        config.eval_every = args.eval_every.unwrap_or(config.eval_every);
        config.checkpoint_every = args.checkpoint_every.unwrap_or(config.checkpoint_every);
        config.learning_starts = args.learning_starts.unwrap_or(config.learning_starts);
        config.buffer_size = args.buffer_size.unwrap_or(config.buffer_size);
        config.target_update = args.target_update.unwrap_or(config.target_update);
        Trainer::start(out, config)?
    };
    trainer.run(&options)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Import { pytorch, arch, out } => import(&pytorch, arch, &out),
        Command::Export { checkpoint, out } => {
            let meta = export_checkpoint(&checkpoint, &out)?;
            println!("{}: step {}, sha256 {}", out.display(), meta.steps, meta.sha256);
            Ok(())
        }
        Command::Train(args) => train(args),
        Command::Choose { dirs, out, average, top, json, confirm, confirm_top, energy_tie, threads } => {
            let threads = match threads {
                Some(0) => bail!("--threads 0: give at least 1"),
                Some(n) => n,
                None => std::thread::available_parallelism().map_or(1, |n| n.get()),
            };
            let key = match energy_tie {
                None => choose::Key::Success,
                Some(tie) if tie.is_finite() && (0.0..=1.0).contains(&tie) => choose::Key::SuccessThenEnergy { tie },
                Some(tie) => bail!("--energy-tie {tie}: give a success-rate tolerance in [0, 1]"),
            };
            let mut ranked = choose::rank(&dirs, &average, key)?;
            print!("{}", choose::table(&ranked, top));
            if !confirm.is_empty() {
                let files = confirm
                    .iter()
                    .map(|f| std::fs::canonicalize(f).with_context(|| format!("{}: cannot open", f.display())))
                    .collect::<Result<Vec<_>>>()?;
                let total =
                    confirm_top.min(ranked.iter().map(|c| &c.sha256).collect::<std::collections::BTreeSet<_>>().len());
                eprintln!("confirming the best {total} on {} thread(s)", threads.min(total).max(1));
                ranked = choose::confirm(ranked, &files, confirm_top, key, threads, &|done| {
                    eprintln!("confirmed {done}/{total}")
                })?;
                print!("\n{}", choose::confirm_table(&ranked));
            }
            let Some(best) = ranked.first() else { bail!("no candidates") };
            if let Some(path) = json {
                std::fs::write(&path, serde_json::to_vec_pretty(&ranked)?)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if let Some(out) = out {
                let sha = choose::export(best, &out, key)?;
                println!(
                    "chose {} {} ({}): {}, sha256 {sha}",
                    best.run,
                    best.label,
                    best.weights.display(),
                    out.display()
                );
            }
            Ok(())
        }
        Command::Validate { weights, algo, files } => {
            let files = files
                .iter()
                .map(|f| std::fs::canonicalize(f).with_context(|| format!("{}: cannot open", f.display())))
                .collect::<Result<Vec<_>>>()?;
            for set in choose::validate_file(algo, &weights, &files)? {
                println!("{}", serde_json::to_string(&set)?);
            }
            Ok(())
        }
        Command::Curves { dirs, out } => {
            let curves = curves::load_curves(&dirs)?;
            curves::plot(&curves, &out)?;
            println!("{}: {} curves", out.display(), curves.len());
            Ok(())
        }
        Command::Sweep { algo, seeds, jobs, out, variants, cluster, train_args } => {
            let exe = std::env::current_exe().context("cannot find this program's path")?;
            let variants = variants.iter().map(|v| sweep::parse_variant(v)).collect::<Result<_>>()?;
            let sweep = sweep::Sweep { algo, seeds: sweep::parse_seeds(&seeds)?, jobs, out, variants, train_args };
            // Every run's command must parse here, not fail in a task on the cluster.
            for task in sweep.tasks() {
                let words = ["eddy-train".to_owned(), "train".to_owned()].into_iter().chain(sweep.new_run_args(&task));
                Cli::try_parse_from(words).with_context(|| format!("the run {}", task.dir.display()))?;
            }
            if cluster.writes() { sweep_cluster::write(&exe, &sweep, &cluster) } else { sweep::run(&exe, &sweep) }
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eddy-train: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
