//! `eddy-sim`: the paper's test protocol, weight conversion and pictures, from the command line.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand, ValueEnum};
use eddy_core::{Architecture, Kernels};
use eddy_sim::harness::LoopConfig;
use eddy_sim::planner_spec::{LoadedPlanner, PlannerSpec};
use eddy_sim::protocol::{combine_json, evaluate_range, summarise, table_ii_vs_paper, tables, to_json};
use eddy_sim::scenario_file::{ScenarioSet, load_scenarios, write_scenario_list};
use eddy_sim::{Mode, Scenario, Stream, TestCase, paper, replay, test_case_scenarios, weights_io};
use eddy_sim_cli::{cluster, faulty_wire, fw_link, mav_link, render};
use indicatif::{ProgressBar, ProgressStyle};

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
        #[arg(long, value_enum)]
        case: CaseArg,
        /// Number of scenarios (the paper stream has 500 per case).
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

#[derive(Args, Debug)]
struct RenderArgs {
    /// Scenario file (eval_config.json or {"scenarios": [...]}).
    #[arg(long, value_name = "FILE", required_unless_present = "case")]
    scenarios: Option<PathBuf>,
    /// Or a test-case scenario (with --stream and --seed).
    #[arg(long, value_enum, conflicts_with = "scenarios")]
    case: Option<CaseArg>,
    #[command(flatten)]
    source: SourceArgs,
    /// Scenario index in the file (or in the test case for --case).
    #[arg(long, default_value_t = 0)]
    index: usize,
    /// Planners to draw (SPEC as for eval). With --distribution, the first must be iqn:.
    #[arg(long = "planner", required = true, value_name = "SPEC")]
    planners: Vec<PlannerSpec>,
    /// Output picture, .png or .svg.
    #[arg(long, value_name = "FIG")]
    out: PathBuf,
    /// Draw the return distributions of the first planner's decision number STEP (0-based).
    #[arg(long, value_name = "STEP")]
    distribution: Option<u32>,
    /// World semantics.
    #[arg(long, value_enum, default_value = "compat")]
    mode: ModeArg,
}

#[derive(Args, Debug)]
struct BenchArgs {
    /// Planners to time (SPEC as for eval). The observations come from episodes driven by
    /// the first one.
    #[arg(long = "planner", required = true, value_name = "SPEC")]
    planners: Vec<PlannerSpec>,
    /// Scenario file whose episodes give the observations.
    #[arg(long, value_name = "FILE", required_unless_present = "cases")]
    scenarios: Option<PathBuf>,
    /// Or test-case scenarios (with --stream, --seed, --episodes).
    #[arg(long = "case", value_enum, conflicts_with = "scenarios")]
    cases: Vec<CaseArg>,
    /// Scenarios per test case for --case.
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    #[command(flatten)]
    source: SourceArgs,
    /// World semantics for the recorded episodes.
    #[arg(long, value_enum, default_value = "compat")]
    mode: ModeArg,
    /// Write `{"planners": [{"planner", "kernels", "decisions", "median_ns", "p99_ns", "max_ns"}, ...]}`.
    #[arg(long, value_name = "OUT")]
    json: Option<PathBuf>,
    /// Time every planner on each of these IQN kernel sets in turn (comma-separated:
    /// baseline, avx2, avx512; default: the one in use, see EDDY_KERNELS). A set this CPU
    /// lacks is an error.
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_parser = parse_kernels)]
    kernels: Vec<Kernels>,
}

/// The `--help` note on `EDDY_KERNELS`.
const KERNELS_HELP: &str = "Environment: EDDY_KERNELS=baseline|avx2|avx512 runs every IQN forward pass on \
those kernels (default: the fastest this CPU has; all give the same bits). A set this CPU lacks is refused.";

/// `baseline`, `avx2` or `avx512`.
fn parse_kernels(text: &str) -> Result<Kernels, String> {
    Kernels::from_name(text).ok_or_else(|| format!("`{text}` is not one of baseline, avx2, avx512"))
}

