//! The 9 discrete actions: 3 accelerations x 3 turn rates (SPEC section 2).
//!
//! Defined here rather than taken from eddy-core so that the simulator does not depend on the
//! planner crate; the numbering is the same (`index = a_index * 3 + w_index`).

use core::fmt;

/// Number of actions.
pub const N_ACTIONS: usize = 9;

/// Nominal linear accelerations in m/s^2, indexed by `a_index`.
pub const ACCELERATIONS: [f64; 3] = [-0.4, 0.0, 0.4];

/// Nominal turn rates in rad/s (positive is counter-clockwise), indexed by `w_index`.
pub const TURN_RATES: [f64; 3] = [-core::f64::consts::FRAC_PI_6, 0.0, core::f64::consts::FRAC_PI_6];

/// One action, always in `0..9` by construction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ActionIndex(u8);

/// An action index outside `0..9`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InvalidAction(pub usize);

impl fmt::Display for InvalidAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "action index {} is out of range (expected 0..9)", self.0)
    }
}

impl std::error::Error for InvalidAction {}

impl ActionIndex {
    /// All 9 actions in index order.
    pub const ALL: [ActionIndex; N_ACTIONS] = [
        ActionIndex(0),
        ActionIndex(1),
        ActionIndex(2),
        ActionIndex(3),
        ActionIndex(4),
        ActionIndex(5),
        ActionIndex(6),
        ActionIndex(7),
        ActionIndex(8),
    ];

    /// The action with this index, or an error if `index >= 9`.
    pub const fn new(index: usize) -> Result<ActionIndex, InvalidAction> {
        if index < N_ACTIONS { Ok(ActionIndex(index as u8)) } else { Err(InvalidAction(index)) }
    }

    /// The index in `0..9`.
    pub const fn index(self) -> usize {
        self.0 as usize
    }

    /// The acceleration index in `0..3` (0: -0.4, 1: 0, 2: +0.4 m/s^2).
    pub const fn a_index(self) -> usize {
        self.0 as usize / 3
    }

    /// The turn-rate index in `0..3` (0: -pi/6, 1: 0, 2: +pi/6 rad/s).
    pub const fn w_index(self) -> usize {
        self.0 as usize % 3
    }

    /// The nominal acceleration in m/s^2.
    pub const fn acceleration(self) -> f64 {
        ACCELERATIONS[self.a_index()]
    }

    /// The nominal turn rate in rad/s.
    pub const fn turn_rate(self) -> f64 {
        TURN_RATES[self.w_index()]
    }

    /// Energy cost `|a|/0.4 + |w|/(pi/6)`: 0, 1 or 2, exactly (the paper's energy metric).
    pub const fn energy_cost(self) -> u8 {
        (self.a_index() != 1) as u8 + (self.w_index() != 1) as u8
    }
}

impl TryFrom<usize> for ActionIndex {
    type Error = InvalidAction;

    fn try_from(index: usize) -> Result<Self, Self::Error> {
        ActionIndex::new(index)
    }
}

impl From<ActionIndex> for usize {
    fn from(action: ActionIndex) -> usize {
        action.index()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbering_and_energy() {
        assert!(ActionIndex::new(9).is_err());
        let a = ActionIndex::new(7).unwrap();
        assert_eq!((a.a_index(), a.w_index()), (2, 1));
        assert_eq!(a.acceleration(), 0.4);
        assert_eq!(a.turn_rate(), 0.0);
        assert_eq!(a.energy_cost(), 1);
        assert_eq!(ActionIndex::new(4).unwrap().energy_cost(), 0);
        assert_eq!(ActionIndex::new(0).unwrap().energy_cost(), 2);
        for a in ActionIndex::ALL {
            let cost = a.acceleration().abs() / 0.4 + a.turn_rate().abs() / TURN_RATES[2];
            assert_eq!(cost, f64::from(a.energy_cost()));
        }
    }
}
