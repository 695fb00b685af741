//! `eddy-sim grid` and `eddy-sim grid-merge` (issue 28, item 2): the grid's cells
//! (`eddy_sim::grid`) -> per cell the episode pool (`evaluate_range` for the host planners,
//! `evaluate_board` for each board planner, as `eval`) with the cell's noise -> the JSON,
//! a table, the pictures (`eddy_plot::grid_figure`). Sharded runs write `eval`'s part format
//! with one scenario set per cell (`eddy_sim::shard`), merged by `grid-merge`.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::time::Duration;

use eddy_hil::{QemuOptions, evaluate_board};
use eddy_plot::grid_figure::{Curve, Heatmap, curves, heatmap};
use eddy_sim::grid::{Axis, CellResults, Grid, grid_json, pooled};
use eddy_sim::harness::LoopConfig;
use eddy_sim::protocol::{Summary, combine_json, evaluate_range, summarise, to_json};
use eddy_sim::shard::{Merger, compare};

use crate::args::{Entry, Failure, GridArgs, GridMergeArgs, mode_of};
use crate::cluster::{self, read_json};
use crate::eval::{host_planners, progress_bar};

pub(crate) fn grid(args: GridArgs) -> Result<(), Failure> {
    let mode = mode_of(args.mode);
    let grid = Grid {
        axes: args.axes(),
        scenarios_per_cell: usize::try_from(args.scenarios_per_cell)?,
        stream: args.stream.stream(),
        seed: args.seed,
    };
    let cells = grid.cells();
    let heat = heatmap_axes(&grid, args.heatmap);
    let labels: Vec<String> = args.planners.iter().map(|e| e.label().to_owned()).collect();
    if let Some(ros) = args.planners.iter().find(|e| matches!(e, Entry::Ros(_))) {
        return Err(
            format!("planner `{}`: grid runs host, fw: and mav: planners (ros: only in eval)", ros.label()).into()
        );
    }
    let (host, host_planners) = host_planners(&args.planners)?;
    let mode_text = mode.name();
    let mut part = match args.shard {
        Some(_) if host.len() < labels.len() => return Err("--shard runs host planners only (not fw:/mav:)".into()),
        Some(shard) => {
            let command = format!("eddy-sim grid {} --budget-ms {}", grid.to_json(mode_text, &labels), args.budget_ms);
            Some(cluster::part_info(shard, command, mode, &host_planners)?)
        }
        None => None,
    };
    // Every cell's scenarios first: a stream error stops the run before any episode.
    let mut sets = Vec::with_capacity(cells.len());
    for cell in &cells {
        sets.push(grid.scenarios(cell)?);
    }
    let slices: Vec<std::ops::Range<usize>> = sets
        .iter()
        .zip(&cells)
        .map(|(set, cell)| match &mut part {
            Some(part) => part.add_set(&cell.label(), None, set),
            None => 0..set.len(),
        })
        .collect();
    let episodes: usize = slices.iter().map(|r| r.len()).sum::<usize>() * labels.len();
    eprintln!(
        "{} cells x {} scenarios x {} planners = {episodes} episodes{}",
        cells.len(),
        grid.scenarios_per_cell,
        labels.len(),
        part.as_ref().map_or(String::new(), |p| format!(" (shard {})", p.shard()))
    );
    let bar = progress_bar(args.quiet, episodes, "episodes");
    let started = std::time::Instant::now();
    let qemu = QemuOptions::default();
    let mut done_before = 0u64;
    let mut out = Vec::with_capacity(cells.len());
    for (k, cell) in cells.iter().enumerate() {
        bar.set_message(format!("cell {}/{}", k + 1, cells.len()));
        let (set, range) = (&sets[k], slices[k].clone());
        let config = LoopConfig {
            budget: Duration::from_secs_f64(args.budget_ms / 1e3),
            noise: cell.noise(grid.seed),
            ..LoopConfig::default()
        };
        let first = range.start;
        let slice = &set[range];
        let mut results = evaluate_range(&host_planners, slice, first, mode, &config, args.threads, &|d| {
            bar.set_position(done_before + d as u64)
        })?;
        done_before += (host_planners.len() * slice.len()) as u64;
        for r in results.iter_mut() {
            r.planner = host[r.planner].0;
        }
        for (position, entry) in args.planners.iter().enumerate() {
            let Entry::Board(spec) = entry else { continue };
            let progress = |d: usize| bar.set_position(done_before + d as u64);
            let run = evaluate_board(spec, slice, mode, &config, args.threads, &qemu, None, &progress)?;
            done_before += slice.len() as u64;
            results.extend(run.evaluation.results(position));
        }
        results.sort_by_key(|r| (r.planner, r.scenario));
        if let Some(part) = &mut part {
            part.set_results(k, &results);
        }
        let summaries = summarise(&labels, &results);
        out.push(CellResults { cell: *cell, results, summaries });
    }
    bar.finish_and_clear();
    eprintln!("{episodes} episodes in {:.1} s", started.elapsed().as_secs_f64());
    if let Some(part) = &part {
        let path = args.json.as_ref().ok_or("--shard needs --json")?;
        let several = out.len() > 1;
        let mut value = combine_json(
            out.iter()
                .map(|c| {
                    let label = c.cell.label();
                    to_json(&labels, &c.results, &c.summaries, several.then_some(label.as_str()))
                })
                .collect(),
        );
        part.attach(&mut value)?;
        if let Some(map) = value.as_object_mut() {
            map.insert("grid".to_owned(), grid.to_json(mode_text, &labels));
        }
        write(path, &value)?;
        eprintln!("wrote part {} of the grid to {}", part.shard(), path.display());
        return Ok(());
    }
    finish(&grid, mode_text, &labels, &out, heat, args.json.as_deref(), args.png.as_deref())
}

