//! # The no-panic proof of eddy-core (and of eddy-link's receive path and eddy-capi's C ABI)
//!
//! A thumbv7em-none-eabihf binary that calls every decision and decoding entry point, and
//! every function of the C library (`capi/`, [`c_api`]), on
//! inputs the optimiser cannot see ([`black_box`]), built with the firmware's release
//! profile. Its panic handler (eddy-capi's, feature `nopanic-proof`) calls
//! `eddy_core_must_not_panic`, which no object defines,
//! and the link drops every section that the entry point cannot reach (`--gc-sections`).
//! So if any call to the panic machinery (an index out of bounds, an `unwrap`, an overflow
//! check, a division by zero, ...) survives optimisation anywhere below these calls, the
//! panic handler is live and the link fails with
//! `undefined symbol: eddy_core_must_not_panic`. A build that links is the proof.
//!
//! `--features canary` adds one input-dependent `unwrap`: that build must fail to link,
//! which shows that the check is not vacuous. `--profile size --features decode-only` proves
//! the decision and decoding paths (without the encoders) at opt-level "s". The image is
//! never run.
#![no_std]
#![no_main]

use core::hint::black_box;

use eddy_core::multi::{
    MultiApfPlanner, MultiDqnPlanner, MultiDqnWeights, MultiIqnPlanner, MultiIqnWeights, MultiObservation,
    MultiRvoPlanner, N_MULTI_OBS, nearest_clearance,
};
use eddy_core::quant::QuantIqnPlanner;
#[cfg(not(feature = "decode-only"))]
use eddy_core::weights::{NetworkWeights, encode_into};
use eddy_core::weights::{check_in_place, decode_into, in_place_id, inspect};
use eddy_core::{
    AdaptiveRule, ApfPlanner, BugPlanner, Distortion, DqnPlanner, DqnWeights, EmbeddingTable, IqnPlanner, IqnWeights,
    K, N_OBS, Observation, PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp, adaptive_phi, normal,
};
#[cfg(not(feature = "decode-only"))]
use eddy_link::{DecisionReport, MAX_FRAME, MAX_PAYLOAD};
use eddy_link::{Message, Parser, SeqCheck, parse_body};

// The panic handler is eddy-capi's, built with its feature `nopanic-proof`: it calls
// `eddy_core_must_not_panic`, which no object defines (Cargo.toml says why it lives there).
use eddy_capi as _;

/// Input bytes: opaque to the optimiser, so every length and value is possible.
static INPUT: [u8; 512] = [0; 512];
static IQN: IqnWeights = IqnWeights::zeroed();
static DQN: DqnWeights = DqnWeights::zeroed();
static TABLE: EmbeddingTable = EmbeddingTable::zeroed();
static MULTI_IQN: MultiIqnWeights = MultiIqnWeights::zeroed();
static MULTI_DQN: MultiDqnWeights = MultiDqnWeights::zeroed();

fn bytes() -> &'static [u8] {
    black_box(&INPUT[..])
}

fn observation() -> Observation {
    let values: [f32; N_OBS] = black_box([0.0; N_OBS]);
    black_box(Observation::from_array(&values))
}

/// The weight decoder (both networks), the header reader, the in-place check and the encoder.
fn weights() {
    let mut iqn = IqnWeights::zeroed();
    let _ = black_box(decode_into(bytes(), &mut iqn));
    black_box(&iqn);
    let mut dqn = DqnWeights::zeroed();
    let _ = black_box(decode_into(bytes(), &mut dqn));
    black_box(&dqn);
    let mut multi_iqn = MultiIqnWeights::zeroed();
    let _ = black_box(decode_into(bytes(), &mut multi_iqn));
    black_box(&multi_iqn);
    let mut multi_dqn = MultiDqnWeights::zeroed();
    let _ = black_box(decode_into(bytes(), &mut multi_dqn));
    black_box(&multi_dqn);
    let _ = black_box(check_in_place(bytes(), black_box(&MULTI_IQN)));
    let _ = black_box(inspect(bytes()));
    // The firmware's boot check: weights in place (flash) with their file's header.
    let _ = black_box(check_in_place(bytes(), black_box(&IQN)));
    let _ = black_box(check_in_place(bytes(), black_box(&DQN)));
    let _ = black_box(in_place_id(bytes(), black_box(&IQN)));
    let _ = black_box(in_place_id(bytes(), black_box(&DQN)));
    #[cfg(not(feature = "decode-only"))]
    encoder();
}

