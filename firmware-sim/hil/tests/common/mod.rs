//! What the faulty-wire tests share: the invariants every run over the wire must show, from
//! its counters alone.

use eddy_hil::wire::{LaneCounts, LinkCounts};

/// The host's counters `l`, the two lanes (host -> board `b`, board -> host `h`), the actions
/// the episodes took, and the board's frame counts (`frames_ok`, `frames_bad`) against the
/// wire's shadow of its receiver.
pub fn check_wire(
    name: &str,
    l: &LinkCounts,
    b: &LaneCounts,
    h: &LaneCounts,
    steps: u64,
    board: (u64, u64),
    shadow: (u64, u64),
) {
    assert_eq!(l.wrong_actions, 0, "{name}: a wrong action was applied");
    assert_eq!(l.report_mismatches, 0, "{name}: Q values or phi differ from the host's copy of the board's planner");
    assert_eq!(l.fallbacks, l.lost, "{name}: every lost decision became the declared fallback");
    assert_eq!(l.answered + l.lost, l.decisions, "{name}");
    assert_eq!(steps, l.decisions, "{name}: one decision per action");
    for (direction, lane) in [("host -> board", b), ("board -> host", h)] {
        assert_eq!(lane.damaged_accepted, 0, "{name}, {direction}: a damaged frame was accepted");
        assert_eq!(lane.damaged_refused, lane.frames_damaged, "{name}, {direction}: a damaged frame was not refused");
        assert_eq!(lane.intact_refused, 0, "{name}, {direction}: an intact frame was refused");
    }
    assert_eq!(l.refused, h.damaged_refused, "{name}: the host's refusals are the damaged frames");
    assert_eq!(board, shadow, "{name}: the board's STATS agree with the wire's shadow of it");
    // The rates are meaningful: every class fired, decisions were lost, numbers went stale.
    for (class, n) in [
        ("drop", b.dropped + h.dropped),
        ("flip", b.flipped + h.flipped),
        ("dup", b.duplicated + h.duplicated),
        ("delay", b.delays + h.delays),
        ("silence", b.silences + h.silences),
    ] {
        assert!(n > 0, "{name}: no {class} fault was injected: the rates are not meaningful");
    }
    assert!(l.lost > 0 && l.retransmissions > 0 && l.gap_answers > 0 && l.stale_frames > 0, "{name}: {l:?}");
}
