//! The fuzz seeds committed in `link/fuzz/seeds/frame_stream/` are exactly what this file
//! generates from eddy-link's own encoder: one seed per message (the first byte selects the
//! fuzz target's mode: even = a byte stream into the parser, odd = type and payload straight
//! into `Message::decode`), and a stream of every message with a garbage burst inside.
//!
//! Regenerate with `EDDY_WRITE_FUZZ_SEEDS=1 cargo test -p eddy-link --test fuzz_seeds`.

use std::path::PathBuf;

use eddy_core::{AdaptiveRule, DecodeError, Distortion};
use eddy_link::{
    BUDGET_CYCLES, BootStatus, CostUnit, DecisionReport, ErrorCode, ErrorReport, FallbackReason, FaultKind, MAX_FRAME,
    MAX_PAYLOAD, Message, PROTOCOL_VERSION, Parser, PlannerConfig, PlannerKind, ResetCause, ResetInfo, RiskConfig,
    Stats, Target, TauConfig, WeightsFault, WeightsState, WeightsStatus, kind,
};

fn messages() -> Vec<(&'static str, Message)> {
    let valid = WeightsStatus { len: 143_198, crc32: 0x1234_5678, architecture: 1, state: WeightsState::Valid };
    let refused = WeightsStatus {
        len: 110_666,
        crc32: 0x9ABC_DEF0,
        architecture: 2,
        state: WeightsState::Invalid(WeightsFault::Decode(DecodeError::Checksum { expected: 1, found: 2 })),
    };
    let obs: [f32; 26] = core::array::from_fn(|i| (i as f32 - 10.0) * 0.75);
    vec![
        ("hello_request", Message::HelloRequest),
        (
            "config_iqn_adaptive_random",
            Message::Config(PlannerConfig {
                planner: PlannerKind::Iqn,
                risk: RiskConfig::Adaptive,
                taus: TauConfig::Random { seed: 0xDEAD_BEEF },
            }),
        ),
        (
            "config_iqn_fixed_paper",
            Message::Config(PlannerConfig {
                planner: PlannerKind::Iqn,
                risk: RiskConfig::Fixed(0.25),
                taus: TauConfig::Paper,
            }),
        ),
        (
            "config_iqn_wang_grid",
            Message::Config(PlannerConfig {
                planner: PlannerKind::Iqn,
                risk: RiskConfig::Distorted(Distortion::Wang, -0.75),
                taus: TauConfig::Grid,
            }),
        ),
        (
            "config_iqn_pow_adaptive_paper",
            Message::Config(PlannerConfig {
                planner: PlannerKind::Iqn,
                risk: RiskConfig::DistortedAdaptive(
                    Distortion::Pow,
                    AdaptiveRule { near: -2.0, far: 0.0, range: 10.0 },
                ),
                taus: TauConfig::Paper,
            }),
        ),
        (
            "config_dqn",
            Message::Config(PlannerConfig {
                planner: PlannerKind::Dqn,
                risk: RiskConfig::Adaptive,
                taus: TauConfig::Grid,
            }),
        ),
        ("observation", Message::Observation(obs)),
        ("reset", Message::Reset),
        ("stats_request", Message::StatsRequest),
        ("shutdown", Message::Shutdown),
        ("inject_fault_hang", Message::InjectFault(FaultKind::Hang)),
        (
            "hello",
            Message::Hello(BootStatus {
                protocol: PROTOCOL_VERSION,
                target: Target::QemuMps2An386,
                cost_unit: CostUnit::Instructions,
                budget: BUDGET_CYCLES,
                iqn: valid,
                dqn: refused,
                reset: ResetInfo { cause: ResetCause::Fault, detail: 0x0000_1a2b, resets: 3 },
            }),
        ),
        ("ack", Message::Ack(kind::CONFIG)),
        (
            "decision_iqn",
            Message::Decision(DecisionReport {
                action: 7,
                q_values: Some(core::array::from_fn(|i| i as f32 * 1.5 - 4.0)),
                phi: Some(0.4),
                fallback: None,
                cost: 7_240_680,
                overrun: true,
            }),
        ),
        ("decision_hold", Message::Decision(DecisionReport::hold(FallbackReason::NotConfigured, 0))),
        ("decision_after_reset", Message::Decision(DecisionReport::hold(FallbackReason::AfterReset, 0))),
        (
            "stats",
            Message::Stats(Stats {
                decisions: 1365,
                overruns: 12,
                cost_max: 7_478_560,
                cost_total: 10_149_690_915,
                stack_used: 18_664,
                stack_size: 4_194_304,
                frames_ok: 1400,
                frames_bad: 3,
            }),
        ),
        ("error_sequence_gap", Message::Error(ErrorReport { code: ErrorCode::SequenceGap, detail: 0x0007_0009 })),
    ]
}

fn seeds() -> Vec<(String, Vec<u8>)> {
    let mut seeds = Vec::new();
    let mut stream = vec![0u8];
    for (seq, (name, message)) in messages().into_iter().enumerate() {
        let mut payload = [0u8; MAX_PAYLOAD];
        let n = message.encode_payload(&mut payload);
        let mut direct = vec![1u8, message.kind()];
        direct.extend_from_slice(&payload[..n]);
        seeds.push((format!("direct_{name}"), direct));
        let mut wire = [0u8; MAX_FRAME];
        let len = message.encode_frame(seq as u16, &mut wire).unwrap();
        let mut one = vec![0u8];
        one.extend_from_slice(&wire[..len]);
        seeds.push((format!("frame_{name}"), one));
        stream.extend_from_slice(&wire[..len]);
        if seq == 4 {
            stream.extend_from_slice(&[0x55, 0x02, 0xFF, 0x13]); // garbage, then a delimiter
            stream.push(0);
        }
    }
    seeds.push(("stream_all".to_owned(), stream));
    seeds
}

#[test]
fn committed_fuzz_seeds_are_current() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/frame_stream");
    let write = std::env::var_os("EDDY_WRITE_FUZZ_SEEDS").is_some();
    for (name, bytes) in seeds() {
        let path = dir.join(&name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(committed == bytes, "{name} is stale: regenerate (module docs)");
    }
    // The stream seed carries every message, and the garbage burst costs only itself.
    let stream = std::fs::read(dir.join("stream_all")).unwrap();
    let mut parser = Parser::new();
    let (mut ok, mut bad) = (0, 0);
    for &b in &stream[1..] {
        match parser.push(b) {
            Some(Ok(f)) => {
                assert!(Message::decode(f.kind, f.payload).is_ok());
                ok += 1;
            }
            Some(Err(_)) => bad += 1,
            None => {}
        }
    }
    assert_eq!((ok, bad), (messages().len(), 1));
}