/// The encoder (used on the host; the firmware never calls it).
#[cfg(not(feature = "decode-only"))]
fn encoder() {
    let mut buf = [0u8; IqnWeights::ENCODED_LEN_MAX];
    let _ = black_box(encode_into(black_box(&IQN), black_box(&mut buf[..])));
    black_box(&buf);
}

/// Every planner with every configuration the firmware can be sent: risk and tau source are
/// chosen at run time, as the firmware's CONFIG handler does.
fn planners() {
    let obs = observation();
    let measure = match black_box(0u8) {
        0 => Distortion::Cvar,
        1 => Distortion::Wang,
        2 => Distortion::Cpw,
        _ => Distortion::Pow,
    };
    let rule = AdaptiveRule { near: black_box(-1.0), far: black_box(0.0), range: black_box(10.0) };
    let risk = match black_box(0u8) {
        0 => Risk::Adaptive,
        1 => Risk::Fixed(black_box(0.5)),
        2 => Risk::Distorted(measure, black_box(-0.75)),
        _ => Risk::DistortedAdaptive(measure, rule),
    };
    // The distortions on their own, on any fractions and parameter.
    let mut distorted = [0.0f32; K];
    measure.apply_all(black_box(0.3), &black_box([0.5; K]), &mut distorted);
    black_box(&distorted);
    black_box(normal::quantile(black_box(0.3)));
    black_box(normal::cdf(black_box(0.3)));
    let _ = black_box(risk.check());
    let taus = match black_box(0u8) {
        0 => TauSource::Paper,
        1 => TauSource::Grid,
        2 => TauSource::Random(Xoshiro128pp::seed_from_u64(black_box(7))),
        _ => TauSource::Custom(black_box([0.5; K])),
    };
    if let Ok(mut iqn) = IqnPlanner::new(black_box(&IQN), risk, taus.clone()) {
        black_box(iqn.decide(&obs));
        black_box(iqn.decide(&observation()));
        black_box(iqn.quantiles());
        black_box(iqn.taus());
        black_box(iqn.distorted_taus());
        black_box(iqn.level());
    }
    // With the cosine-embedding table (the firmware's CONFIG path: checked, then read).
    if let Ok(mut iqn) = IqnPlanner::with_embedding(black_box(&IQN), risk, taus, black_box(&TABLE)) {
        black_box(iqn.decide(&obs));
    }
    let mut table = EmbeddingTable::zeroed();
    table.fill(black_box(&IQN), black_box(&PAPER_TAUS), black_box(1.0));
    black_box(table.is_for(black_box(&IQN)));
    black_box(&table);
    int16(&obs, risk, taus_for_int16());
    black_box(DqnPlanner::new(black_box(&DQN)).decide(&obs));
    black_box(ApfPlanner::new().decide(&obs));
    black_box(ApfPlanner::force(&obs));
    black_box(BugPlanner::new().decide(&obs));
    black_box(adaptive_phi(&obs));
    multi(risk, taus_for_int16());
}

/// The multi-vessel planners (issue 30), from f32 and from f64 observations.
fn multi(risk: Risk, taus: TauSource) {
    let values: [f32; N_MULTI_OBS] = black_box([0.0; N_MULTI_OBS]);
    let obs = black_box(MultiObservation::from_f32(&values));
    let wide: [f64; N_MULTI_OBS] = black_box([0.0; N_MULTI_OBS]);
    let obs64 = black_box(MultiObservation::from_f64(&wide));
    black_box(nearest_clearance(&wide));
    if let Ok(mut p) = MultiIqnPlanner::new(black_box(&MULTI_IQN), risk, taus) {
        black_box(p.decide(&obs));
        black_box(p.decide(&obs64));
        black_box(p.quantiles());
    }
    black_box(MultiDqnPlanner::new(black_box(&MULTI_DQN)).decide(&obs));
    multi_int16(&obs, &obs64, risk, taus_for_int16());
    black_box(MultiApfPlanner::new().decide(&obs64));
    black_box(MultiRvoPlanner::new().decide(&obs64));
    black_box(MultiRvoPlanner::half_plane(&obs));
}

