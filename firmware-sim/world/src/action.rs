//! The 9 discrete actions: eddy-core's [`Action`] (3 accelerations x 3 turn rates,
//! `index = a_index * 3 + w_index`, SPEC section 2), and the checked conversion from an index
//! that the simulator's API boundary (scenario files, fuzzers, CLI) needs.

use core::fmt;

pub use eddy_core::{ACCELERATIONS, Action, N_ACTIONS, TURN_RATES};

/// An action index outside `0..9`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InvalidAction(pub usize);

impl fmt::Display for InvalidAction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "action index {} is out of range (expected 0..9)", self.0)
    }
}

impl std::error::Error for InvalidAction {}

/// The action with index `index`, or [`InvalidAction`].
pub const fn action(index: usize) -> Result<Action, InvalidAction> {
    match Action::from_index(index) {
        Some(a) => Ok(a),
        None => Err(InvalidAction(index)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbering_and_energy() {
        assert_eq!(action(9), Err(InvalidAction(9)));
        let a = action(7).unwrap();
        assert_eq!((a.a_index(), a.w_index()), (2, 1));
        assert_eq!(a.acceleration(), 0.4);
        assert_eq!(a.turn_rate(), 0.0);
        assert_eq!(a.energy(), 1);
        assert_eq!(action(4).unwrap().energy(), 0);
        assert_eq!(action(0).unwrap().energy(), 2);
        for (i, a) in Action::ALL.into_iter().enumerate() {
            assert_eq!(a.index(), i);
            let cost = a.acceleration().abs() / 0.4 + a.turn_rate().abs() / TURN_RATES[2];
            assert_eq!(cost, f64::from(a.energy()));
        }
    }
}