/// Applies `EDDY_KERNELS`, if set: refused if this CPU lacks the kernels named.
fn select_kernels_from_env() -> Result<(), String> {
    let Some(name) = std::env::var_os("EDDY_KERNELS") else { return Ok(()) };
    let name = name.to_string_lossy();
    let kernels = parse_kernels(&name).map_err(|e| format!("EDDY_KERNELS: {e}"))?;
    eddy_core::kernels::select(kernels).map_err(|e| format!("EDDY_KERNELS={name}: {e}"))
}

#[derive(Subcommand, Debug)]
enum WeightsCommand {
    /// Convert a JSON state dict (`{name: {"shape", "data"}}`, as in ../shared/reference) to
    /// eddy-core's `.eddy` format.
    ImportJson {
        /// Network architecture.
        #[arg(long, value_enum)]
        arch: ArchArg,
        /// The JSON state dict.
        #[arg(long)]
        input: PathBuf,
        /// Output `.eddy` file.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ArchArg {
    Iqn,
    Dqn,
}

/// Where --case scenarios come from.
#[derive(Args, Debug, Clone, Copy)]
struct SourceArgs {
    /// The scenario stream for --case: `paper` is the paper's own (numpy RandomState(SEED) as
    /// the authors' run_experiments.py uses it: Test Case 2 = resets 0..499, Test Case 1 =
    /// resets 500..999; at most 500 per case); `fresh` a new RandomState(SEED) per test case
    /// (how ../shared/reference/paper_protocol was drawn, seed 2026; any number); `eddy`
    /// eddy-sim's own per-episode generator (the authors' rules on another stream).
    #[arg(long, value_enum, default_value = "paper")]
    stream: StreamArg,
    /// Seed of the stream (the paper's: 15).
    #[arg(long, default_value_t = 15)]
    seed: u64,
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum StreamArg {
    /// The paper's own scenarios (numpy, both cases on one stream).
    Paper,
    /// A fresh numpy stream per test case.
    Fresh,
    /// eddy-sim's own generator.
    Eddy,
}

impl StreamArg {
    fn stream(self) -> Stream {
        match self {
            StreamArg::Paper => Stream::Paper,
            StreamArg::Fresh => Stream::Fresh,
            StreamArg::Eddy => Stream::Eddy,
        }
    }
}

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
enum CaseArg {
    Tc1,
    Tc2,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ModeArg {
    /// The authors' semantics, quirks included (comparable with the paper).
    Compat,
    /// Physically correct sonar and collision.
    Strict,
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// A planner: apf, ba, dqn:WEIGHTS or iqn:WEIGHTS[,phi=adaptive|VALUE][,taus=paper|grid|random:SEED][,quant]
    /// (`,quant`: eddy-core's 12-bit integer IQN); for IQN, risk=MEASURE:ETA or risk=MEASURE:NEAR..FAR[@RANGE]
    /// in place of phi= (cvar, wang, cpw, pow; see the end of --help); prefix fw: to run it inside the firmware on an
    /// emulated Cortex-M4 (QEMU), mav: for the same over MAVLink with eddy-sim as the autopilot. Repeat for several.
    #[arg(long = "planner", required = true, value_name = "SPEC", value_parser = parse_entry)]
    planners: Vec<Entry>,
    /// Test case(s): tc1 (4 cores, 6 obstacles), tc2 (8 cores, 10 obstacles); scenarios from
    /// --stream (default: the paper's own) with --seed (default 15, the paper's).
    #[arg(long = "case", value_enum, conflicts_with = "scenarios", required_unless_present = "scenarios")]
    cases: Vec<CaseArg>,
    /// Scenarios per test case (the first N of the stream).
    #[arg(long, default_value_t = 500)]
    episodes: usize,
    #[command(flatten)]
    source: SourceArgs,
    /// A scenario file instead of generated scenarios (eval_config.json or {"scenarios": [...]}).
    #[arg(long, value_name = "FILE")]
    scenarios: Option<PathBuf>,
    /// World semantics.
    #[arg(long, value_enum, default_value = "compat")]
    mode: ModeArg,
    /// Write every episode and the summaries as JSON.
    #[arg(long, value_name = "OUT")]
    json: Option<PathBuf>,
    /// Worker threads (results do not depend on it).
    #[arg(long, default_value_t = default_threads())]
    threads: usize,
    /// Decision budget in milliseconds; slower decisions are counted as overruns.
    #[arg(long, default_value_t = 20.0, value_parser = parse_budget)]
    budget_ms: f64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Put a faulty wire between eddy-sim and every fw: board: `none` or per-byte rates
    /// drop=R,flip=R,dup=R,delay=R,silence=R[,silence-bytes=N][,delay-frames=N]
    /// (RELIABILITY.md, section 9). Prints what the wire did and the host's fallbacks.
    #[arg(long, value_name = "SPEC", value_parser = parse_faults)]
    faults: Option<faulty_wire::FaultSpec>,
    /// Seed of the faults (each episode's come from this seed and the episode's index).
    #[arg(long, default_value_t = 1, requires = "faults")]
    fault_seed: u64,
    /// A decision's deadline over the faulty wire, in request frames (first + retransmissions).
    #[arg(long, default_value_t = 3, requires = "faults", value_parser = clap::value_parser!(u32).range(1..=64))]
    link_attempts: u32,
    /// For fw: planners, estimate every decision's Cortex-M4 cycles from QEMU's execution log
    /// (optimistic and pessimistic models, firmware/README.md "Counting cycles") and print
    /// Table III on the board in cycles; slower emulation.
    #[arg(long)]
    cycles: bool,
    /// Evaluate slice I of N of every scenario set (0 <= I < N; contiguous, in order) and write
    /// it with --json as a part for `eddy-sim merge` (host planners only).
    #[arg(long, value_name = "I/N", requires = "json")]
    shard: Option<eddy_sim::shard::Shard>,
}

fn parse_faults(text: &str) -> Result<faulty_wire::FaultSpec, String> {
    text.parse().map_err(|e: faulty_wire::FaultSpecError| e.to_string())
}

/// A planner on the command line: on the host, or inside the firmware (`fw:SPEC`).
#[derive(Clone, Debug)]
enum Entry {
    Host(PlannerSpec),
    Firmware { text: String, spec: PlannerSpec },
}

fn parse_entry(text: &str) -> Result<Entry, String> {
    // `mav:SPEC` is a firmware entry too, run over MAVLink (its text keeps the prefix).
    match fw_link::parse_fw_spec(text).or_else(|| mav_link::parse_mav_spec(text)) {
        Some(inner) => Ok(Entry::Firmware { text: text.to_owned(), spec: inner.map_err(|e| e.to_string())? }),
        None => text.parse().map(Entry::Host).map_err(|e: eddy_sim::planner_spec::SpecError| e.to_string()),
    }
}

fn parse_risk_arg(text: &str) -> Result<(String, eddy_core::Risk), String> {
    eddy_sim::planner_spec::parse_risk(text).map(|r| (text.to_owned(), r)).map_err(|e| format!("`{text}`: {e}"))
}

/// A decision budget: a finite number of milliseconds above 0 (at most a day).
fn parse_budget(text: &str) -> Result<f64, String> {
    let ms: f64 = text.parse().map_err(|_| format!("`{text}` is not a number of milliseconds"))?;
    if ms.is_finite() && ms > 0.0 && ms <= 86_400_000.0 {
        Ok(ms)
    } else {
        Err(format!("the budget must be a finite number of milliseconds in (0, 86400000], not {text}"))
    }
}

fn default_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

type Failure = Box<dyn std::error::Error>;

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Err(e) = select_kernels_from_env() {
        eprintln!("eddy-sim: error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match cli.command {
        Command::Eval(args) => eval(args),
        Command::Render(args) => render(args),
        Command::Bench(args) => bench(args),
        Command::Cycles { image } => cycles(&image),
        Command::RiskFigure { rules, out } => {
            eddy_sim_cli::risk_figure::draw(&rules, &out).map_err(|e| Box::new(e) as Failure).map(|()| {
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
        Command::Scenarios { case, episodes, source, out } => write_scenarios(case, episodes, source, &out),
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
    };
    let bytes = weights_io::import_json(input, arch)?;
    weights_io::write_atomic(out, &bytes)?;
    eprintln!("wrote {} ({} bytes, {arch:?})", out.display(), bytes.len());
    Ok(())
}

fn mode_of(arg: ModeArg) -> Mode {
    match arg {
        ModeArg::Compat => Mode::Compat,
        ModeArg::Strict => Mode::Strict,
    }
}

fn test_case(case: CaseArg) -> (&'static str, TestCase) {
    match case {
        CaseArg::Tc1 => ("Test Case 1 (4 cores, 6 obstacles)", TestCase::Tc1),
        CaseArg::Tc2 => ("Test Case 2 (8 cores, 10 obstacles)", TestCase::Tc2),
    }
}

/// Table III on the board, in cycles: per fw: planner, the board's instruction count and the
/// cycle model's optimistic and pessimistic estimates, milliseconds at 168 MHz, the margin
/// to the 20 ms budget and the overruns, judged in cycles.
fn cycle_table(title: &str, rows: &[(String, fw_link::CostSummary, eddy_sim_cli::cycles::CycleSummary)]) -> String {
    use std::fmt::Write as _;
    let budget = f64::from(fw_link::BUDGET_CYCLES);
    let ms = |c: f64| c / eddy_sim_cli::cycles::MCU_HZ * 1e3;
    let mut out = format!(
        "Table III on the board (cycles; STM32F407 at 168 MHz, budget {} cycles = 20 ms; model: firmware/README.md, \
         Counting cycles): {title}\n\n",
        fw_link::BUDGET_CYCLES
    );
    out.push_str(
        "| planner | decisions | instr. mean / max (board) | instr. mean / max (log) | cycles optimistic mean / max \
         | cycles pessimistic mean / max | ms at 168 MHz, pessimistic mean / max | margin at max (opt. / pess.) \
         | over budget (opt. / pess.) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for (name, board, c) in rows {
        let _ = writeln!(
            out,
            "| {name} | {} | {:.0} / {} | {:.0} / {} | {:.0} / {} | {:.0} / {} | {:.2} / {:.2} | {:+.0} % / {:+.0} % | {} / {} |",
            c.decisions,
            board.mean,
            board.max,
            c.instructions_mean,
            c.instructions_max,
            c.optimistic_mean,
            c.optimistic_max,
            c.pessimistic_mean,
            c.pessimistic_max,
            ms(c.pessimistic_mean),
            ms(c.pessimistic_max as f64),
            100.0 * (1.0 - c.optimistic_max as f64 / budget),
            100.0 * (1.0 - c.pessimistic_max as f64 / budget),
            c.overruns_optimistic,
            c.overruns_pessimistic,
        );
    }
    out
}

fn cycles(image: &Path) -> Result<(), Failure> {
    let (output, decisions) = fw_link::profile_cycles(image, &fw_link::QemuOptions::default())?;
    print!("{output}");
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

fn generated(case: CaseArg, episodes: usize, source: SourceArgs) -> Result<Vec<Scenario>, Failure> {
    Ok(test_case_scenarios(test_case(case).1, source.stream.stream(), source.seed, episodes)?)
}

fn source_name(source: SourceArgs) -> String {
    format!("{} stream, seed {}", source.stream.stream().name(), source.seed)
}

fn write_scenarios(case: CaseArg, episodes: usize, source: SourceArgs, out: &Path) -> Result<(), Failure> {
    let set = ScenarioSet {
        description: Some(format!(
            "{episodes} scenarios of {}, the paper's test setting (start (5,5), goal (45,45), heading pi/4, \
             speed 0, N=5, boundary on), {}",
            test_case(case).0,
            source_name(source)
        )),
        scenarios: generated(case, episodes, source)?,
    };
    write_scenario_list(out, &set)?;
    eprintln!("wrote {} ({episodes} scenarios)", out.display());
    Ok(())
}

fn render(args: RenderArgs) -> Result<(), Failure> {
    let mode = mode_of(args.mode);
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
    let planners: Vec<LoadedPlanner> = args.planners.iter().map(LoadedPlanner::load).collect::<Result<_, _>>()?;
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

/// What of an evaluation's command decides its results (for `merge`'s check of parts; the
/// mode, weights and scenario files are compared by content as well).
fn command_line(args: &EvalArgs, labels: &[String]) -> String {
    let mut line = String::from("eddy-sim eval");
    for label in labels {
        line.push_str(&format!(" --planner {label}"));
    }
    match &args.scenarios {
        Some(path) => line.push_str(&format!(" --scenarios {}", path.display())),
        None => {
            for case in &args.cases {
                line.push_str(if *case == CaseArg::Tc1 { " --case tc1" } else { " --case tc2" });
            }
            let (stream, seed) = (args.source.stream.stream().name(), args.source.seed);
            line.push_str(&format!(" --episodes {} --stream {stream} --seed {seed}", args.episodes));
        }
    }
    line + &format!(" --budget-ms {}", args.budget_ms)
}

fn eval(args: EvalArgs) -> Result<(), Failure> {
    let mode = mode_of(args.mode);
    if args.faults.is_some() && !args.planners.iter().any(|e| matches!(e, Entry::Firmware { .. })) {
        return Err("--faults puts a faulty wire between eddy-sim and a board: it needs a fw:SPEC planner".into());
    }
    let labels: Vec<String> = args
        .planners
        .iter()
        .map(|e| match e {
            Entry::Host(spec) => spec.text.clone(),
            Entry::Firmware { text, .. } => text.clone(),
        })
        .collect();
    // Host planners, with their position in the user's list.
    let mut host: Vec<(usize, LoadedPlanner)> = Vec::new();
    for (position, entry) in args.planners.iter().enumerate() {
        if let Entry::Host(spec) = entry {
            host.push((position, LoadedPlanner::load(spec)?));
        }
    }
    let host_planners: Vec<LoadedPlanner> = host.iter().map(|(_, p)| p.clone()).collect();
    let mut part = match args.shard {
        Some(_) if args.faults.is_some() || args.cycles || host.len() < labels.len() => {
            return Err("--shard runs host planners only (not fw:/mav: planners, --faults or --cycles)".into());
        }
        Some(shard) => Some(cluster::part_info(shard, command_line(&args, &labels), mode, &host_planners)?),
        None => None,
    };
    // (title, scenarios, the paper's test case when these are the paper's own scenarios)
    let mut sets: Vec<(String, Vec<Scenario>, Option<TestCase>)> = Vec::new();
    if let Some(path) = &args.scenarios {
        sets.push((path.display().to_string(), load_scenarios(path)?.scenarios, None));
    } else {
        for case in &args.cases {
            let (name, tc) = test_case(*case);
            let scenarios = generated(*case, args.episodes, args.source)?;
            let papers = args.source.stream == StreamArg::Paper
                && args.source.seed == paper::PAPER_SEED
                && args.episodes == paper::PAPER_EPISODES;
            sets.push((
                format!("{name}, {} scenarios, {}", args.episodes, source_name(args.source)),
                scenarios,
                papers.then_some(tc),
            ));
        }
    }
    // With --shard: each set's slice (and its first scenario's number); the whole set is hashed.
    let mut firsts = vec![0; sets.len()];
    if let Some(part) = &mut part {
        for ((title, scenarios, paper_case), first) in sets.iter_mut().zip(&mut firsts) {
            let range =
                part.add_set(title, paper_case.map(|c| if c == TestCase::Tc1 { "tc1" } else { "tc2" }), scenarios);
            *first = range.start;
            *scenarios = scenarios.drain(range).collect();
            *paper_case = None; // Table II beside the paper's: for the whole set, by merge
        }
    }
    let config = LoopConfig { budget: Duration::from_secs_f64(args.budget_ms / 1e3), ..LoopConfig::default() };
    let mut all_json = Vec::new();
    let mut stdout = std::io::stdout().lock();
    for (k, (title, scenarios, paper_case)) in sets.iter().enumerate() {
        let shown = match &part {
            Some(p) => {
                format!("{title}, shard {} (scenarios {}..{})", p.shard(), firsts[k], firsts[k] + scenarios.len())
            }
            None => title.clone(),
        };
        let bar = if args.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new((host_planners.len() * scenarios.len()) as u64)
        };
        bar.set_style(
            ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} episodes, {per_sec}, eta {eta}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_message(title.split(',').next().unwrap_or("eval").to_owned());
        let mut results = evaluate_range(&host_planners, scenarios, firsts[k], mode, &config, args.threads, &|done| {
            bar.set_position(done as u64)
        })?;
        bar.finish_and_clear();
        for r in results.iter_mut() {
            r.planner = host[r.planner].0;
        }
        let mut boards = vec![None; labels.len()];
        let mut cycle_rows = Vec::new();
        for (position, entry) in args.planners.iter().enumerate() {
            if let Entry::Firmware { text, spec } = entry {
                let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(scenarios.len() as u64) };
                bar.set_style(
                    ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} episodes in QEMU, {per_sec}, eta {eta}")
                        .unwrap_or_else(|_| ProgressStyle::default_bar())
                        .progress_chars("=> "),
                );
                bar.set_message(text.clone());
                let progress = |done: usize| bar.set_position(done as u64);
                let qemu = fw_link::QemuOptions { cycles: args.cycles, ..fw_link::QemuOptions::default() };
                let is_mav = text.starts_with(mav_link::MAV_PREFIX);
                let (fw, wire) = match args.faults {
                    None if is_mav => {
                        (mav_link::evaluate_mav(spec, scenarios, mode, &config, args.threads, &qemu, &progress)?, None)
                    }
                    None => {
                        (fw_link::evaluate_fw(spec, scenarios, mode, &config, args.threads, &qemu, &progress)?, None)
                    }
                    Some(_) if is_mav => {
                        return Err(format!("--faults applies to fw: planners, not to {text}").into());
                    }
                    Some(faults) => {
                        let options = faulty_wire::WireOptions {
                            faults,
                            seed: args.fault_seed,
                            policy: faulty_wire::LinkPolicy { attempts: args.link_attempts },
                        };
                        let (fw, report) = faulty_wire::evaluate_over_wire(
                            spec,
                            scenarios,
                            mode,
                            &config,
                            args.threads,
                            &qemu,
                            &options,
                            &progress,
                        )?;
                        (fw, Some(report))
                    }
                };
                bar.finish_and_clear();
                results.extend(fw.results(position));
                let mut board = fw.cost_json();
                if let Some(report) = wire {
                    writeln!(stdout, "{text}: {}", report.text())?;
                    board["wire"] = report.json();
                }
                if let Some(c) = fw.cycle_summary() {
                    cycle_rows.push((text.clone(), fw.summary(), c));
                }
                // Over MAVLink the board reports no per-decision cost: no board row.
                if !is_mav {
                    boards[position] = Some(board);
                }
            }
        }
        results.sort_by_key(|r| (r.planner, r.scenario));
        if let Some(part) = &mut part {
            part.set_results(k, &results);
        }
        let mut summaries = summarise(&labels, &results);
        for (summary, board) in summaries.iter_mut().zip(boards) {
            summary.board = board;
        }
        let mode_name = if mode == Mode::Compat { "compat" } else { "strict" };
        if let Some(case) = paper_case {
            let rows: Vec<_> = args
                .planners
                .iter()
                .map(|e| match e {
                    Entry::Host(spec) | Entry::Firmware { spec, .. } => paper::paper_row(*case, &spec.kind),
                })
                .collect();
            let note = if mode == Mode::Compat { "" } else { " (the paper's numbers are compat-mode ones)" };
            writeln!(stdout, "{}", table_ii_vs_paper(&format!("{title}, {mode_name} mode{note}"), &summaries, &rows))?;
        }
        writeln!(stdout, "{}", tables(&format!("{shown}, {mode_name} mode"), &summaries))?;
        if !cycle_rows.is_empty() {
            writeln!(stdout, "{}", cycle_table(&format!("{title}, {mode_name} mode"), &cycle_rows))?;
        }
        all_json
            .push((title.clone(), to_json(&labels, &results, &summaries, (sets.len() > 1).then_some(title.as_str()))));
    }
    if let Some(path) = &args.json {
        let mut value = combine_json(all_json.into_iter().map(|(_, v)| v).collect());
        if let Some(part) = &part {
            part.attach(&mut value)?;
        }
        std::fs::write(path, serde_json::to_string(&value)?).map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}
