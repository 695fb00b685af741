//! Where a training run's time goes: per-phase wall-clock totals, off unless asked for
//! (`eddy-train train --profile`, or `EDDY_TRAIN_PROFILE=1`).
//!
//! Off, a span costs one relaxed atomic load and no clock read. On, every span reads the
//! monotonic clock twice (about 25 ns each here), negligible against the phases it times
//! (the cheapest, a replay push, is about 0.1 us; the clock overhead shows in it).
//!
//! The totals live in one thread-local table: the trainer is single-threaded, and burn's
//! flex backend runs its kernels on the calling thread here (one core per run), so a
//! span around a burn call measures that call's whole cost.

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

static ENABLED: AtomicBool = AtomicBool::new(false);

/// The phases a run's time is split into.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// The world's step and episode resets (eddy-sim).
    Env,
    /// Epsilon draw and the greedy action through eddy-core (random actions included).
    Act,
    /// Storing a transition.
    ReplayPush,
    /// Drawing a minibatch.
    ReplaySample,
    /// Target network forward and the TD targets (host).
    TargetForward,
    /// Online network forward and the loss (burn's path: autodiff graph building and the
    /// kernels; the host path: [`crate::hostnet`]'s forward).
    OnlineForward,
    /// The backward pass (burn's `loss.backward()`, or [`crate::hostnet`]'s).
    Backward,
    /// Global gradient norm and clipping: no longer timed apart (zero), since
    /// [`crate::adam::HostAdam`] clips and steps in one pass, counted as [`Phase::Optimizer`].
    Clip,
    /// Adam (and, in the same pass, the global-norm clipping).
    Optimizer,
    /// Online weights copied into eddy-core for acting.
    Sync,
    /// Hard target copies.
    TargetCopy,
}

impl Phase {
    /// Every phase, in report order.
    pub const ALL: [Phase; 11] = [
        Phase::Env,
        Phase::Act,
        Phase::ReplayPush,
        Phase::ReplaySample,
        Phase::TargetForward,
        Phase::OnlineForward,
        Phase::Backward,
        Phase::Clip,
        Phase::Optimizer,
        Phase::Sync,
        Phase::TargetCopy,
    ];

    /// The name in the report.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Env => "env",
            Phase::Act => "act",
            Phase::ReplayPush => "replay_push",
            Phase::ReplaySample => "replay_sample",
            Phase::TargetForward => "target_forward",
            Phase::OnlineForward => "online_forward_loss",
            Phase::Backward => "backward",
            Phase::Clip => "clip",
            Phase::Optimizer => "optimizer",
            Phase::Sync => "sync",
            Phase::TargetCopy => "target_copy",
        }
    }
}

/// Totals of one stretch of the run (before or after learning starts).
#[derive(Clone, Debug, Default)]
pub struct Totals {
    /// Seconds per phase, indexed like [`Phase::ALL`].
    pub seconds: [f64; 11],
    /// Calls per phase.
    pub calls: [u64; 11],
}

#[derive(Default)]
struct State {
    /// 0 = before learning starts, 1 = while learning.
    stretch: usize,
    totals: [Totals; 2],
}

thread_local! {
    static STATE: RefCell<State> = RefCell::new(State::default());
}

/// Turns profiling on (for the whole process).
pub fn enable() {
    ENABLED.store(true, Ordering::Relaxed);
}

/// Whether profiling is on.
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Turns profiling on if `EDDY_TRAIN_PROFILE` is set to anything but `0` or empty.
pub fn enable_from_env() {
    if std::env::var("EDDY_TRAIN_PROFILE").is_ok_and(|v| !v.is_empty() && v != "0") {
        enable();
    }
}

/// Which stretch the following spans count in: `false` before learning starts, `true` after.
pub fn set_learning(learning: bool) {
    if enabled() {
        STATE.with(|s| s.borrow_mut().stretch = usize::from(learning));
    }
}

