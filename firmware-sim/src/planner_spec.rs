//! Planner specifications as the CLI takes them (`apf`, `ba`, `dqn:WEIGHTS`,
//! `iqn:WEIGHTS[,phi=adaptive|VALUE][,taus=paper|grid|random:SEED]`), loaded once and
//! instantiated per episode.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use eddy_core::quant::{QuantIqnPlanner, QuantIqnWeights};
use eddy_core::{
    ApfPlanner, BugPlanner, ConfigError, DqnPlanner, DqnWeights, EmbeddingTable, GRID_TAUS, IqnPlanner, IqnWeights,
    PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp,
};

use crate::weights_io::{self, WeightsError};

/// Where an IQN planner's quantile fractions come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TauSpec {
    /// The paper's fixed set `arange(0.05, 1, 0.03)` (the default).
    Paper,
    /// The midpoint grid (k + 0.5) / 32.
    Grid,
    /// Fresh draws at every decision. Episode `i` of a run draws from
    /// `Xoshiro128pp::seed_from_u64(episode_seed(SEED, i))`, so results do not depend on the
    /// thread count or on the order episodes run in.
    Random(u64),
}

/// What kind of planner, with its parameters.
#[derive(Clone, Debug, PartialEq)]
pub enum PlannerKind {
    /// Artificial Potential Field.
    Apf,
    /// Bug algorithm.
    Bug,
    /// Greedy DQN from a `.eddy` file.
    Dqn {
        /// Weight file.
        weights: PathBuf,
    },
    /// IQN from a `.eddy` file.
    Iqn {
        /// Weight file.
        weights: PathBuf,
        /// `None` = adaptive, else the fixed phi.
        phi: Option<f32>,
        /// Fraction source.
        taus: TauSpec,
        /// The quantised path (`,quant`: eddy-core's `QuantIqnPlanner`, 12-bit integer
        /// layers) instead of the f32 network.
        quant: bool,
    },
}

/// A parsed planner specification; `text` is what the user wrote (tables and JSON use it).
#[derive(Clone, Debug, PartialEq)]
pub struct PlannerSpec {
    /// The specification as written.
    pub text: String,
    /// The planner.
    pub kind: PlannerKind,
}

/// A specification that cannot be parsed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecError(pub String);

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SpecError {}

const SPEC_HELP: &str =
    "expected apf, ba, dqn:WEIGHTS or iqn:WEIGHTS[,phi=adaptive|VALUE][,taus=paper|grid|random:SEED][,quant]";

impl FromStr for PlannerSpec {
    type Err = SpecError;

    fn from_str(text: &str) -> Result<Self, SpecError> {
        let err = |why: String| SpecError(format!("planner `{text}`: {why}"));
        let kind = match text {
            "apf" => PlannerKind::Apf,
            "ba" | "bug" => PlannerKind::Bug,
            _ => match text.split_once(':') {
                Some(("dqn", path)) if !path.is_empty() => PlannerKind::Dqn { weights: PathBuf::from(path) },
                Some(("iqn", rest)) => {
                    let mut parts = rest.split(',');
                    let path =
                        parts.next().filter(|p| !p.is_empty()).ok_or_else(|| err("missing weight file".into()))?;
                    let (mut phi, mut taus, mut quant) = (None, TauSpec::Paper, false);
                    for option in parts {
                        if option == "quant" {
                            quant = true;
                            continue;
                        }
                        match option.split_once('=') {
                            Some(("phi", "adaptive")) => phi = None,
                            Some(("phi", value)) => {
                                let v: f32 =
                                    value.parse().map_err(|_| err(format!("phi `{value}` is not a number")))?;
                                if !(v > 0.0 && v <= 1.0) {
                                    return Err(err(format!("phi {v} is outside (0, 1]")));
                                }
                                phi = Some(v);
                            }
                            Some(("taus", "paper")) => taus = TauSpec::Paper,
                            Some(("taus", "grid")) => taus = TauSpec::Grid,
                            Some(("taus", value)) => match value.strip_prefix("random:").map(str::parse::<u64>) {
                                Some(Ok(seed)) => taus = TauSpec::Random(seed),
                                _ => return Err(err(format!("taus `{value}`: expected paper, grid or random:SEED"))),
                            },
                            _ => return Err(err(format!("unknown option `{option}`; {SPEC_HELP}"))),
                        }
                    }
                    PlannerKind::Iqn { weights: PathBuf::from(path), phi, taus, quant }
                }
                _ => return Err(err(SPEC_HELP.into())),
            },
        };
        Ok(PlannerSpec { text: text.to_owned(), kind })
    }
}

