//! The training cosines against the exact ones.
use burn::tensor::Device;

#[test]
fn training_cosines_match_the_exact_ones() {
    use eddy_core::N_COS;
    use eddy_trainer::model::{cosine_tensor, training_cosine_tensor};
    let device = Device::flex();
    let t: Vec<f32> = (0..=1000).map(|k| k as f32 / 1000.0).collect();
    let fast = training_cosine_tensor(&t, &device).into_data().try_to_vec::<f32>().unwrap();
    let exact = cosine_tensor(&t, &device).into_data().try_to_vec::<f32>().unwrap();
    let (mut worst_true, mut worst_authors) = (0.0f64, 0.0f32);
    // black_box: rustc 1.95's LLVM segfaults vectorising this loop of f64 cos (SelectionDAG).
    for (tk, (f, e)) in t.iter().zip(fast.chunks_exact(N_COS).zip(exact.chunks_exact(N_COS))) {
        for (i, (fi, ei)) in f.iter().zip(e).enumerate() {
            let truth = std::hint::black_box(std::f64::consts::PI * i as f64 * f64::from(*tk)).cos();
            worst_true = worst_true.max((f64::from(*fi) - truth).abs());
            worst_authors = worst_authors.max((fi - ei).abs());
        }
    }
    println!(
        "training cosines: max error {worst_true:e} against the true cosine, {worst_authors:e} against eddy-core's"
    );
    assert!(worst_true <= 6e-8, "{worst_true}");
    assert!(worst_authors <= 2e-5, "{worst_authors}");
}

#[test]
fn interleaved_training_cosines_are_the_one_by_one_bits() {
    use eddy_trainer::model::{training_cosines, training_cosines_one_by_one};
    let mut rng = eddy_trainer::rng::TrainRng::for_stream(31, 0);
    // 256 fractions (one update's), and lengths that leave a partial group of lanes.
    for len in [256usize, 1, 7, 9, 13] {
        let mut t: Vec<f32> = (0..len).map(|_| rng.next_f32()).collect();
        t[0] = 0.0;
        let fast: Vec<u32> = training_cosines(&t).into_iter().map(f32::to_bits).collect();
        let slow: Vec<u32> = training_cosines_one_by_one(&t).into_iter().map(f32::to_bits).collect();
        assert_eq!(fast.len(), len * eddy_core::N_COS);
        assert_eq!(fast, slow, "{len} fractions");
    }
}
