//! Measures what the design card's unused packages would do in eddy-core's place, and the
//! CRC-32 crates against eddy-core's table (numbers in ARCHITECTURE.md, Dependencies):
//!
//! - `cos`: micromath's `F32Ext::cos`, libm's `cosf` and eddy-core's Cephes `cosf` on every
//!   argument the IQN embedding uses (`t * float32(pi * i)`, t on a 2e5-point grid of
//!   [0, 1], i = 0..63), and the network's quantiles on the golden file with each cosine
//!   against the authors' torch outputs (the tolerances of `core/tests/golden.rs`);
//! - `dense IMPL N`: N forwards of one `hidden_layer` (208 -> 64) and one `cos_embedding`
//!   (64 -> 208) with eddy-core's `Dense` or nalgebra's `SMatrix * SVector`, one vector
//!   or four at a time (the planner's `TAU_BLOCK`);
//! - `crc IMPL N`: N CRC-32s of an IQN weight file's payload (what `decode_into` checks).
//!
//! Instruction counts: `proofs/card-measure/measure.sh` (callgrind, N = 13 minus N = 3).

use std::hint::black_box;

use eddy_core::dense::{Dense, Lanes, Store};
use eddy_core::iqn::{N_COS, N_FEAT, N_HIDDEN, PIS};
use eddy_core::{
    IqnPlanner, IqnWeights, K, N_ACTIONS, NetworkWeights, Observation, Planner, Risk, TauSource, Xoshiro128pp,
};
use nalgebra::{SMatrix, SVector};
use serde_json::Value;

/// The tolerances of `core/tests/golden.rs` (measured there).
const QUANTILE_TOLERANCE: f32 = 1.25e-4;
const Q_TOLERANCE: f32 = 1e-4;
const ACTION_GAP: f32 = 1e-3;

fn reference(var: &str, file: &str) -> Value {
    let path = std::env::var(var)
        .unwrap_or_else(|_| format!("{}/../../../shared/reference/{file}", env!("CARGO_MANIFEST_DIR")));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path} (set {var}): {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number") as f32).collect()
}

fn authors_iqn() -> Box<IqnWeights> {
    let json = reference("EDDY_IQN_WEIGHTS_JSON", "iqn_seed3/iqn_seed3_weights.json");
    let mut w = Box::new(IqnWeights::zeroed());
    for spec in IqnWeights::TENSORS {
        w.set_tensor(spec.name, &f32s(&json[spec.name]["data"])).expect("tensor shape");
    }
    w
}

fn micromath_cos(x: f32) -> f32 {
    <f32 as micromath::F32Ext>::cos(x)
}

/// The IQN's quantiles for one observation with the cosine `cos`, written out layer by
/// layer from eddy-core's public pieces (same layers, same summation order).
fn quantiles(w: &IqnWeights, obs: &Observation, t: &[f32; K], cos: fn(f32) -> f32) -> [[f32; N_ACTIONS]; K] {
    let mut features = [0.0f32; N_FEAT];
    w.encoders.features(obs, &mut features);
    let mut z = [[0.0f32; N_ACTIONS]; K];
    for (tj, zj) in t.iter().zip(z.iter_mut()) {
        let c: [f32; N_COS] = core::array::from_fn(|i| cos(tj * PIS[i]));
        let mut e = [0.0f32; N_FEAT];
        w.cos_embedding.forward_relu(&c, &mut e);
        let x: [f32; N_FEAT] = core::array::from_fn(|i| features[i] * e[i]);
        let (mut h1, mut h2) = ([0.0f32; N_HIDDEN], [0.0f32; N_HIDDEN]);
        w.hidden_layer.forward_relu(&x, &mut h1);
        w.hidden_layer_2.forward_relu(&h1, &mut h2);
        w.output_layer.forward(&h2, zj);
    }
    z
}

