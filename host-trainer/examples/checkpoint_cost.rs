//! Measures what a checkpoint with a full replay buffer (1e6 transitions) costs to write
//! and read: `cargo run --release -p eddy-trainer --example checkpoint_cost [DIR]`.

use std::time::Instant;

use eddy_trainer::checkpoint;
use eddy_trainer::learner::LearnerState;
use eddy_trainer::replay::ReplayBuffer;
use eddy_trainer::rng::TrainRng;

fn main() -> anyhow::Result<()> {
    let dir = std::env::args().nth(1).unwrap_or_else(|| std::env::temp_dir().display().to_string());
    let path = std::path::Path::new(&dir).join("checkpoint-cost.bin");
    let mut replay = ReplayBuffer::new(1_000_000);
    let mut rng = TrainRng::for_stream(0, 0);
    let mut obs = [0.0f32; 26];
    for k in 0..1_000_000usize {
        obs.iter_mut().for_each(|v| *v = rng.next_f32());
        replay.push(&obs, k % 9, rng.next_f32(), &obs, k % 100 == 0);
    }
    // Network and optimizer records are about 0.3 MB and 0.6 MB; their cost is negligible.
    let learner = LearnerState { model: vec![1; 300_000], target: vec![2; 300_000], optimizer: vec![3; 600_000] };
    let t = Instant::now();
    checkpoint::save(&path, b"{}", &learner, &replay)?;
    let write = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let loaded = checkpoint::load(&path)?;
    let mut back = ReplayBuffer::new(1_000_000);
    back.read_from(&mut loaded.replay.as_slice())?;
    let read = t.elapsed().as_secs_f64();
    let size = std::fs::metadata(&path)?.len();
    println!(
        "checkpoint with 1e6 transitions: {:.0} MB, write+fsync {write:.2} s, read+verify {read:.2} s",
        size as f64 / 1e6
    );
    std::fs::remove_file(&path)?;
    Ok(())
}
