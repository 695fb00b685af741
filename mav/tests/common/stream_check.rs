// The property the fuzz target (`mav/fuzz`, nightly + cargo-fuzz) and the stable test
// (`tests/stream.rs`) check on every input; `include!`d by both.
//
// - the receiver and the companion never panic, whatever the bytes;
// - an accepted frame is a message of the dialect that re-encodes to a frame the receiver
//   accepts again as the same message (same sender, sequence and fields);
// - the receiver's counters add up;
// - whatever came before, 280 zero bytes and one valid frame: that frame is accepted (resync).
#[allow(dead_code)]
fn check_stream(data: &[u8]) {
    use eddy_mav::dialect::{HEARTBEAT_DATA, MavMessage};
    use eddy_mav::mavlink::MavHeader;
    use eddy_mav::{Companion, CompanionConfig, Encoded, FrameParser, Tick};

    let mut parser = FrameParser::new();
    let mut companion = Companion::new(CompanionConfig::default());
    let (mut accepted, mut refused) = (0u32, 0u32);
    for &b in data {
        match parser.push(b) {
            None => {}
            Some(Err(_)) => refused += 1,
            Some(Ok(rx)) => {
                accepted += 1;
                let again = Encoded::new(rx.header, &rx.message);
                let mut p2 = FrameParser::new();
                let back: Vec<_> = again.bytes().iter().filter_map(|&b| p2.push(b)).collect();
                match back.as_slice() {
                    [Ok(r2)] => assert_eq!(format!("{r2:?}"), format!("{rx:?}")),
                    other => panic!("re-encoded {rx:?} came back as {other:?}"),
                }
                if let Some(Tick::Decide(obs)) = companion.receive(&rx.header, &rx.message, parser.last_payload()) {
                    for action in eddy_core::Action::ALL {
                        let _ = companion.setpoint(action, &obs);
                    }
                }
                let _ = companion.safe_setpoint();
                let _ = companion.heartbeat_due();
            }
        }
    }
    assert_eq!((parser.stats.accepted, parser.stats.refused), (accepted, refused));
    for _ in 0..280 {
        let _ = parser.push(0);
    }
    let header = MavHeader { system_id: 1, component_id: 1, sequence: 42 };
    let frame = Encoded::new(header, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    let got: Vec<_> = frame.bytes().iter().filter_map(|&b| parser.push(b)).collect();
    assert!(matches!(got.as_slice(), [Ok(r)] if r.header == header), "no resync: {got:?}");
}