/// The multi-vessel int16 path: quantising, the planner.
fn multi_int16(obs: &MultiObservation, obs64: &MultiObservation, risk: Risk, taus: TauSource) {
    use eddy_core::multi::quant::{MultiQuantIqnPlanner, MultiQuantIqnWeights};
    static QUANT: MultiQuantIqnWeights = MultiQuantIqnWeights::zeroed();
    if let Ok(mut p) = MultiQuantIqnPlanner::new(black_box(&QUANT).net(black_box(&MULTI_IQN)), risk, taus) {
        black_box(p.decide(obs));
        black_box(p.decide(obs64));
        black_box(p.quantiles());
    }
    let mut q = MultiQuantIqnWeights::zeroed();
    q.quantize_from(black_box(&MULTI_IQN));
    black_box(&q);
}

fn taus_for_int16() -> TauSource {
    match black_box(0u8) {
        0 => TauSource::Paper,
        1 => TauSource::Grid,
        2 => TauSource::Random(Xoshiro128pp::seed_from_u64(black_box(9))),
        _ => TauSource::Custom(black_box([0.5; K])),
    }
}

/// The int16 path (eddy-core `quant`, the firmware's CONFIG planner 5): quantising weights
/// into the board's three parts, the open-water table, the planner with and without it, the
/// integer cosines and the kernel on any slices.
fn int16(obs: &Observation, risk: Risk, taus: TauSource) {
    use eddy_core::quant::{QLayer, QuantHead, QuantNet, QuantTable, kernel, quantize_into};
    static EMBEDDING: QLayer<64, 208> = QLayer::zeroed();
    static HIDDEN: QLayer<208, 64> = QLayer::zeroed();
    static HEAD: QuantHead = QuantHead::zeroed();
    static QTABLE: QuantTable = QuantTable::zeroed();
    let net = QuantNet {
        encoders: &black_box(&IQN).encoders,
        cos_embedding: black_box(&EMBEDDING),
        hidden_layer: black_box(&HIDDEN),
        head: black_box(&HEAD),
    };
    if let Ok(mut p) = QuantIqnPlanner::new(net, risk, taus.clone()) {
        black_box(p.decide(obs));
        black_box(p.decide(&observation()));
        black_box(p.quantiles());
        black_box(p.taus());
    }
    if let Ok(mut p) = QuantIqnPlanner::with_table(net, black_box(&QTABLE), risk, taus) {
        black_box(p.decide(obs));
    }
    let mut c = [0i16; 64];
    net.cosines(black_box(0.37), &mut c);
    black_box(&c);
    // Any lengths and offsets (so any alignment) of the inputs and weights.
    static BUF: [i16; 512] = [0; 512];
    let (x, w) = BUF.split_at(black_box(300usize).min(BUF.len()));
    let x = x.get(black_box(1usize)..).unwrap_or(&[]);
    black_box(kernel(black_box(x), black_box(w)));
    let mut e = QLayer::<64, 208>::zeroed();
    let mut h = QLayer::<208, 64>::zeroed();
    let mut head = QuantHead::zeroed();
    quantize_into(black_box(&IQN), &mut e, &mut h, &mut head);
    let net = QuantNet { encoders: &IQN.encoders, cos_embedding: &e, hidden_layer: &h, head: &head };
    let mut table = QuantTable::zeroed();
    table.fill(net, black_box(&PAPER_TAUS), black_box(1.0));
    black_box(table.is_for(net));
    black_box(&table);
}

