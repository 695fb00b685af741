//! The paper's CVaR, bit for bit as before the distortion measures (issue 19): a digest of
//! every decision's action, Q values, phi and quantile bits, with the authors' weights, over
//! seeded observations, for the fixed and the adaptive rule and every tau source. The
//! digests were computed by this file run against eddy-core before issue 19 (main at
//! 4ef9636); `Risk::Distorted(Cvar, phi)` and `Risk::DistortedAdaptive(Cvar, PAPER)` must
//! give the same bits as the short forms. The weights are read from ../shared/reference
//! (`EDDY_IQN_WEIGHTS_JSON` overrides).

#[allow(dead_code)]
mod reference;

use eddy_core::{
    AdaptiveRule, Distortion, EmbeddingTable, IqnPlanner, IqnWeights, Observation, PAPER_TAUS, Planner, Risk,
    TauSource, Xoshiro128pp,
};

/// FNV-1a over 32-bit words.
struct Digest(u64);

impl Digest {
    fn word(&mut self, w: u32) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
}

/// Observations like the protocol's: goal within the map, speeds of a few m/s, half the
/// sonar points null and the rest within 0..12 m (so phi is below 1, exactly 1, or set by
/// a point beyond the 10 m rule).
fn observations(n: usize) -> Vec<Observation> {
    let mut rng = Xoshiro128pp::seed_from_u64(19);
    let mut u = move |lo: f32, hi: f32| lo + (hi - lo) * rng.next_unit_f32();
    (0..n)
        .map(|_| {
            let mut obs = Observation::ZERO;
            obs.velocity = [u(-3.0, 3.0), u(-3.0, 3.0)];
            obs.goal = [u(-50.0, 50.0), u(-50.0, 50.0)];
            for p in obs.sonar.iter_mut() {
                if u(0.0, 1.0) < 0.5 {
                    let (r, a) = (u(0.0, 12.0), u(-1.6, 1.6));
                    *p = [r * a.cos(), r * a.sin()];
                }
            }
            obs
        })
        .collect()
}

fn digest(planner: &mut IqnPlanner<'_>, observations: &[Observation]) -> u64 {
    let mut d = Digest(0xcbf2_9ce4_8422_2325);
    for obs in observations {
        let decision = planner.decide(obs);
        d.word(decision.action.index() as u32);
        decision.q_values.unwrap_or([f32::NAN; 9]).iter().for_each(|q| d.word(q.to_bits()));
        d.word(decision.phi.map_or(u32::MAX, f32::to_bits));
        planner.quantiles().iter().flatten().for_each(|z| d.word(z.to_bits()));
    }
    d.0
}

fn sources() -> [(&'static str, TauSource); 3] {
    [
        ("paper", TauSource::Paper),
        ("grid", TauSource::Grid),
        ("random", TauSource::Random(Xoshiro128pp::seed_from_u64(7))),
    ]
}

/// (risk, tau source, digest) as eddy-core computed them before issue 19.
const PINNED: [(&str, &str, u64); 9] = [
    ("adaptive", "paper", 0x07aa3d1fab045e8b),
    ("adaptive", "grid", 0x3adff15c6ee1b02d),
    ("adaptive", "random", 0x320eefa5d2809655),
    ("0.25", "paper", 0x8f023da5080badd5),
    ("0.25", "grid", 0x0b2c7f0ffb2b4267),
    ("0.25", "random", 0xab58a666f64693e7),
    ("1", "paper", 0x155aef532e6e8633),
    ("1", "grid", 0x5e0a422ff9fe158f),
    ("1", "random", 0x0bdfb963f947db90),
];

fn weights() -> &'static IqnWeights {
    static W: std::sync::OnceLock<Box<IqnWeights>> = std::sync::OnceLock::new();
    W.get_or_init(reference::authors_iqn)
}

#[test]
fn cvar_decisions_are_bit_for_bit_those_before_issue_19() {
    let observations = observations(400);
    let w = weights();
    let mut got = Vec::new();
    for (name, risk) in [("adaptive", Risk::Adaptive), ("0.25", Risk::Fixed(0.25)), ("1", Risk::Fixed(1.0))] {
        for (source_name, source) in sources() {
            let mut planner = IqnPlanner::new(w, risk, source).expect("config");
            got.push((name, source_name, digest(&mut planner, &observations)));
        }
    }
    for line in &got {
        eprintln!("    (\"{}\", \"{}\", 0x{:016x}),", line.0, line.1, line.2);
    }
    assert_eq!(got, PINNED.to_vec());
}

#[test]
fn the_long_forms_of_cvar_and_the_embedding_table_give_the_same_bits() {
    let observations = observations(400);
    let w = weights();
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(w, &PAPER_TAUS, 1.0);
    let long = [
        ("adaptive", Risk::DistortedAdaptive(Distortion::Cvar, AdaptiveRule::PAPER)),
        ("0.25", Risk::Distorted(Distortion::Cvar, 0.25)),
        ("1", Risk::Distorted(Distortion::Cvar, 1.0)),
    ];
    for (name, risk) in long {
        for (source_name, source) in sources() {
            let pinned = PINNED.iter().find(|p| (p.0, p.1) == (name, source_name)).expect("pinned").2;
            let mut planner = IqnPlanner::new(w, risk, source.clone()).expect("config");
            assert_eq!(digest(&mut planner, &observations), pinned, "{risk:?}, {source_name}");
            // The flash table at phi = 1 serves the adaptive rule in open water and phi = 1.
            if source_name == "paper" && name != "0.25" {
                let mut planner = IqnPlanner::with_embedding(w, risk, source, &table).expect("table");
                assert_eq!(digest(&mut planner, &observations), pinned, "{risk:?} with the table");
            }
        }
    }
}
