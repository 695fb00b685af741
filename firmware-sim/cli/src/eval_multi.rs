//! `eddy-sim eval --scenarios FILE` with a multi-vessel scenario file (the layout of
//! `eval_scenarios_multi.json`): the authors' ICRA 2024 protocol. Every planner on every
//! scenario through `eddy_sim::multi::evaluate_multi` (the episode pool), a table per
//! schedule (`config_index`) with the authors' rows beside when `--reference` gives their
//! results file, and `--json` with every episode's vessels.

use std::path::Path;

use eddy_sim::multi::{MultiLoadedPlanner, MultiRun, MultiSummary, evaluate_multi, load_multi_scenarios, summarize};
use serde_json::{Value, json};

use crate::args::{Entry, EvalArgs, Failure, RenderArgs, mode_of};
use crate::eval::progress_bar;

/// Whether `path` holds multi-vessel scenarios (entries with a `scenario` of the authors'
/// `episode_data()` layout: `env` and `robots`).
pub(crate) fn is_multi_file(path: &Path) -> Result<bool, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let Ok(v) = serde_json::from_str::<Value>(&text) else { return Ok(false) };
    let first = v.get("scenarios").and_then(Value::as_array).and_then(|s| s.first()).cloned();
    Ok(first
        .and_then(|e| e.get("scenario").cloned())
        .is_some_and(|s| s.get("robots").is_some() && s.get("env").is_some()))
}

fn rate(x: f64) -> String {
    if x.is_nan() { "-".into() } else { format!("{x:.3}") }
}

fn num(x: f64) -> String {
    if x.is_nan() { "-".into() } else { format!("{x:.2}") }
}

fn row(label: &str, s: &MultiSummary) -> String {
    format!(
        "| {label} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.3} / {:.2} |",
        s.episodes,
        rate(s.success_rate),
        rate(s.goal_rate),
        rate(s.collision_rate),
        rate(s.timeout_rate),
        num(s.avg_time),
        num(s.avg_energy),
        num(s.avg_discounted_reward),
        num(s.mean_steps),
        s.decision_ms.0,
        s.decision_ms.1
    )
}

/// The authors' summary rows of schedule `ci` from their results file.
fn reference_rows(reference: &Value, ci: u64) -> Vec<String> {
    let Some(rows) = reference.get("summary").and_then(Value::as_array) else { return Vec::new() };
    rows.iter()
        .filter(|r| r.get("config_index").and_then(Value::as_u64) == Some(ci))
        .map(|r| {
            let f = |k: &str| r.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            let s = MultiSummary {
                episodes: r.get("episodes").and_then(Value::as_u64).unwrap_or(0) as usize,
                success_rate: f("success_rate"),
                goal_rate: f("robot_goal_rate"),
                collision_rate: f("robot_collision_rate"),
                timeout_rate: f("robot_timeout_rate"),
                avg_time: f("avg_time_s"),
                avg_energy: f("avg_energy"),
                avg_discounted_reward: f("avg_discounted_reward"),
                mean_steps: f("mean_episode_steps"),
                decision_ms: (f("decision_ms_mean"), f("decision_ms_max")),
            };
            row(&format!("authors' {}", r.get("agent").and_then(Value::as_str).unwrap_or("?")), &s)
        })
        .collect()
}

