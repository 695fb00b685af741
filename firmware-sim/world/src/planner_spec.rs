//! Planner specifications as the CLI takes them (`apf`, `ba`, `dqn:WEIGHTS`,
//! `iqn:WEIGHTS[,phi=adaptive|VALUE|risk=MEASURE:...][,taus=paper|grid|random:SEED]`), loaded
//! once and instantiated per episode. [`RISK_HELP`] says what `risk=` takes.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use eddy_core::quant::{QuantIqnPlanner, QuantIqnWeights};
use eddy_core::{
    AdaptiveRule, ApfPlanner, BugPlanner, ConfigError, Distortion, DqnPlanner, DqnWeights, EmbeddingTable, GRID_TAUS,
    IqnPlanner, IqnWeights, K, PAPER_TAUS, Planner, Risk, TauSource, Xoshiro128pp,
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
        /// The risk rule (`phi=` or `risk=`; default the paper's adaptive CVaR), in its
        /// canonical form ([`Risk::canonical`]).
        risk: Risk,
        /// Fraction source.
        taus: TauSpec,
        /// The int16 path (`,quant`: eddy-core's `QuantIqnPlanner`, integer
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

const SPEC_HELP: &str = "expected apf, ba, dqn:WEIGHTS or \
     iqn:WEIGHTS[,phi=adaptive|VALUE|,risk=MEASURE:ETA|MEASURE:NEAR..FAR[@RANGE]][,taus=paper|grid|random:SEED][,quant]";

/// What `risk=` takes (the CLI's --help prints it).
pub const RISK_HELP: &str = "\
risk=MEASURE:ETA          a distortion risk measure at a fixed parameter (Dabney et al. 2018):
                            cvar:ETA  CVaR, ETA in (0, 1] (the same as phi=ETA; 1 = neutral)
                            wang:ETA  Wang, ETA in [-6, 6] (< 0 risk-averse, 0 neutral), e.g. wang:-0.75
                            cpw:ETA   CPW, ETA in [0.3, 10] (1 neutral), e.g. cpw:0.71
                            pow:ETA   Pow, ETA in [-10, 10] (< 0 risk-averse, 0 neutral), e.g. pow:-2
risk=MEASURE:NEAR..FAR[@RANGE]
                          adaptive: ETA moves linearly with the distance d to the nearest sonar
                          return, NEAR at d = 0, FAR from d = RANGE metres on (default 10) and
                          with no return; cvar:0..1 is the paper's rule (= phi=adaptive), e.g.
                          wang:-1.5..0, pow:-3..0@15. A CVaR end point may be 0.";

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
                    let (mut risk, mut taus, mut quant) = (None, TauSpec::Paper, false);
                    for option in parts {
                        if option == "quant" {
                            quant = true;
                            continue;
                        }
                        let mut set_risk = |r: Risk, what: &str| match risk.replace(r) {
                            Some(_) => Err(err(format!("`{what}`: give one phi= or risk=, not several"))),
                            None => Ok(()),
                        };
                        match option.split_once('=') {
                            Some(("phi", "adaptive")) => set_risk(Risk::Adaptive, option)?,
                            Some(("phi", value)) => {
                                let v: f32 =
                                    value.parse().map_err(|_| err(format!("phi `{value}` is not a number")))?;
                                if !(v > 0.0 && v <= 1.0) {
                                    return Err(err(format!("phi {v} is outside (0, 1]")));
                                }
                                set_risk(Risk::Fixed(v), option)?;
                            }
                            Some(("risk", value)) => {
                                let r = parse_risk(value).map_err(|why| err(format!("risk `{value}`: {why}")))?;
                                set_risk(r, option)?;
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
                    let risk = risk.unwrap_or(Risk::Adaptive).canonical();
                    PlannerKind::Iqn { weights: PathBuf::from(path), risk, taus, quant }
                }
                _ => return Err(err(SPEC_HELP.into())),
            },
        };
        Ok(PlannerSpec { text: text.to_owned(), kind })
    }
}