/// The per-episode seed of `taus=random:SEED` (SplitMix64 finaliser of the pair).
pub fn episode_seed(seed: u64, episode: u64) -> u64 {
    let mut z = seed ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A specification with its weights loaded, shareable across threads.
#[derive(Clone, Debug)]
pub struct LoadedPlanner {
    /// The specification.
    pub spec: PlannerSpec,
    iqn: Option<Arc<IqnWeights>>,
    dqn: Option<Arc<DqnWeights>>,
    quant: Option<Arc<QuantIqnWeights>>,
    /// The cosine embedding of the fixed fractions at the planner's fixed phi (adaptive: at
    /// phi = 1, for every decision without an obstacle in range), computed once at load: the
    /// firmware's flash tables on the host (same bits, about half the work per decision).
    table: Option<Arc<EmbeddingTable>>,
}

/// The embedding table an IQN planner with these settings can use, if any: fixed fractions
/// (paper or grid) and a phi in (0, 1] (adaptive: phi = 1).
fn embedding_table(weights: &IqnWeights, phi: Option<f32>, taus: TauSpec) -> Option<Arc<EmbeddingTable>> {
    let fractions = match taus {
        TauSpec::Paper => PAPER_TAUS,
        TauSpec::Grid => GRID_TAUS,
        TauSpec::Random(_) => return None,
    };
    let phi = phi.unwrap_or(1.0);
    if !(phi > 0.0 && phi <= 1.0) {
        return None;
    }
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(weights, &fractions, phi);
    Some(Arc::from(table))
}

impl LoadedPlanner {
    /// Loads the weights the specification names.
    pub fn load(spec: &PlannerSpec) -> Result<LoadedPlanner, WeightsError> {
        let (mut iqn, mut dqn, mut quant, mut table) = (None, None, None, None);
        match &spec.kind {
            PlannerKind::Iqn { weights, quant: q, phi, taus } => {
                let w: Arc<IqnWeights> = Arc::from(weights_io::load_iqn(weights)?);
                if *q {
                    let mut qw = Box::new(QuantIqnWeights::zeroed());
                    qw.quantize_from(&w);
                    quant = Some(Arc::from(qw));
                } else {
                    table = embedding_table(&w, *phi, *taus);
                }
                iqn = Some(w);
            }
            PlannerKind::Dqn { weights } => dqn = Some(Arc::from(weights_io::load_dqn(weights)?)),
            PlannerKind::Apf | PlannerKind::Bug => {}
        }
        Ok(LoadedPlanner { spec: spec.clone(), iqn, dqn, quant, table })
    }

    /// An IQN planner with weights already in memory (tests, the trainer).
    pub fn from_iqn(text: &str, weights: Arc<IqnWeights>, phi: Option<f32>, taus: TauSpec) -> LoadedPlanner {
        let spec = PlannerSpec {
            text: text.to_owned(),
            kind: PlannerKind::Iqn { weights: PathBuf::from("(memory)"), phi, taus, quant: false },
        };
        let table = embedding_table(&weights, phi, taus);
        LoadedPlanner { spec, iqn: Some(weights), dqn: None, quant: None, table }
    }

    /// A DQN planner with weights already in memory.
    pub fn from_dqn(text: &str, weights: Arc<DqnWeights>) -> LoadedPlanner {
        let spec = PlannerSpec { text: text.to_owned(), kind: PlannerKind::Dqn { weights: PathBuf::from("(memory)") } };
        LoadedPlanner { spec, iqn: None, dqn: Some(weights), quant: None, table: None }
    }

    /// A classical planner (no weights).
    pub fn classic(kind: PlannerKind) -> LoadedPlanner {
        let text = if kind == PlannerKind::Apf { "apf" } else { "ba" };
        LoadedPlanner {
            spec: PlannerSpec { text: text.to_owned(), kind },
            iqn: None,
            dqn: None,
            quant: None,
            table: None,
        }
    }

    /// The IQN weights, for IQN planners.
    pub fn iqn_weights(&self) -> Option<&IqnWeights> {
        self.iqn.as_deref()
    }

    /// The weight file, if any.
    pub fn weights_path(&self) -> Option<&Path> {
        match &self.spec.kind {
            PlannerKind::Iqn { weights, .. } | PlannerKind::Dqn { weights } => Some(weights),
            _ => None,
        }
    }

    /// A fresh planner for episode `episode` (only random taus depend on it). Fails only for
    /// an in-memory IQN planner built with a phi outside (0, 1].
    pub fn instantiate(&self, episode: u64) -> Result<Box<dyn Planner + '_>, ConfigError> {
        Ok(match (&self.spec.kind, &self.dqn) {
            (PlannerKind::Iqn { phi, taus, quant: true, .. }, _) => {
                let Some(weights) = &self.quant else { return Err(ConfigError::PhiOutOfRange) };
                let risk = phi.map_or(Risk::Adaptive, Risk::Fixed);
                Box::new(QuantIqnPlanner::new(weights, risk, tau_source(*taus, episode))?)
            }
            (PlannerKind::Iqn { .. }, _) => Box::new(self.instantiate_iqn(episode)?),
            (PlannerKind::Dqn { .. }, Some(weights)) => Box::new(DqnPlanner::new(weights)),
            (PlannerKind::Apf, _) => Box::new(ApfPlanner::new()),
            _ => Box::new(BugPlanner::new()),
        })
    }

    /// The concrete IQN planner of episode `episode`; for a non-IQN specification, an IQN
    /// over zero weights is never returned: the error is `PhiOutOfRange`.
    pub fn instantiate_iqn(&self, episode: u64) -> Result<IqnPlanner<'_>, ConfigError> {
        let (PlannerKind::Iqn { phi, taus, .. }, Some(weights)) = (&self.spec.kind, &self.iqn) else {
            return Err(ConfigError::PhiOutOfRange);
        };
        let risk = phi.map_or(Risk::Adaptive, Risk::Fixed);
        match &self.table {
            Some(table) => IqnPlanner::with_embedding(weights, risk, tau_source(*taus, episode), table),
            None => IqnPlanner::new(weights, risk, tau_source(*taus, episode)),
        }
    }

    /// The embedding table the IQN planners of this specification read, if any.
    pub fn embedding_table(&self) -> Option<&EmbeddingTable> {
        self.table.as_deref()
    }
}