pub(crate) fn eval_multi(args: &EvalArgs, path: &Path) -> Result<(), Failure> {
    if args.shard.is_some() || args.faults.is_some() || args.cycles {
        return Err("a multi-vessel evaluation runs host planners only (no --shard, --faults or --cycles yet)".into());
    }
    let mut planners = Vec::new();
    for entry in &args.planners {
        if matches!(entry, Entry::Board(_) | Entry::Ros(_)) {
            return Err(format!(
                "planner `{}`: the boards and the ROS 2 node do not run the multi-vessel planners yet",
                entry.label()
            )
            .into());
        }
        planners.push(MultiLoadedPlanner::load(entry.label())?);
    }
    let entries = load_multi_scenarios(path).map_err(|e| e.to_string())?;
    let reference: Option<Value> = match &args.reference {
        Some(p) => {
            let t = std::fs::read_to_string(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            Some(serde_json::from_str(&t).map_err(|e| format!("{}: {e}", p.display()))?)
        }
        None => None,
    };
    let mode = mode_of(args.mode);
    let bar = progress_bar(args.quiet, planners.len() * entries.len(), "episodes");
    bar.set_message("multi-vessel");
    let runs = evaluate_multi(&planners, &entries, mode, args.threads, &|done| bar.set_position(done as u64))?;
    bar.finish_and_clear();

    let mut schedules: Vec<u64> = entries.iter().map(|e| e.config_index.unwrap_or(0)).collect();
    schedules.sort_unstable();
    schedules.dedup();
    println!("# {} ({} scenarios, {} mode)\n", path.display(), entries.len(), mode.name());
    let mut summary_json = Vec::new();
    for &ci in &schedules {
        let Some(first) = entries.iter().find(|e| e.config_index.unwrap_or(0) == ci) else { continue };
        let s = &first.scenario;
        println!(
            "## Schedule {ci}: {} vessels, {} cores, {} obstacles\n",
            s.vessels.len(),
            s.env.cores.len(),
            s.env.obstacles.len()
        );
        println!(
            "| planner | episodes | success (all vessels) | vessel goal rate | collision rate | timeout rate | avg time s | avg energy | avg discounted reward | mean steps | decision ms mean / max |"
        );
        println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
        for (p, loaded) in planners.iter().enumerate() {
            let episodes: Vec<_> = runs
                .iter()
                .filter(|r| {
                    r.planner == p && entries.get(r.scenario).is_some_and(|e| e.config_index.unwrap_or(0) == ci)
                })
                .map(|r| &r.episode)
                .collect();
            let s = summarize(&episodes);
            println!("{}", row(&loaded.text, &s));
            summary_json.push(json!({
                "config_index": ci, "planner": loaded.text, "episodes": s.episodes, "success_rate": s.success_rate,
                "robot_goal_rate": s.goal_rate, "robot_collision_rate": s.collision_rate,
                "robot_timeout_rate": s.timeout_rate, "avg_time_s": s.avg_time, "avg_energy": s.avg_energy,
                "avg_discounted_reward": s.avg_discounted_reward, "mean_episode_steps": s.mean_steps,
                "decision_ms_mean": s.decision_ms.0, "decision_ms_max": s.decision_ms.1,
            }));
        }
        if let Some(reference) = &reference {
            for line in reference_rows(reference, ci) {
                println!("{line}");
            }
        }
        println!();
    }
    if let Some(fig) = &args.figure {
        let rows: Vec<eddy_plot::multi_figure::SuccessRow> = planners
            .iter()
            .enumerate()
            .map(|(p, loaded)| {
                let points = schedules
                    .iter()
                    .filter_map(|&ci| {
                        let runs: Vec<&MultiRun> = runs
                            .iter()
                            .filter(|r| {
                                r.planner == p
                                    && entries.get(r.scenario).is_some_and(|e| e.config_index.unwrap_or(0) == ci)
                            })
                            .collect();
                        let vessels = runs.first().map(|r| r.episode.vessels.len())?;
                        Some((vessels, runs.iter().filter(|r| r.episode.success).count(), runs.len()))
                    })
                    .collect();
                (eddy_plot::render::short_label(&loaded.text), points)
            })
            .collect();
        eddy_plot::multi_figure::success_by_schedule(&rows, fig)?;
        eprintln!("wrote {}", fig.display());
    }
    if let Some(out) = &args.json {
        let episodes: Vec<Value> = runs.iter().map(|r| episode_json(r, &planners, &entries)).collect();
        let doc = json!({ "scenarios": path.display().to_string(), "mode": mode.name(), "episodes": episodes, "summary": summary_json });
        std::fs::write(out, serde_json::to_string(&doc)?)
            .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    }
    Ok(())
}

fn episode_json(
    r: &MultiRun,
    planners: &[MultiLoadedPlanner],
    entries: &[eddy_sim::multi::MultiScenarioEntry],
) -> Value {
    let entry = entries.get(r.scenario);
    json!({
        "planner": planners.get(r.planner).map_or("?", |p| p.text.as_str()),
        "scenario": r.scenario,
        "config_index": entry.and_then(|e| e.config_index),
        "episode": entry.and_then(|e| e.episode),
        "success": r.episode.success,
        "steps": r.episode.steps,
        "vessels": r.episode.vessels.iter().map(|v| json!({
            "outcome": v.outcome.name(), "steps": v.steps, "actions": v.actions,
            "time": v.time, "energy": v.energy, "discounted_reward": v.discounted_reward,
        })).collect::<Vec<_>>(),
    })
}

/// `eddy-sim render --scenarios MULTI_FILE --index K --planner SPEC --out FIG`: one episode,
/// every vessel's trajectory over the flow field.
pub(crate) fn render_multi_file(args: &RenderArgs, path: &Path) -> Result<(), Failure> {
    let [spec] = args.planners.as_slice() else {
        return Err("a multi-vessel picture shows one planner driving every vessel: give one --planner".into());
    };
    if args.distribution.is_some() {
        return Err("--distribution draws one vessel's decision: not for a multi-vessel file yet".into());
    }
    let entries = load_multi_scenarios(path).map_err(|e| e.to_string())?;
    let entry = entries.get(args.index).ok_or_else(|| {
        format!("{}: --index {} but the file has {} scenarios", path.display(), args.index, entries.len())
    })?;
    let planner = MultiLoadedPlanner::load(spec)?;
    let episode = eddy_plot::multi_figure::render_multi(
        &entry.scenario,
        &planner,
        mode_of(args.mode),
        args.index as u64,
        &args.out,
    )?;
    let outcomes: Vec<&str> = episode.vessels.iter().map(|v| v.outcome.name()).collect();
    eprintln!(
        "wrote {}: {} vessels, {} steps, success {}, outcomes {}",
        args.out.display(),
        episode.vessels.len(),
        episode.steps,
        episode.success,
        outcomes.join(", ")
    );
    Ok(())
}