/// The JSON, the table and the pictures of a whole grid (run or merged).
fn finish(
    grid: &Grid,
    mode: &str,
    labels: &[String],
    cells: &[CellResults],
    heat: (Axis, Axis),
    json: Option<&Path>,
    png: Option<&Path>,
) -> Result<(), Failure> {
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", table(grid, mode, labels, cells))?;
    if let Some(path) = json {
        write(path, &grid_json(grid, mode, labels, cells))?;
    }
    if let Some(dir) = png {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let written = pictures(grid, mode, labels, cells, heat, dir)?;
        eprintln!("wrote {written} pictures into {}", dir.display());
    }
    Ok(())
}

fn write(path: &Path, value: &serde_json::Value) -> Result<(), Failure> {
    Ok(std::fs::write(path, serde_json::to_string(value)?).map_err(|e| format!("{}: {e}", path.display()))?)
}

/// The heatmaps' axes: as asked, else the first two varied axes, else the first axes.
fn heatmap_axes(grid: &Grid, asked: Option<(Axis, Axis)>) -> (Axis, Axis) {
    if let Some(axes) = asked {
        return axes;
    }
    let varied = grid.varied();
    let order: Vec<Axis> =
        varied.iter().copied().chain(Axis::ALL.into_iter().filter(|a| !varied.contains(a))).collect();
    (order[0], order[1])
}

/// Success per cell and planner as Markdown, the varied axes as columns.
fn table(grid: &Grid, mode: &str, labels: &[String], cells: &[CellResults]) -> String {
    let varied = grid.varied();
    let mut out = format!(
        "### Robustness grid: success (Wilson 95 % interval), {} scenarios per cell, {} stream, seed {}, {mode} mode\n\n",
        grid.scenarios_per_cell,
        grid.stream.name(),
        grid.seed
    );
    let fixed: Vec<String> = Axis::ALL
        .iter()
        .filter(|a| !varied.contains(a))
        .map(|a| format!("{} {}", a.name(), grid.axes[*a as usize][0]))
        .collect();
    let _ = writeln!(out, "Fixed: {}.\n", fixed.join(", "));
    let head: Vec<&str> = varied.iter().map(|a| a.name()).chain(labels.iter().map(String::as_str)).collect();
    let _ = writeln!(out, "| cell | {} |", head.join(" | "));
    let _ = writeln!(out, "|---:|{}", "---:|".repeat(head.len()));
    for c in cells {
        let values: Vec<String> = varied.iter().map(|a| c.cell.value(*a).to_string()).collect();
        let rates: Vec<String> = c
            .summaries
            .iter()
            .map(|s| format!("{:.2} ({:.2}-{:.2})", s.success, s.success_ci95.0, s.success_ci95.1))
            .collect();
        let _ =
            writeln!(out, "| {} | {} |", c.cell.index, values.into_iter().chain(rates).collect::<Vec<_>>().join(" | "));
    }
    out
}

/// The metrics drawn: name, the summary's value, colour scale (None: the values' range), decimals.
type Metric = (&'static str, fn(&Summary) -> f64, Option<(f64, f64)>, usize);

const METRICS: [Metric; 5] = [
    ("success", |s| s.success, Some((0.0, 1.0)), 2),
    ("out_of_bounds", |s| s.out_of_bounds, Some((0.0, 1.0)), 2),
    ("collision", |s| s.collision, Some((0.0, 1.0)), 2),
    ("time", |s| s.time, None, 1),
    ("energy", |s| s.energy, None, 1),
];

/// A planner's label as a file name: its text with every run of other characters than ASCII
/// letters and digits as one `-`.
fn file_stem(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c);
        } else if !out.ends_with('-') {
            out.push('-');
        }
    }
    out.trim_matches('-').to_owned()
}

fn tick(v: f64) -> String {
    if v.fract() == 0.0 { format!("{v}") } else { format!("{v:.3}").trim_end_matches('0').to_owned() }
}

