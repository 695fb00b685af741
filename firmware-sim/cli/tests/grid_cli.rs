//! `eddy-sim grid` and `eddy-sim grid-merge` from the command line (issue 28, items 2 and 3):
//! a noiseless, unscaled cell is `eddy-sim eval` on the same scenarios bit for bit; the same
//! seed gives the same bits for any thread count; shards merge into the whole run; bad axes
//! are refused with an error that says what is wrong.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod common;

use common::{ok, refused, sim, weights};

fn tmp(name: &str) -> PathBuf {
    common::tmp("grid-cli", name)
}

/// apf, the shipped IQN with random fractions (drawn per episode number) and DQN.
fn planners() -> Vec<String> {
    let iqn = format!("iqn:{},taus=random:4", weights("iqn.eddy"));
    let dqn = format!("dqn:{}", weights("dqn.eddy"));
    ["--planner", "apf", "--planner", &iqn, "--planner", &dqn].into_iter().map(str::to_owned).collect()
}

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

fn grid_args(more: &[&str]) -> Vec<String> {
    let mut args = words(&["grid"]);
    args.extend(planners());
    args.extend(words(more));
    args.push("--quiet".to_owned());
    args
}

fn read(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// An episode's outcome, steps and the bits of its time, energy and return.
fn episode_key(e: &Value) -> (String, String, u64, u64, u64, u64, u64) {
    let bits = |k: &str| e[k].as_f64().unwrap().to_bits();
    (
        e["planner"].as_str().unwrap().to_owned(),
        e["outcome"].as_str().unwrap().to_owned(),
        e["scenario"].as_u64().unwrap(),
        e["steps"].as_u64().unwrap(),
        bits("time"),
        bits("energy"),
        bits("return"),
    )
}

#[test]
fn a_noiseless_unscaled_cell_equals_eval_bit_for_bit() {
    let dir = tmp("eval");
    for stream in ["fresh", "eddy"] {
        let n = "10";
        let mut eval = words(&["eval"]);
        eval.extend(planners());
        eval.extend(words(&["--case", "tc1", "--stream", stream, "--seed", "21", "--episodes", n, "--quiet"]));
        eval.extend(words(&["--json", "eval.json"]));
        ok(sim(&dir, &eval));
        // A 2 x 2 x 2 grid around TC1's cell (4 cores, 6 obstacles, scale 1, no noise).
        let grid = grid_args(&[
            "--cores",
            "2,4",
            "--obstacles",
            "6,9",
            "--vortex-scale",
            "1,1.5",
            "--range-noise",
            "0",
            "--stream",
            stream,
            "--seed",
            "21",
            "--scenarios-per-cell",
            n,
            "--json",
            "grid.json",
            "--threads",
            "2",
        ]);
        ok(sim(&dir, &grid));
        let (e, g) = (read(&dir.join("eval.json")), read(&dir.join("grid.json")));
        let cells = g["cells"].as_array().unwrap();
        assert_eq!(cells.len(), 8);
        let tc1 = cells
            .iter()
            .find(|c| c["cores"] == 4.0 && c["obstacles"] == 6.0 && c["vortex_scale"] == 1.0)
            .unwrap()["cell"]
            .as_u64()
            .unwrap();
        assert_ne!(tc1, 0, "the cell compared is not the first");
        let from_grid: Vec<_> =
            g["episodes"].as_array().unwrap().iter().filter(|x| x["cell"] == tc1).map(episode_key).collect();
        let from_eval: Vec<_> = e["episodes"].as_array().unwrap().iter().map(episode_key).collect();
        assert_eq!(from_grid.len(), 30);
        assert_eq!(from_grid, from_eval, "{stream}");
        // The cell's rates are the protocol's Table II row, to the bit.
        for (p, row) in e["summary"].as_array().unwrap().iter().enumerate() {
            let mine = &cells[tc1 as usize]["planners"][p];
            for k in ["success", "out_of_bounds", "collision", "timeout", "time", "energy"] {
                assert_eq!(mine[k].as_f64().map(f64::to_bits), row[k].as_f64().map(f64::to_bits), "{k}");
            }
            assert_eq!(mine["success_ci95"], row["success_ci95"]);
        }
        // And another cell is not the same run.
        let other: Vec<_> =
            g["episodes"].as_array().unwrap().iter().filter(|x| x["cell"] == 0).map(episode_key).collect();
        assert_ne!(other, from_eval);
    }
}

#[test]
fn same_seed_same_bits_any_threads_and_shards_merge_into_the_whole() {
    let dir = tmp("shards");
    let axes = [
        "--cores",
        "3,6",
        "--vortex-scale",
        "0.5..2.0:3",
        "--range-noise",
        "0,0.5",
        "--dropout",
        "0.2",
        "--velocity-noise",
        "0.1",
        "--scenarios-per-cell",
        "5",
    ];
    let with = |more: &[&str]| grid_args(&axes.iter().copied().chain(more.iter().copied()).collect::<Vec<_>>());
    ok(sim(&dir, &with(&["--seed", "8", "--threads", "1", "--json", "one.json"])));
    ok(sim(&dir, &with(&["--seed", "8", "--threads", "3", "--json", "three.json"])));
    let (one, three) = (read(&dir.join("one.json")), read(&dir.join("three.json")));
    assert_eq!(one, three, "1 thread against 3");
    assert_eq!(one["cells"].as_array().unwrap().len(), 12);
    ok(sim(&dir, &with(&["--threads", "2", "--seed", "9", "--json", "nine.json"])));
    assert_ne!(one["cells"], read(&dir.join("nine.json"))["cells"], "another seed, other results");
    // Three shards, merged (given out of order), are the whole run bit for bit.
    for i in 0..3 {
        let shard = format!("{i}/3");
        let part = format!("part{i}.json");
        ok(sim(&dir, &with(&["--seed", "8", "--threads", "2", "--shard", &shard, "--json", &part])));
    }
    let merge = words(&["grid-merge", "merged.json", "part2.json", "part0.json", "part1.json", "--expect", "one.json"]);
    let out = ok(sim(&dir, &merge));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bit for bit"));
    assert_eq!(read(&dir.join("merged.json")), one);
    // A missing shard, or a part of another grid, is refused.
    refused(sim(&dir, &words(&["grid-merge", "m.json", "part0.json", "part1.json"])), "missing shard 2/3");
    ok(sim(&dir, &with(&["--threads", "2", "--seed", "9", "--shard", "2/3", "--json", "other.json"])));
    refused(sim(&dir, &words(&["grid-merge", "m.json", "part0.json", "part1.json", "other.json"])), "different grids");
}

#[test]
fn pictures_are_written_per_planner_and_metric() {
    let dir = tmp("png");
    let args = grid_args(&[
        "--cores",
        "2,5",
        "--obstacles",
        "3,6,9",
        "--vortex-scale",
        "1,2",
        "--scenarios-per-cell",
        "3",
        "--png",
        "png",
        "--threads",
        "2",
    ]);
    ok(sim(&dir, &args));
    let mut names: Vec<String> = std::fs::read_dir(dir.join("png"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    // 3 planners x 5 metrics, and the curve against the scale.
    assert_eq!(names.len(), 16, "{names:?}");
    assert!(names.contains(&"success-apf.png".to_owned()) && names.contains(&"success-vs-vortex-scale.png".to_owned()));
    for name in names {
        let bytes = std::fs::read(dir.join("png").join(&name)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{name}");
    }
}

#[test]
fn bad_axes_are_refused_clearly() {
    let dir = tmp("errors");
    let cases: [(&[&str], &str); 9] = [
        (&["--cores", "2..x"], "`2..x`: `x` is not a number"),
        (&["--cores", "2.5"], "2.5 is not a whole number"),
        (&["--obstacles", "9..3"], "a range goes up"),
        (&["--vortex-scale", "0.5..2.0"], "give A..B:N"),
        (&["--vortex-scale", "0.5..2.0:1"], "N must be in 2..="),
        (&["--dropout", "1.5"], "1.5 is outside [0, 1]"),
        (&["--range-noise", "0,0"], "0 is given twice"),
        (&["--heatmap", "cores,speed"], "`speed` is not an axis"),
        (&["--cores", "2,3", "--stream", "paper"], "the paper stream holds the two test cases only"),
    ];
    for (args, expected) in cases {
        refused(sim(&dir, &grid_args(args)), expected);
    }
    refused(sim(&dir, &grid_args(&["--heatmap", "cores,cores"])), "the two axes must differ");
}

/// A `fw:` planner in a grid: the firmware in QEMU, sent the cell's noisy observations, takes
/// the host planner's decisions bit for bit (needs `qemu-system-arm` and the
/// `thumbv7em-none-eabihf` target, as the other board tests).
#[test]
fn a_board_planner_under_noise_decides_as_the_host_planner() {
    let dir = tmp("board");
    let iqn = format!("iqn:{}", weights("iqn.eddy"));
    let board = format!("fw:{iqn}");
    let args = words(&[
        "grid",
        "--planner",
        &board,
        "--planner",
        &iqn,
        "--cores",
        "3",
        "--range-noise",
        "0,0.5",
        "--dropout",
        "0.2",
        "--scenarios-per-cell",
        "2",
        "--threads",
        "2",
        "--quiet",
        "--json",
        "board.json",
    ]);
    ok(sim(&dir, &args));
    let g = read(&dir.join("board.json"));
    let of = |label: &str| -> Vec<_> {
        g["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["planner"] == label)
            .map(|e| (e["cell"].as_u64(), episode_key(e).1, episode_key(e).2, episode_key(e).3, episode_key(e).5))
            .collect()
    };
    let (on_board, on_host) = (of(&board), of(&iqn));
    assert_eq!(on_board.len(), 4);
    assert_eq!(on_board, on_host);
}