/// Every function of the C library (`eddy-capi`), on pointers and lengths the optimiser
/// cannot see (NULL or not, any alignment, any configuration).
fn c_api() {
    use core::mem::MaybeUninit;
    use eddy_capi::*;
    let mut state = MaybeUninit::<eddy_iqn_state>::uninit();
    let state = black_box(state.as_mut_ptr());
    let input = bytes();
    let mut info = MaybeUninit::<eddy_load_info>::uninit();
    let mut config = eddy_iqn_config_paper();
    config.risk.mode = black_box(config.risk.mode);
    config.risk.param = black_box(config.risk.param);
    config.taus = black_box(config.taus);
    config.custom_taus = black_box(config.custom_taus);
    config.precision = black_box(config.precision);
    let mut int16 = MaybeUninit::<eddy_iqn_int16>::uninit();
    let int16 = black_box(int16.as_mut_ptr());
    let obs: [f32; N_OBS] = black_box([0.0; N_OBS]);
    let mut out = MaybeUninit::<eddy_decision>::uninit();
    let mut quantiles = [0.0f32; K * eddy_core::N_ACTIONS];
    let mut taus = [0.0f32; K];
    // SAFETY: never run (the image is only linked); the pointers are valid for their sizes.
    unsafe {
        black_box(eddy_iqn_init(state));
        black_box(eddy_iqn_load(state, black_box(input.as_ptr()), input.len(), black_box(info.as_mut_ptr())));
        black_box(eddy_iqn_attach_int16(state, int16));
        black_box(eddy_iqn_configure(state, black_box(&config)));
        black_box(eddy_iqn_decide(state, black_box(obs.as_ptr()), black_box(out.as_mut_ptr())));
        black_box(eddy_iqn_last_quantiles(state, black_box(quantiles.as_mut_ptr()), black_box(taus.as_mut_ptr())));
        // Weights kept in place: the image decoder, the prefix, the in-place check, the rest.
        let mut image = MaybeUninit::<eddy_iqn_weights>::uninit();
        let image = black_box(image.as_mut_ptr());
        let mut flash = MaybeUninit::<eddy_iqn_flash_state>::uninit();
        let flash = black_box(flash.as_mut_ptr());
        let mut prefix_len = 0usize;
        black_box(eddy_iqn_weights_decode(image, black_box(input.as_ptr()), input.len(), black_box(info.as_mut_ptr())));
        black_box(eddy_iqn_file_prefix_len(black_box(input.as_ptr()), input.len(), black_box(&mut prefix_len)));
        black_box(eddy_iqn_flash_init(
            flash,
            image,
            black_box(input.as_ptr()),
            black_box(prefix_len),
            info.as_mut_ptr(),
        ));
        black_box(eddy_iqn_flash_attach_int16(flash, int16));
        black_box(eddy_iqn_flash_configure(flash, black_box(&config)));
        black_box(eddy_iqn_flash_decide(flash, black_box(obs.as_ptr()), black_box(out.as_mut_ptr())));
        black_box(eddy_iqn_flash_last_quantiles(
            flash,
            black_box(quantiles.as_mut_ptr()),
            black_box(taus.as_mut_ptr()),
        ));
    }
    black_box(eddy_status_str(black_box(3)));
    black_box((eddy_abi_version(), eddy_iqn_state_size(), eddy_iqn_state_align(), eddy_iqn_int16_size()));
    black_box((&out, &info, &quantiles, &taus));
}

/// eddy-link, the firmware's receive and send path: the streaming parser, message decoding,
/// sequence check, and encoding a reply.
fn link() {
    let mut parser = Parser::new();
    let mut seq = SeqCheck::new();
    for &byte in bytes() {
        if let Some(Ok(frame)) = parser.push(byte) {
            let _ = black_box(seq.check(frame.seq));
            let _ = black_box(Message::decode(frame.kind, frame.payload));
        }
    }
    let _ = black_box(parse_body(bytes()));
    #[cfg(not(feature = "decode-only"))]
    replies();
}

/// The firmware's replies: a decision report, encoded into a frame.
#[cfg(not(feature = "decode-only"))]
fn replies() {
    let decision = black_box(ApfPlanner::new().decide(&observation()));
    let report = DecisionReport::from_decision(&decision, black_box(40), black_box(false));
    black_box(report.to_decision());
    let mut wire = [0u8; MAX_FRAME];
    let _ = black_box(Message::Decision(report).encode_frame(black_box(3), &mut wire));
    let mut payload = [0u8; MAX_PAYLOAD];
    let message = black_box(Message::Observation(black_box([1.0; N_OBS])));
    black_box(message.encode_payload(&mut payload));
    black_box(&wire);
}

#[cfg(feature = "canary")]
fn canary() {
    // Input-dependent: the optimiser cannot prove the slice non-empty.
    black_box(bytes().first().copied().unwrap());
}

/// The entry point `nopanic.ld` names.
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    weights();
    planners();
    c_api();
    link();
    #[cfg(feature = "canary")]
    canary();
    loop {
        core::hint::spin_loop();
    }
}