/// Parses what follows `risk=` ([`RISK_HELP`]); the rule is checked ([`Risk::check`]).
pub fn parse_risk(value: &str) -> Result<Risk, String> {
    let (name, param) = value.split_once(':').ok_or("expected MEASURE:ETA or MEASURE:NEAR..FAR[@RANGE]")?;
    let measure =
        Distortion::from_name(name).ok_or_else(|| format!("unknown measure `{name}` (cvar, wang, cpw, pow)"))?;
    let number = |what: &str, text: &str| -> Result<f32, String> {
        text.parse::<f32>().map_err(|_| format!("{what} `{text}` is not a number"))
    };
    let risk = match param.split_once("..") {
        None => Risk::Distorted(measure, number("ETA", param)?),
        Some((near, rest)) => {
            let (far, range) = match rest.split_once('@') {
                Some((far, range)) => (far, number("RANGE", range)?),
                None => (rest, AdaptiveRule::PAPER.range),
            };
            Risk::DistortedAdaptive(
                measure,
                AdaptiveRule { near: number("NEAR", near)?, far: number("FAR", far)?, range },
            )
        }
    };
    risk.check().map_err(|e| e.to_string())?;
    Ok(risk)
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
/// (paper or grid) and a valid risk rule; the table holds the network's input at the fixed
/// parameter, or at the adaptive rule's open-water one ([`Risk::network_input`]; for the
/// paper's adaptive CVaR: the fractions at phi = 1).
fn embedding_table(weights: &IqnWeights, risk: Risk, taus: TauSpec) -> Option<Arc<EmbeddingTable>> {
    let taus = match taus {
        TauSpec::Paper => PAPER_TAUS,
        TauSpec::Grid => GRID_TAUS,
        TauSpec::Random(_) => return None,
    };
    risk.check().ok()?;
    let mut fractions = [0.0f32; K];
    let phi = risk.network_input(risk.open_water_level(), &taus, &mut fractions);
    let mut table = Box::new(EmbeddingTable::zeroed());
    table.fill(weights, &fractions, phi);
    Some(Arc::from(table))
}

impl LoadedPlanner {
    /// Loads the weights the specification names.
    pub fn load(spec: &PlannerSpec) -> Result<LoadedPlanner, WeightsError> {
        let (iqn, dqn) = match &spec.kind {
            PlannerKind::Iqn { weights, .. } => (Some(Arc::from(weights_io::load_iqn(weights)?)), None),
            PlannerKind::Dqn { weights } => (None, Some(Arc::from(weights_io::load_dqn(weights)?))),
            PlannerKind::Apf | PlannerKind::Bug => (None, None),
        };
        Ok(Self::with_weights(spec.clone(), iqn, dqn))
    }

    /// The specification with its weights already in memory instead of read from its file
    /// (the trainer's networks; a planner restored from bytes, as Python's pickle does): the
    /// IQN weights for an IQN specification (quantised here for `,quant`), the DQN weights
    /// for a DQN one; the others are dropped. Without the weights its kind needs, the
    /// planners of [`LoadedPlanner::instantiate`] are refused.
    pub fn with_weights(
        spec: PlannerSpec,
        iqn: Option<Arc<IqnWeights>>,
        dqn: Option<Arc<DqnWeights>>,
    ) -> LoadedPlanner {
        let (mut quant, mut table) = (None, None);
        let (iqn, dqn) = match &spec.kind {
            PlannerKind::Iqn { quant: q, risk, taus, .. } => {
                if let Some(w) = &iqn {
                    if *q {
                        let mut qw = Box::new(QuantIqnWeights::zeroed());
                        qw.quantize_from(w);
                        quant = Some(Arc::from(qw));
                    } else {
                        table = embedding_table(w, *risk, *taus);
                    }
                }
                (iqn, None)
            }
            PlannerKind::Dqn { .. } => (None, dqn),
            PlannerKind::Apf | PlannerKind::Bug => (None, None),
        };
        LoadedPlanner { spec, iqn, dqn, quant, table }
    }

    /// An IQN planner with weights already in memory (tests, the trainer): CVaR, `None` =
    /// the paper's adaptive rule, else the fixed phi.
    pub fn from_iqn(text: &str, weights: Arc<IqnWeights>, phi: Option<f32>, taus: TauSpec) -> LoadedPlanner {
        Self::from_iqn_risk(text, weights, phi.map_or(Risk::Adaptive, Risk::Fixed), taus)
    }

    /// An IQN planner with weights already in memory and any risk rule.
    pub fn from_iqn_risk(text: &str, weights: Arc<IqnWeights>, risk: Risk, taus: TauSpec) -> LoadedPlanner {
        let risk = risk.canonical();
        let spec = PlannerSpec {
            text: text.to_owned(),
            kind: PlannerKind::Iqn { weights: PathBuf::from("(memory)"), risk, taus, quant: false },
        };
        Self::with_weights(spec, Some(weights), None)
    }

    /// A DQN planner with weights already in memory.
    pub fn from_dqn(text: &str, weights: Arc<DqnWeights>) -> LoadedPlanner {
        let spec = PlannerSpec { text: text.to_owned(), kind: PlannerKind::Dqn { weights: PathBuf::from("(memory)") } };
        Self::with_weights(spec, None, Some(weights))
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

    /// The DQN weights, for DQN planners.
    pub fn dqn_weights(&self) -> Option<&DqnWeights> {
        self.dqn.as_deref()
    }

    /// The weight file, if any.
    pub fn weights_path(&self) -> Option<&Path> {
        match &self.spec.kind {
            PlannerKind::Iqn { weights, .. } | PlannerKind::Dqn { weights } => Some(weights),
            _ => None,
        }
    }

    /// A fresh planner for episode `episode` (only random taus depend on it). Fails only for
    /// an in-memory IQN planner built with a risk rule eddy-core refuses.
    pub fn instantiate(&self, episode: u64) -> Result<Box<dyn Planner + Send + '_>, ConfigError> {
        Ok(match (&self.spec.kind, &self.dqn) {
            (PlannerKind::Iqn { risk, taus, quant: true, .. }, _) => {
                let (Some(quant), Some(weights)) = (&self.quant, &self.iqn) else {
                    return Err(ConfigError::PhiOutOfRange);
                };
                Box::new(QuantIqnPlanner::new(quant.net(weights), *risk, tau_source(*taus, episode))?)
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
        let (PlannerKind::Iqn { risk, taus, .. }, Some(weights)) = (&self.spec.kind, &self.iqn) else {
            return Err(ConfigError::PhiOutOfRange);
        };
        let risk = *risk;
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
pub(crate) fn tau_source(taus: TauSpec, episode: u64) -> TauSource {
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
            PlannerKind::Iqn {
                weights: "w.eddy".into(),
                risk: Risk::Fixed(0.25),
                taus: TauSpec::Random(7),
                quant: false
            }
        );
        let p: PlannerSpec = "iqn:w.eddy".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), risk: Risk::Adaptive, taus: TauSpec::Paper, quant: false }
        );
        let p: PlannerSpec = "iqn:w.eddy,quant,phi=0.5".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), risk: Risk::Fixed(0.5), taus: TauSpec::Paper, quant: true }
        );
        let p: PlannerSpec = "iqn:w.eddy,taus=grid,phi=adaptive".parse().unwrap();
        assert_eq!(
            p.kind,
            PlannerKind::Iqn { weights: "w.eddy".into(), risk: Risk::Adaptive, taus: TauSpec::Grid, quant: false }
        );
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
            refused_naming_itself(bad);
        }
    }

    #[test]
    fn parses_every_risk_form() {
        let risk = |text: &str| match text.parse::<PlannerSpec>().map(|p| p.kind) {
            Ok(PlannerKind::Iqn { risk, .. }) => risk,
            other => panic!("{text}: {other:?}"),
        };
        assert_eq!(risk("iqn:w,risk=wang:-0.75"), Risk::Distorted(Distortion::Wang, -0.75));
        assert_eq!(risk("iqn:w,risk=cpw:0.71,taus=grid"), Risk::Distorted(Distortion::Cpw, 0.71));
        assert_eq!(risk("iqn:w,risk=pow:-2"), Risk::Distorted(Distortion::Pow, -2.0));
        // CVaR's long forms are the short ones.
        assert_eq!(risk("iqn:w,risk=cvar:0.25"), Risk::Fixed(0.25));
        assert_eq!(risk("iqn:w,risk=cvar:0..1"), Risk::Adaptive);
        assert_eq!(risk("iqn:w,risk=cvar:0..1@10"), Risk::Adaptive);
        assert_eq!(
            risk("iqn:w,risk=wang:-1.5..0"),
            Risk::DistortedAdaptive(Distortion::Wang, AdaptiveRule { near: -1.5, far: 0.0, range: 10.0 })
        );
        assert_eq!(
            risk("iqn:w,risk=pow:-3..-0.5@15"),
            Risk::DistortedAdaptive(Distortion::Pow, AdaptiveRule { near: -3.0, far: -0.5, range: 15.0 })
        );
        for bad in [
            "iqn:w,risk=wang",
            "iqn:w,risk=norm:0.5",
            "iqn:w,risk=wang:x",
            "iqn:w,risk=wang:-7",
            "iqn:w,risk=cpw:0.1",
            "iqn:w,risk=pow:11",
            "iqn:w,risk=cvar:0",
            "iqn:w,risk=cvar:1.5",
            "iqn:w,risk=wang:-1..0@0",
            "iqn:w,risk=wang:-1..0@x",
            "iqn:w,risk=wang:-1..9",
            "iqn:w,risk=wang:nan",
            "iqn:w,risk=wang:-1,phi=0.5",
            "iqn:w,phi=0.5,phi=adaptive",
        ] {
            refused_naming_itself(bad);
        }
    }

    /// `bad` does not parse, and the error quotes it.
    fn refused_naming_itself(bad: &str) {
        let e = bad.parse::<PlannerSpec>().unwrap_err();
        assert!(e.0.contains(&format!("`{bad}`")), "{e}");
    }

    #[test]
    fn episode_seeds_differ() {
        assert_ne!(episode_seed(1, 0), episode_seed(1, 1));
        assert_ne!(episode_seed(1, 0), episode_seed(2, 0));
        assert_eq!(episode_seed(5, 9), episode_seed(5, 9));
    }
}
