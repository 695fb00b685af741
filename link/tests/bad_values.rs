//! Bad values through the link: what the host sends reaches the board bit for bit (so the
//! board's planner, not the link, decides what a NaN means), and what the board sends back
//! is checked before the host treats it as a decision.

use eddy_core::{Action, N_ACTIONS, N_OBS};
use eddy_link::{
    DecisionReport, FallbackReason, MAX_FRAME, MAX_PAYLOAD, Message, MessageError, Parser, PlannerConfig, PlannerKind,
    RiskConfig, TauConfig, kind,
};

const ODD_BITS: [u32; 12] = [
    0x7FC0_0000, // quiet NaN
    0xFFC0_0000, // negative quiet NaN
    0x7F80_0001, // signalling NaN
    0x7FFF_FFFF, // NaN, full payload
    0x7F80_0000, // +inf
    0xFF80_0000, // -inf
    0x8000_0000, // -0.0
    0x0000_0001, // smallest subnormal
    0x7F7F_FFFF, // f32::MAX
    0xFF7F_FFFF, // f32::MIN
    0x7149_F2CA, // 1e30
    0x4120_0001, // just over 10 m
];

fn through_the_wire(message: &Message, seq: u16) -> (u8, u16, Vec<u8>) {
    let mut wire = [0u8; MAX_FRAME];
    let n = message.encode_frame(seq, &mut wire).unwrap();
    let mut parser = Parser::new();
    let mut got = None;
    for &b in &wire[..n] {
        if let Some(r) = parser.push(b) {
            let f = r.unwrap();
            got = Some((f.kind, f.seq, f.payload.to_vec()));
        }
    }
    got.unwrap()
}

#[test]
fn observations_reach_the_board_bit_for_bit() {
    for (slot, bits) in (0..N_OBS).flat_map(|s| ODD_BITS.iter().map(move |&b| (s, b))) {
        let mut values = [1.5f32; N_OBS];
        values[slot] = f32::from_bits(bits);
        let (k, seq, payload) = through_the_wire(&Message::Observation(values), 0x1234);
        assert_eq!((k, seq), (kind::OBSERVATION, 0x1234));
        let Ok(Message::Observation(back)) = Message::decode(k, &payload) else { panic!("slot {slot}") };
        assert_eq!(back.map(f32::to_bits), values.map(f32::to_bits), "slot {slot} bits {bits:#010x}");
    }
}

#[test]
fn a_fixed_phi_of_any_bits_reaches_the_board_which_refuses_the_bad_ones() {
    for bits in ODD_BITS.into_iter().chain([0x3F80_0000, 0x3F80_0001, 0x0000_0000]) {
        let phi = f32::from_bits(bits);
        let config = Message::Config(PlannerConfig {
            planner: PlannerKind::Iqn,
            risk: RiskConfig::Fixed(phi),
            taus: TauConfig::Grid,
        });
        let (k, _, payload) = through_the_wire(&config, 1);
        let Ok(Message::Config(back)) = Message::decode(k, &payload) else { panic!("{bits:#010x}") };
        let RiskConfig::Fixed(got) = back.risk else { panic!() };
        assert_eq!(got.to_bits(), bits);
        // The board builds the planner with eddy-core, which takes only phi in (0, 1].
        static W: eddy_core::IqnWeights = eddy_core::IqnWeights::zeroed();
        let accepted = eddy_core::IqnPlanner::new(&W, eddy_core::Risk::Fixed(got), eddy_core::TauSource::Grid).is_ok();
        assert_eq!(accepted, got > 0.0 && got <= 1.0, "phi bits {bits:#010x}");
    }
}

fn decision_payload(action: u8, flags: u8, fallback: u8, phi: f32, q: [f32; N_ACTIONS]) -> Vec<u8> {
    let mut p = vec![action, flags, fallback];
    p.extend_from_slice(&phi.to_le_bytes());
    for v in q {
        p.extend_from_slice(&v.to_le_bytes());
    }
    p.extend_from_slice(&40u32.to_le_bytes());
    p
}

#[test]
fn decisions_the_host_cannot_act_on_are_refused() {
    // An action outside 0..9, unknown flags, an unknown fallback, Q or phi bits set while
    // flagged absent: all BadPayload.
    let q = [0.5; N_ACTIONS];
    for (what, payload) in [
        ("action 9", decision_payload(9, 0b011, 0, 0.5, q)),
        ("action 255", decision_payload(255, 0b011, 0, 0.5, q)),
        ("unknown flag", decision_payload(1, 0b1011, 0, 0.5, q)),
        ("unknown fallback", decision_payload(1, 0, 6, 0.0, [0.0; N_ACTIONS])),
        ("Q without its flag", decision_payload(1, 0b010, 0, 0.5, q)),
        ("phi without its flag", decision_payload(1, 0b001, 0, 0.5, q)),
    ] {
        assert_eq!(Message::decode(kind::DECISION, &payload), Err(MessageError::BadPayload), "{what}");
    }
    // A board-only fallback is a link-level failure for the host, never a decision.
    let hold = DecisionReport::hold(FallbackReason::WeightsInvalid, 0);
    assert_eq!(hold.to_decision(), None);
    assert_eq!(DecisionReport::hold(FallbackReason::NotConfigured, 0).to_decision(), None);
    assert_eq!(DecisionReport::hold(FallbackReason::AfterReset, 0).to_decision(), None);
    let mut out = [0u8; MAX_PAYLOAD];
    let n = Message::Decision(hold).encode_payload(&mut out);
    let Ok(Message::Decision(back)) = Message::decode(kind::DECISION, &out[..n]) else { panic!() };
    assert_eq!(back.action as usize, Action::SAFE.index());
}

/// Fault L1 (RELIABILITY.md), fixed: a DECISION whose Q values are NaN or infinite, or whose
/// phi is outside (0, 1], may decode (the frame is well formed), but `to_decision` refuses to
/// hand it to the host as an eddy-core `Decision`, whose contract is "Q values always
/// finite, phi in (0, 1]". A valid report next to each checks that the refusal is the values'.
#[test]
fn non_finite_decisions_never_reach_the_host() {
    for (q, phi) in [
        ([f32::NAN; N_ACTIONS], 0.5),
        ([f32::INFINITY; N_ACTIONS], 0.5),
        ([0.5; N_ACTIONS], f32::NAN),
        ([0.5; N_ACTIONS], 0.0),
        ([0.5; N_ACTIONS], 2.0),
    ] {
        let payload = decision_payload(3, 0b011, 0, phi, q);
        if let Ok(Message::Decision(report)) = Message::decode(kind::DECISION, &payload) {
            assert_eq!(report.to_decision(), None, "Q {q:?} phi {phi}");
        }
    }
    for (q, phi) in [([0.5; N_ACTIONS], 0.5), ([-3.0e38; N_ACTIONS], 1.0), ([0.0; N_ACTIONS], f32::MIN_POSITIVE)] {
        let payload = decision_payload(3, 0b011, 0, phi, q);
        let Ok(Message::Decision(report)) = Message::decode(kind::DECISION, &payload) else { panic!("{q:?} {phi}") };
        let decision = report.to_decision().unwrap();
        assert_eq!((decision.action.index(), decision.q_values, decision.phi), (3, Some(q), Some(phi)));
    }
}