/// A named cosine.
type Cosine = (&'static str, fn(f32) -> f32);

fn cos_report() {
    // 1. The cosine alone, on every argument the embedding uses.
    let n = 200_000;
    let (mut micro_libm, mut eddy_libm, mut micro_exact, mut eddy_exact, mut libm_exact) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut worst_at = 0.0f32;
    for k in 0..=n {
        let t = k as f32 / n as f32;
        for &pi_i in PIS.iter() {
            let x = t * pi_i;
            let exact = f64::from(x).cos();
            let (m, e, l) =
                (f64::from(micromath_cos(x)), f64::from(eddy_core::cosine::cosf(x)), f64::from(libm::cosf(x)));
            if (m - l).abs() > micro_libm {
                micro_libm = (m - l).abs();
                worst_at = x;
            }
            eddy_libm = eddy_libm.max((e - l).abs());
            micro_exact = micro_exact.max((m - exact).abs());
            eddy_exact = eddy_exact.max((e - exact).abs());
            libm_exact = libm_exact.max((l - exact).abs());
        }
    }
    println!(
        "cosine on t * float32(pi * i), t = k / {n} (k = 0..={n}), i = 0..{}: |x| <= {}",
        N_COS - 1,
        PIS[N_COS - 1]
    );
    println!("  max |micromath - libm cosf| = {micro_libm:.3e} (at x = {worst_at})");
    println!("  max |eddy cosf - libm cosf| = {eddy_libm:.3e}");
    println!("  max |f - cos(x) in f64|: micromath {micro_exact:.3e}, eddy {eddy_exact:.3e}, libm {libm_exact:.3e}");

    // 2. The network on the golden file, each cosine, against the authors' torch outputs.
    let w = authors_iqn();
    let golden = reference("EDDY_GOLDEN_FORWARD", "golden_forward.json");
    let cosines: [Cosine; 3] =
        [("eddy cosf", eddy_core::cosine::cosf), ("libm cosf", libm::cosf), ("micromath cos", micromath_cos)];
    for (name, cos) in cosines {
        let (mut cases, mut max_dz, mut max_dq, mut actions, mut wrong, mut same_bits) = (0, 0.0f32, 0.0f32, 0, 0, 0);
        for record in golden["observations"].as_array().expect("observations") {
            let values: [f32; 26] = f32s(&record["obs_float32"]).try_into().expect("26 values");
            let obs = Observation::from_array(&values);
            for case in record["cases"].as_array().expect("cases") {
                let phi = case["cvar"].as_f64().expect("cvar") as f32;
                let taus: [f32; K] = f32s(&case["taus"]).try_into().expect("K taus");
                let t: [f32; K] = core::array::from_fn(|j| taus[j] * phi);
                let z = quantiles(&w, &obs, &t, cos);
                if name == "eddy cosf" {
                    let mut planner = IqnPlanner::new(&w, Risk::Fixed(phi), TauSource::Custom(taus)).expect("planner");
                    planner.decide(&obs);
                    same_bits += usize::from(planner.quantiles() == &z);
                }
                for (row, expected) in z.iter().zip(case["quantiles"].as_array().expect("quantiles")) {
                    for (a, b) in row.iter().zip(f32s(expected)) {
                        max_dz = max_dz.max((a - b).abs());
                    }
                }
                let q: [f32; N_ACTIONS] = core::array::from_fn(|a| z.iter().map(|r| r[a]).sum::<f32>() / K as f32);
                let expected_q = f32s(&case["qvals"]);
                for (a, b) in q.iter().zip(&expected_q) {
                    max_dq = max_dq.max((a - b).abs());
                }
                let mut sorted = expected_q.clone();
                sorted.sort_by(|a, b| b.total_cmp(a));
                if sorted[0] - sorted[1] > ACTION_GAP {
                    actions += 1;
                    let best = (0..N_ACTIONS).fold(0, |b, a| if q[a] > q[b] { a } else { b });
                    wrong += usize::from(best as u64 != case["greedy_action"].as_u64().expect("action"));
                }
                cases += 1;
            }
        }
        let verdict =
            if max_dz <= QUANTILE_TOLERANCE && max_dq <= Q_TOLERANCE && wrong == 0 { "passes" } else { "FAILS" };
        print!("golden forward with {name}: {cases} cases, max |dZ| {max_dz:.3e} (tolerance {QUANTILE_TOLERANCE:e}), ");
        print!(
            "max |dQ| {max_dq:.3e} (tolerance {Q_TOLERANCE:e}), greedy action wrong in {wrong} of {actions}: {verdict}"
        );
        if name == "eddy cosf" {
            print!("; equal to IqnPlanner's quantiles in {same_bits} of {cases} cases");
        }
        println!();
    }
}

fn random_dense<const IN: usize, const OUT: usize>(seed: u64) -> Box<Dense<IN, OUT>> {
    let mut rng = Xoshiro128pp::seed_from_u64(seed);
    let mut d = Box::new(Dense::<IN, OUT>::zeroed());
    d.fill_with(|| (rng.next_unit_f32() - 0.5) * 0.6);
    d
}

/// nalgebra's column-major matrix of a `Dense` (`weight_t[i]` is column i) and its bias.
fn to_nalgebra<const IN: usize, const OUT: usize>(
    d: &Dense<IN, OUT>,
) -> (Box<SMatrix<f32, OUT, IN>>, SVector<f32, OUT>) {
    let flat: Vec<f32> = d.weight_t.iter().flatten().copied().collect();
    (Box::new(SMatrix::from_column_slice(&flat)), SVector::from_column_slice(&d.bias))
}

fn dense(imp: &str, n: usize) {
    let hidden = random_dense::<N_FEAT, N_HIDDEN>(1);
    let embed = random_dense::<N_COS, N_FEAT>(2);
    let x208: [f32; N_FEAT] = core::array::from_fn(|i| (i as f32 * 0.37).sin());
    let x64: [f32; N_COS] = core::array::from_fn(|i| (i as f32 * 0.11).cos());
    let (mut y64, mut y208) = ([0.0f32; N_HIDDEN], [0.0f32; N_FEAT]);
    let mut sum = 0.0f32;
    match imp {
        "ours" => {
            for _ in 0..n {
                hidden.forward(black_box(&x208), &mut y64);
                embed.forward(black_box(&x64), &mut y208);
                sum += black_box(y64[7] + y208[9]);
            }
        }
        // Four vectors at once (TAU_BLOCK = 4 fractions), the planner's kernel
        // (`forward_lanes`, explicit SIMD on x86-64), inputs laid out once: n calls of 4
        // vectors each.
        "ours-lanes4" => {
            let (mut l208, mut l64) = (Lanes::<N_FEAT, 4>::new(), Lanes::<N_COS, 4>::new());
            for b in 0..4 {
                x208.iter().enumerate().for_each(|(i, &v)| l208.set(i, b, v));
                x64.iter().enumerate().for_each(|(i, &v)| l64.set(i, b, v));
            }
            let (mut y64s, mut y208s) = ([[0.0f32; N_HIDDEN]; 4], [[0.0f32; N_FEAT]; 4]);
            for _ in 0..n {
                hidden.forward_lanes(black_box(&l208), &mut Store(&mut y64s));
                embed.forward_lanes(black_box(&l64), &mut Store(&mut y208s));
                sum += black_box(y64s[3][7] + y208s[2][9]);
            }
            y64 = y64s[3];
            y208 = y208s[3];
        }
        // nalgebra's matrix product on the same four vectors (4 columns): n calls of 4.
        "nalgebra-block4" => {
            let ((mh, bh), (me, be)) = (to_nalgebra(&hidden), to_nalgebra(&embed));
            let (mh, me) = (&*mh, &*me);
            let x208s = SMatrix::<f32, N_FEAT, 4>::from_fn(|i, _| x208[i]);
            let x64s = SMatrix::<f32, N_COS, 4>::from_fn(|i, _| x64[i]);
            for _ in 0..n {
                let mut a = mh * black_box(&x208s);
                let mut b = me * black_box(&x64s);
                a.column_iter_mut().for_each(|mut c| c += bh);
                b.column_iter_mut().for_each(|mut c| c += be);
                sum += black_box(a[(7, 3)] + b[(9, 2)]);
                y64.copy_from_slice(a.column(3).as_slice());
                y208.copy_from_slice(b.column(3).as_slice());
            }
        }
        "nalgebra" => {
            let ((mh, bh), (me, be)) = (to_nalgebra(&hidden), to_nalgebra(&embed));
            let (mh, me) = (&*mh, &*me);
            let (v208, v64) = (SVector::<f32, N_FEAT>::from(x208), SVector::<f32, N_COS>::from(x64));
            for _ in 0..n {
                let a = mh * black_box(&v208) + bh;
                let b = me * black_box(&v64) + be;
                sum += black_box(a[7] + b[9]);
                y64.copy_from_slice(a.as_slice());
                y208.copy_from_slice(b.as_slice());
            }
        }
        other => panic!("unknown dense implementation {other}: ours, ours-lanes4, nalgebra, nalgebra-block4"),
    }
    // The outputs against eddy-core's, so that the instruction counts are of the same sums.
    let (mut r64, mut r208) = ([0.0f32; N_HIDDEN], [0.0f32; N_FEAT]);
    hidden.forward(&x208, &mut r64);
    embed.forward(&x64, &mut r208);
    let diff = r64.iter().zip(&y64).chain(r208.iter().zip(&y208)).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    let bits = r64 == y64 && r208 == y208;
    println!(
        "dense {imp}: {n} x (208->64 + 64->208), checksum {sum}, max |dy| vs eddy Dense::forward {diff:e}, bit-identical {bits}"
    );
}

static CRC1: crc::Crc<u32, crc::Table<1>> = crc::Crc::<u32, crc::Table<1>>::new(&crc::CRC_32_ISO_HDLC);
static CRC16: crc::Crc<u32, crc::Table<16>> = crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);
static CRC0: crc::Crc<u32, crc::NoTable> = crc::Crc::<u32, crc::NoTable>::new(&crc::CRC_32_ISO_HDLC);