fn add(phase: Phase, seconds: f64) {
    let index = phase as usize;
    STATE.with(|s| {
        let mut s = s.borrow_mut();
        let stretch = s.stretch;
        let t = &mut s.totals[stretch];
        t.seconds[index] += seconds;
        t.calls[index] += 1;
    });
}

/// Times `f` as `phase` when profiling is on; just runs it otherwise.
#[inline]
pub fn time<T>(phase: Phase, f: impl FnOnce() -> T) -> T {
    if !enabled() {
        return f();
    }
    let began = Instant::now();
    let out = f();
    add(phase, began.elapsed().as_secs_f64());
    out
}

/// A span that counts as `phase` from now until it is dropped (nothing when off).
pub struct Span(Option<(Phase, Instant)>);

impl Drop for Span {
    fn drop(&mut self) {
        if let Some((phase, began)) = self.0.take() {
            add(phase, began.elapsed().as_secs_f64());
        }
    }
}

/// Starts a [`Span`].
#[inline]
pub fn span(phase: Phase) -> Span {
    Span(enabled().then(|| (phase, Instant::now())))
}

/// The totals so far: `[before learning starts, while learning]`.
pub fn totals() -> [Totals; 2] {
    STATE.with(|s| s.borrow().totals.clone())
}

/// This thread's CPU time in seconds (Linux: `/proc/thread-self/schedstat`), `None` elsewhere.
/// A few microseconds per call: read at stretch boundaries, never per step.
pub fn thread_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = text.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// One stretch of a run as the loop measured it: steps, wall seconds of the training steps
/// alone, and the thread's CPU seconds from the stretch's first step to its last (what
/// the wall time would be on an idle core).
#[derive(Clone, Copy, Debug, Default)]
pub struct Stretch {
    /// Environment steps.
    pub steps: u64,
    /// Wall-clock seconds inside the training steps.
    pub seconds: f64,
    /// CPU seconds of this thread over the stretch (0 when unknown).
    pub cpu_seconds: f64,
}

/// The report: per stretch, steps, wall seconds, steps/s (wall and CPU time), and each
/// phase's total, share and microseconds per environment step, as text lines.
pub fn report(stretches: &[Stretch; 2]) -> String {
    let totals = totals();
    let mut out = String::new();
    for (i, (stretch, t)) in stretches.iter().zip(&totals).enumerate() {
        let (steps, wall) = (&stretch.steps, &stretch.seconds);
        let name = if i == 0 { "before_learning" } else { "while_learning" };
        let rate = if *wall > 0.0 { *steps as f64 / wall } else { 0.0 };
        let cpu = stretch.cpu_seconds;
        let cpu_rate = if cpu > 0.0 { *steps as f64 / cpu } else { 0.0 };
        out += &format!(
            "profile {name} steps {steps} seconds {wall:.3} steps_per_s {rate:.1} cpu_seconds {cpu:.3} cpu_steps_per_s {cpu_rate:.1}\n"
        );
        let mut timed = 0.0;
        for phase in Phase::ALL {
            let k = phase as usize;
            timed += t.seconds[k];
            let per_step = if *steps > 0 { 1e6 * t.seconds[k] / *steps as f64 } else { 0.0 };
            let share = if *wall > 0.0 { 100.0 * t.seconds[k] / wall } else { 0.0 };
            out += &format!(
                "profile {name} phase {} calls {} seconds {:.4} us_per_step {per_step:.2} share {share:.1}\n",
                phase.name(),
                t.calls[k],
                t.seconds[k]
            );
        }
        let rest = (wall - timed).max(0.0);
        let per_step = if *steps > 0 { 1e6 * rest / *steps as f64 } else { 0.0 };
        let share = if *wall > 0.0 { 100.0 * rest / wall } else { 0.0 };
        out += &format!(
            "profile {name} phase other calls 0 seconds {rest:.4} us_per_step {per_step:.2} share {share:.1}\n"
        );
    }
    out
}
