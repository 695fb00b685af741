//! `eddy-sim`: the paper's test protocol, weight conversion and pictures, from the command line.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use eddy_core::Architecture;
use eddy_hil::QemuOptions;
use eddy_plot::render;
use eddy_sim::planner_spec::LoadedPlanner;
use eddy_sim::scenario_file::load_scenarios;
use eddy_sim::{replay, weights_io};
use indicatif::{ProgressBar, ProgressStyle};

mod args;
mod cluster;
mod eval;
mod eval_multi;
mod grid;

use args::{
    ArchArg, BenchArgs, CaseArg, EvalArgs, Failure, GRID_HELP, GridArgs, GridMergeArgs, KERNELS_HELP, RenderArgs,
    SourceArgs, WeightsCommand, generated, mode_of, parse_risk_arg, select_kernels_from_env, write_multi_scenario_file,
    write_scenarios,
};

/// eddy's simulator: the USV world of Lin, McConnell and Englot (IROS 2023) with the
/// paper's test protocol.
#[derive(Parser, Debug)]
#[command(name = "eddy-sim", version, about, long_about = None, after_help = KERNELS_HELP)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run planners on the paper's protocol and print Tables II and III.
    #[command(after_long_help = eddy_sim::planner_spec::RISK_HELP)]
    Eval(EvalArgs),
    /// Robustness maps: planners over a grid of vortex cores, obstacles, vortex strength and
    /// sensor noise (JSON, heatmaps, a success curve against the vortex scale).
    #[command(after_long_help = GRID_HELP)]
    Grid(GridArgs),
    /// Merge the parts of a sharded grid (`grid --shard I/N --json PART`) into the unsharded
    /// run's JSON (and pictures).
    GridMerge(GridMergeArgs),
    /// Draw one scenario with every planner's trajectory (the paper's Fig. 1), or with
    /// --distribution STEP the 9 return distributions at one IQN decision (Fig. 5).
    Render(RenderArgs),
    /// Time planners on the observations of real episodes (the same observations for all)
    /// and print median, p99 and max nanoseconds per decision.
    Bench(BenchArgs),
    /// Write test-case scenarios to a scenario file ({"scenarios": [...]}, the layout of
    /// ../shared/reference/paper_protocol/).
    Scenarios {
        /// Test case.
        #[arg(long, value_enum, required_unless_present = "multi")]
        case: Option<CaseArg>,
        /// The multi-vessel protocol's scenarios instead (the authors' ICRA 2024
        /// run_experiments.py: one numpy RandomState(SEED) through the schedules 3/4/4,
        /// 4/5/5, 5/6/6, 6/7/7, 7/8/8 vessels/cores/obstacles, 40 m start-goal, --episodes
        /// each; theirs: seed 3, 100), in the layout of eval_scenarios_multi.json, with the
        /// initial velocities reset() leaves.
        #[arg(long, conflicts_with = "case")]
        multi: bool,
        /// Number of scenarios (the paper stream has 500 per case); with --multi, per schedule.
        #[arg(long, default_value_t = 500)]
        episodes: usize,
        #[command(flatten)]
        source: SourceArgs,
        /// Output file.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run a semihosting firmware image (e.g. the profile_decide example) in QEMU under the
    /// cycle model: its output, then the optimistic and pessimistic cycles of each region
    /// between its `eddy_decide_begin` / `eddy_decide_end` markers.
    Cycles {
        /// The ELF image.
        image: PathBuf,
        /// Flash wait states of the pessimistic model (default: 5, the STM32F407 at 168 MHz
        /// with its ART caches simulated from cold); 0 compares the core's costs with
        /// figures published at 0 wait states (scripts/coremark/). The optimistic model has
        /// every flash access hit either way.
        #[arg(long, value_name = "N")]
        flash_wait: Option<u64>,
    },
    /// Draw the distorted fraction sets of risk rules (the paper's 32 taus through each
    /// rule; an adaptive rule at a few distances to the nearest return): RESULTS.md's figure.
    #[command(after_long_help = eddy_sim::planner_spec::RISK_HELP)]
    RiskFigure {
        /// A rule as `risk=` takes it (e.g. wang:-0.75, pow:-2..0); repeat for several.
        #[arg(long = "risk", required = true, value_name = "RULE", value_parser = parse_risk_arg)]
        rules: Vec<(String, eddy_core::Risk)>,
        /// Output picture (.svg or .png).
        #[arg(long)]
        out: PathBuf,
    },
    /// Merge the parts of a sharded evaluation (`eval --shard I/N --json PART`) into the
    /// unsharded run's tables and JSON (equal bit for bit but for the wall-clock decision times).
    Merge(cluster::MergeArgs),
    /// Write a Slurm array batch script or a Kubernetes Indexed Job that runs an evaluation in
    /// shards, one per array index (README, "Running on a cluster").
    Cluster(cluster::ClusterArgs),
    /// Weight file conversions.
    Weights {
        #[command(subcommand)]
        command: WeightsCommand,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = select_kernels_from_env() {
        eprintln!("eddy-sim: error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Eval(args) => match args.scenarios.as_deref().map(|p| (p, eval_multi::is_multi_file(p))) {
            Some((_, Err(e))) => Err(e),
            Some((path, Ok(true))) => eval_multi::eval_multi(&args, path),
            _ => eval::eval(args),
        },
        Command::Grid(args) => grid::grid(args),
        Command::GridMerge(args) => grid::grid_merge(args),
        Command::Render(args) => render(args),
        Command::Bench(args) => bench(args),
        Command::Cycles { image, flash_wait } => cycles(&image, flash_wait),
        Command::RiskFigure { rules, out } => {
            eddy_plot::risk_figure::draw(&rules, &out).map_err(|e| Box::new(e) as Failure).map(|()| {
                println!("wrote {}", out.display());
            })
        }
        Command::Merge(args) => cluster::merge(&args),
        Command::Cluster(args) => {
            // The evaluation must parse as one shard's command here, not fail on the cluster.
            let shard = ["--shard".into(), format!("0/{}", args.shards), "--json".into(), "part.json".into()];
            match Cli::try_parse_from(
                ["eddy-sim", "eval"].into_iter().map(String::from).chain(args.eval.clone()).chain(shard),
            ) {
                Ok(_) => cluster::write_job(&args),
                Err(e) => Err(format!("the evaluation after `--` does not parse: {e}").into()),
            }
        }
        Command::Scenarios { case: Some(case), multi: false, episodes, source, out } => {
            write_scenarios(case, episodes, source, &out)
        }
        Command::Scenarios { episodes, source, out, .. } => write_multi_scenario_file(episodes, source, &out),
        Command::Weights { command: WeightsCommand::ImportJson { arch, input, out } } => {
            import_json(arch, &input, &out)
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eddy-sim: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn import_json(arch: ArchArg, input: &Path, out: &Path) -> Result<(), Failure> {
    let arch = match arch {
        ArchArg::Iqn => Architecture::Iqn,
        ArchArg::Dqn => Architecture::Dqn,
        ArchArg::MultiIqn => Architecture::MultiIqn,
        ArchArg::MultiDqn => Architecture::MultiDqn,
    };
    let bytes = weights_io::import_json(input, arch)?;
    weights_io::write_atomic(out, &bytes)?;
    eprintln!("wrote {} ({} bytes, {arch:?})", out.display(), bytes.len());
    Ok(())
}

fn cycles(image: &Path, flash_wait: Option<u64>) -> Result<(), Failure> {
    let (output, decisions) = match flash_wait {
        None => eddy_hil::qemu::profile_cycles(image, &QemuOptions::default())?,
        Some(_) => eddy_hil::qemu::profile_with(
            image,
            &QemuOptions::default(),
            eddy_hil::cycles::models_with_flash_wait(flash_wait),
        )?,
    };
    print!("{output}");
    if let Some(wait) = flash_wait {
        println!("(pessimistic model at {wait} flash wait states)");
    }
    println!(
        "| region | instructions | cycles optimistic | cycles pessimistic | of which flash wait states | unresolved loads |"
    );
    println!("|---:|---:|---:|---:|---:|---:|");
    for (i, d) in decisions.iter().enumerate() {
        println!(
            "| {i} | {} | {} | {} | {} | {} |",
            d.instructions, d.optimistic, d.pessimistic, d.flash_stall, d.unresolved_loads
        );
    }
    Ok(())
}

fn bench(args: BenchArgs) -> Result<(), Failure> {
    let planners: Vec<LoadedPlanner> = args.planners.iter().map(LoadedPlanner::load).collect::<Result<_, _>>()?;
    let scenarios = match &args.scenarios {
        Some(path) => load_scenarios(path)?.scenarios,
        None => {
            let mut all = Vec::new();
            for case in &args.cases {
                all.extend(generated(*case, args.episodes, args.source)?);
            }
            all
        }
    };
    let driver = planners.first().ok_or("no planner")?;
    let observations = replay::record_observations(driver, &scenarios, mode_of(args.mode))?;
    eprintln!("{} observations from {} episodes driven by {}", observations.len(), scenarios.len(), driver.spec.text);
    let mut out = std::io::stdout().lock();
    // Room for " [baseline]" when the rows are per kernel set.
    let label_extra = if args.kernels.is_empty() { 0 } else { 3 + "baseline".len() };
    let width = planners.iter().map(|p| p.spec.text.len() + label_extra).max().unwrap_or(7).max(7);
    writeln!(out, "| {:width$} | decisions | median (ns) | p99 (ns) | max (ns) |", "planner")?;
    writeln!(out, "|{}|---:|---:|---:|---:|", "-".repeat(width + 2))?;
    let mut rows = Vec::new();
    let bar = ProgressBar::new(planners.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("timing [{bar:30}] {pos}/{len} planners: {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let in_use = eddy_core::kernels::active();
    let kernel_sets = if args.kernels.is_empty() { vec![in_use] } else { args.kernels.clone() };
    eprintln!("IQN kernels: {}", kernel_sets.iter().map(|k| k.name()).collect::<Vec<_>>().join(", "));
    for planner in &planners {
        for &kernels in &kernel_sets {
            eddy_core::kernels::select(kernels).map_err(|e| e.to_string())?;
            bar.set_message(planner.spec.text.clone());
            let t = replay::time_planner(planner, &observations, 200)?;
            let label = if args.kernels.is_empty() {
                planner.spec.text.clone()
            } else {
                format!("{} [{}]", planner.spec.text, kernels.name())
            };
            writeln!(out, "| {label:width$} | {} | {} | {} | {} |", t.decisions, t.median_ns, t.p99_ns, t.max_ns)?;
            rows.push(serde_json::json!({
                "planner": planner.spec.text, "kernels": kernels.name(), "decisions": t.decisions,
                "median_ns": t.median_ns, "p99_ns": t.p99_ns, "max_ns": t.max_ns,
            }));
        }
        bar.inc(1);
    }
    eddy_core::kernels::select(in_use).map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&serde_json::json!({ "planners": rows }))?)
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn render(args: RenderArgs) -> Result<(), Failure> {
    let mode = mode_of(args.mode);
    if let Some(path) = &args.scenarios
        && eval_multi::is_multi_file(path)?
    {
        return eval_multi::render_multi_file(&args, path);
    }
    let scenario = match (&args.scenarios, args.case) {
        (Some(path), _) => {
            let set = load_scenarios(path)?;
            let count = set.scenarios.len();
            set.scenarios.into_iter().nth(args.index).ok_or_else(|| {
                format!("{}: --index {} but the file has {count} scenarios", path.display(), args.index)
            })?
        }
        (None, Some(case)) => generated(case, args.index + 1, args.source)?.pop().ok_or("no scenario")?,
        (None, None) => return Err("give --scenarios FILE or --case tc1|tc2".into()),
    };
    let specs: Vec<eddy_sim::planner_spec::PlannerSpec> =
        args.planners.iter().map(|p| p.parse()).collect::<Result<_, eddy_sim::planner_spec::SpecError>>()?;
    let planners: Vec<LoadedPlanner> = specs.iter().map(LoadedPlanner::load).collect::<Result<_, _>>()?;
    if let Some(step) = args.distribution {
        let first = planners.first().ok_or("no planner")?;
        let picture = render::render_distribution(&scenario, first, mode, args.index as u64, step, &args.out)?;
        let mut order: Vec<usize> = (0..picture.q.len()).collect();
        order.sort_by(|&a, &b| picture.q[b].total_cmp(&picture.q[a]));
        let (best, second) = (order[0], order[1]);
        eprintln!(
            "wrote {}: decision {step}, phi {:.3}, action {} (greedy phi = 1 would take {}); Q[{best}] = {}, Q[{second}] = {}, gap {:e}",
            args.out.display(),
            picture.phi,
            picture.action,
            picture.greedy_action,
            picture.q[best],
            picture.q[second],
            picture.q[best] - picture.q[second]
        );
    } else {
        let records = render::render_scenario(&scenario, &planners, mode, args.index as u64, &args.out)?;
        eprintln!("wrote {}", args.out.display());
        for (planner, record) in planners.iter().zip(&records) {
            eprintln!(
                "  {}: {} after {} actions, energy {}",
                planner.spec.text,
                eddy_sim::protocol::outcome_name(record.outcome),
                record.steps,
                record.energy
            );
        }
    }
    Ok(())
}