/// The fraction source of `taus` for episode `episode`.
fn tau_source(taus: TauSpec, episode: u64) -> TauSource {
    match taus {
        TauSpec::Paper => TauSource::Paper,
        TauSpec::Grid => TauSource::Grid,
        TauSpec::Random(seed) => TauSource::Random(Xoshiro128pp::seed_from_u64(episode_seed(seed, episode))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_form() {
        let p: PlannerSpec = "iqn:w.eddy,phi=0.25,taus=random:7".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), phi: Some(0.25), taus: TauSpec::Random(7), quant: false }
        );
        let p: PlannerSpec = "iqn:w.eddy".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), phi: None, taus: TauSpec::Paper, quant: false }
        );
        let p: PlannerSpec = "iqn:w.eddy,quant,phi=0.5".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), phi: Some(0.5), taus: TauSpec::Paper, quant: true }
        );
        let p: PlannerSpec = "iqn:w.eddy,taus=grid,phi=adaptive".parse().unwrap();
        assert_eq!(p.kind, PlannerKind::Iqn { weights: "w.eddy".into(), phi: None, taus: TauSpec::Grid, quant: false });
        assert_eq!("dqn:d.eddy".parse::<PlannerSpec>().unwrap().kind, PlannerKind::Dqn { weights: "d.eddy".into() });
        assert_eq!("apf".parse::<PlannerSpec>().unwrap().kind, PlannerKind::Apf);
        assert_eq!("ba".parse::<PlannerSpec>().unwrap().kind, PlannerKind::Bug);
        for bad in [
            "",
            "iqn:",
            "iqn:w,phi=0",
            "iqn:w,phi=1.5",
            "iqn:w,phi=x",
            "iqn:w,taus=random:x",
            "iqn:w,foo=1",
            "dqn:",
            "pid",
        ] {
            let e = bad.parse::<PlannerSpec>().unwrap_err();
            assert!(e.0.contains(&format!("`{bad}`")), "{e}");
        }
    }

    #[test]
    fn episode_seeds_differ() {
        assert_ne!(episode_seed(1, 0), episode_seed(1, 1));
        assert_ne!(episode_seed(1, 0), episode_seed(2, 0));
        assert_eq!(episode_seed(5, 9), episode_seed(5, 9));
    }
}