fn crc(imp: &str, n: usize) {
    // An IQN weight file's payload: what `decode_into` runs the CRC over.
    let mut rng = Xoshiro128pp::seed_from_u64(7);
    let payload: Vec<u8> = (0..4 * IqnWeights::PARAMS).map(|_| rng.next_u32() as u8).collect();
    let f: fn(&[u8]) -> u32 = match imp {
        "ours" => eddy_core::crc32::crc32,
        "crc-table1" => |b| CRC1.checksum(b),
        "crc-table16" => |b| CRC16.checksum(b),
        "crc-notable" => |b| CRC0.checksum(b),
        "crc32fast" => crc32fast::hash,
        other => panic!("unknown CRC implementation {other}: ours, crc-table1, crc-table16, crc-notable, crc32fast"),
    };
    let mut last = 0;
    for _ in 0..n {
        last = f(black_box(&payload));
    }
    assert!(n == 0 || last == eddy_core::crc32::crc32(&payload), "{imp} disagrees with eddy-core");
    println!("crc {imp}: {n} x {} bytes, crc {last:08x}", payload.len());
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n = |k: usize| args.get(k).and_then(|s| s.parse().ok()).unwrap_or(1);
    match args.first().map(String::as_str) {
        Some("cos") => cos_report(),
        Some("dense") => dense(args.get(1).map_or("ours", String::as_str), n(2)),
        Some("crc") => crc(args.get(1).map_or("ours", String::as_str), n(2)),
        _ => eprintln!("usage: eddy-card-measure cos | dense ours|ours-lanes4|nalgebra|nalgebra-block4 N | crc IMPL N"),
    }
}
