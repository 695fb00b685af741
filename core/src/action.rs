//! The 9 discrete actions: 3 accelerations x 3 turn rates (SPEC section 2).

/// Number of actions (3 accelerations x 3 turn rates).
pub const N_ACTIONS: usize = 9;

/// Linear accelerations in m/s^2, indexed by `a_index`.
pub const ACCELERATIONS: [f64; 3] = [-0.4, 0.0, 0.4];

/// Turn rates in rad/s, indexed by `w_index`.
pub const TURN_RATES: [f64; 3] = [-core::f64::consts::FRAC_PI_6, 0.0, core::f64::consts::FRAC_PI_6];

/// One action, `index = a_index * 3 + w_index`; always in `0..9` by construction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Action(u8);

impl Action {
    /// The action a planner holds when it cannot trust its input or output: decelerate
    /// (a = -0.4 m/s^2) and keep the heading (w = 0). Index 1.
    pub const SAFE: Action = Action(1);

    /// All 9 actions in index order.
    pub const ALL: [Action; N_ACTIONS] =
        [Action(0), Action(1), Action(2), Action(3), Action(4), Action(5), Action(6), Action(7), Action(8)];

    /// The action with this index, or `None` if `index >= 9`.
    pub const fn from_index(index: usize) -> Option<Action> {
        if index < N_ACTIONS { Some(Action(index as u8)) } else { None }
    }

    /// The action from an acceleration index and a turn-rate index (each in `0..3`, else `None`).
    pub const fn from_parts(a_index: usize, w_index: usize) -> Option<Action> {
        if a_index < 3 && w_index < 3 { Some(Action((a_index * 3 + w_index) as u8)) } else { None }
    }

    /// Index in `0..9`.
    pub const fn index(self) -> usize {
        self.0 as usize
    }

    /// Acceleration index in `0..3`.
    pub const fn a_index(self) -> usize {
        self.0 as usize / 3
    }

    /// Turn-rate index in `0..3`.
    pub const fn w_index(self) -> usize {
        self.0 as usize % 3
    }

    /// Acceleration in m/s^2.
    pub const fn acceleration(self) -> f64 {
        match self.a_index() {
            0 => ACCELERATIONS[0],
            1 => ACCELERATIONS[1],
            _ => ACCELERATIONS[2],
        }
    }

    /// Turn rate in rad/s (positive is counter-clockwise).
    pub const fn turn_rate(self) -> f64 {
        match self.w_index() {
            0 => TURN_RATES[0],
            1 => TURN_RATES[1],
            _ => TURN_RATES[2],
        }
    }

    /// Energy cost of one action: |a|/0.4 + |w|/(pi/6), so 0, 1 or 2.
    pub const fn energy(self) -> u8 {
        (self.a_index() != 1) as u8 + (self.w_index() != 1) as u8
    }
}

/// Index of the first maximum of `values` (first max wins, like `numpy.argmax`).
/// `None` if any value is NaN, so a caller can never act on a NaN comparison.
pub fn argmax_first(values: &[f32; N_ACTIONS]) -> Option<Action> {
    let mut best = 0usize;
    let mut best_value = f32::NEG_INFINITY;
    for (index, &value) in values.iter().enumerate() {
        if value.is_nan() {
            return None;
        }
        if index == 0 || value > best_value {
            best = index;
            best_value = value;
        }
    }
    Action::from_index(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_round_trip_and_energy() {
        for index in 0..N_ACTIONS {
            let action = Action::from_index(index).unwrap();
            assert_eq!(Action::from_parts(action.a_index(), action.w_index()), Some(action));
            let energy =
                (action.acceleration() / 0.4).abs() + (action.turn_rate() / (core::f64::consts::PI / 6.0)).abs();
            assert!((energy - f64::from(action.energy())).abs() < 1e-12);
        }
        assert_eq!(Action::from_index(9), None);
        assert_eq!(Action::SAFE.acceleration(), -0.4);
        assert_eq!(Action::SAFE.turn_rate(), 0.0);
    }

    #[test]
    fn argmax_first_max_wins_and_rejects_nan() {
        let mut q = [1.0f32; N_ACTIONS];
        assert_eq!(argmax_first(&q).map(Action::index), Some(0));
        q[4] = 2.0;
        q[7] = 2.0;
        assert_eq!(argmax_first(&q).map(Action::index), Some(4));
        q[8] = f32::NAN;
        assert_eq!(argmax_first(&q), None);
        let q = [f32::NEG_INFINITY; N_ACTIONS];
        assert_eq!(argmax_first(&q).map(Action::index), Some(0));
    }
}