/// Every heatmap and the success curve; returns how many pictures were written.
fn pictures(
    grid: &Grid,
    mode: &str,
    labels: &[String],
    cells: &[CellResults],
    (xa, ya): (Axis, Axis),
    dir: &Path,
) -> Result<usize, Failure> {
    let (xs, ys) = (&grid.axes[xa as usize], &grid.axes[ya as usize]);
    let others: Vec<Axis> = grid.varied().into_iter().filter(|a| *a != xa && *a != ya).collect();
    let pooled_note = if others.is_empty() {
        String::new()
    } else {
        format!(", pooled over {}", others.iter().map(|a| a.name()).collect::<Vec<_>>().join(", "))
    };
    // summaries[j][i][p]: pixel (x_i, y_j), planner p.
    let summaries: Vec<Vec<Vec<Summary>>> =
        ys.iter().map(|&y| xs.iter().map(|&x| pooled(labels, cells, &[(xa, x), (ya, y)]).0).collect()).collect();
    let mut written = 0;
    for (name, value, scale, decimals) in METRICS {
        let grids: Vec<Vec<Vec<Option<f64>>>> = (0..labels.len())
            .map(|p| {
                summaries
                    .iter()
                    .map(|row| row.iter().map(|s| s.get(p).map(value).filter(|v| v.is_finite())).collect())
                    .collect()
            })
            .collect();
        let scale = scale.unwrap_or_else(|| {
            let all = grids.iter().flatten().flatten().flatten().copied();
            let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) }
        });
        for (p, values) in grids.into_iter().enumerate() {
            let map = Heatmap {
                title: format!(
                    "{}: {name} ({mode}, {} scenarios per cell{pooled_note})",
                    labels[p], grid.scenarios_per_cell
                ),
                x: (xa.description().to_owned(), xs.iter().map(|&v| tick(v)).collect()),
                y: (ya.description().to_owned(), ys.iter().map(|&v| tick(v)).collect()),
                values,
                scale,
                decimals,
            };
            heatmap(&map, &dir.join(format!("{name}-{}.png", file_stem(&labels[p]))))?;
            written += 1;
        }
    }
    let scales = &grid.axes[Axis::VortexScale as usize];
    if scales.len() > 1 {
        let mut order: Vec<f64> = scales.clone();
        order.sort_by(f64::total_cmp);
        let points: Vec<(Vec<Summary>, usize)> = order
            .iter()
            .map(|&s| {
                let (summaries, results) = pooled(labels, cells, &[(Axis::VortexScale, s)]);
                (summaries, results.len())
            })
            .collect();
        let lines: Vec<Curve> = labels
            .iter()
            .enumerate()
            .map(|(p, label)| Curve {
                label: label.clone(),
                points: order
                    .iter()
                    .zip(&points)
                    .filter_map(|(&x, (s, _))| s.get(p).map(|s| (x, s.success, s.success_ci95.0, s.success_ci95.1)))
                    .collect(),
            })
            .collect();
        let others: Vec<&str> =
            grid.varied().into_iter().filter(|a| *a != Axis::VortexScale).map(|a| a.name()).collect();
        let note = if others.is_empty() { String::new() } else { format!(", pooled over {}", others.join(", ")) };
        curves(
            &format!("success against the vortex strength scale ({mode}, Wilson 95 % intervals{note})"),
            Axis::VortexScale.description(),
            "success rate",
            (0.0, 1.0),
            &lines,
            &dir.join("success-vs-vortex-scale.png"),
        )?;
        written += 1;
    }
    Ok(written)
}

pub(crate) fn grid_merge(args: GridMergeArgs) -> Result<(), Failure> {
    let mut merger = Merger::default();
    let mut grid_object: Option<(String, serde_json::Value)> = None;
    for path in &args.parts {
        let name = path.display().to_string();
        let document = read_json(path)?;
        let object = document.get("grid").cloned().ok_or_else(|| {
            format!("{name} has no \"grid\" object: parts are written by `eddy-sim grid --shard I/N --json PART`")
        })?;
        match &grid_object {
            None => grid_object = Some((name.clone(), object)),
            Some((first, o)) if *o != object => {
                return Err(format!("{first} and {name} are parts of different grids").into());
            }
            Some(_) => {}
        }
        merger.add(&name, &document)?;
    }
    let (_, object) = grid_object.ok_or("no parts to merge")?;
    let (grid, mode, labels) = Grid::from_json(&object).map_err(|e| format!("the parts' grid: {e}"))?;
    let merged = merger.finish()?;
    let cells = grid.cells();
    if cells.len() != merged.sets.len() {
        return Err(format!("the grid has {} cells, the parts {}", cells.len(), merged.sets.len()).into());
    }
    let mut out = Vec::with_capacity(cells.len());
    for (cell, set) in cells.into_iter().zip(merged.sets) {
        if cell.label() != set.title {
            return Err(format!("cell {} is `{}` in the parts", cell.label(), set.title).into());
        }
        out.push(CellResults { cell, results: set.results, summaries: set.summaries });
    }
    let heat = heatmap_axes(&grid, args.heatmap);
    finish(&grid, &mode, &labels, &out, heat, Some(&args.out), args.png.as_deref())?;
    eprintln!("merged {} parts into {}", args.parts.len(), args.out.display());
    if let Some(full) = &args.expect {
        let values = compare(&read_json(&args.out)?, &read_json(full)?)
            .map_err(|e| format!("{} differs from {}: {e}", args.out.display(), full.display()))?;
        eprintln!("{} equals {} bit for bit: {values} values", args.out.display(), full.display());
    }
    Ok(())
}
