//! The current: a superposition of Rankine vortices (SPEC section 1).

use core::f64::consts::PI;

use crate::scenario::Core;

/// `|(x, y)|` rounded as the authors' `np.linalg.norm` rounds it: numpy takes the norm of a
/// vector as `sqrt(x . x)` through BLAS `ddot`, whose loop contracts to a fused multiply-add,
/// `sqrt(fma(y, y, x * x))`. With it the flow probes of `golden_env.json` match bit for bit
/// (the plain `sqrt(x * x + y * y)` leaves a quarter of them 1 ulp off).
pub(crate) fn numpy_norm(x: f64, y: f64) -> f64 {
    y.mul_add(y, x * x).sqrt()
}

/// How numpy's BLAS rounded the two-term dot products (norms, 2x2 products) on the machine
/// that made a reference data set: its OpenBLAS kernel fuses the multiply-add or does not,
/// depending on the CPU it ran on. The single-vessel reference (`shared/reference/`) was made
/// with fused kernels; the multi-vessel one (`shared/reference-multi/`) with plain ones
/// (checked there with the authors' numpy 1.26.4: `np.linalg.norm` of a pair equals
/// `sqrt(x*x + y*y)` on 2,000 of 2,000 random pairs, the fused form on 1,832).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Rounding {
    /// `sqrt(fma(y, y, x x))`, `fma(a1, b1, a0 b0)`.
    Fused,
    /// `sqrt(x x + y y)`, `a0 b0 + a1 b1`.
    Plain,
}

impl Rounding {
    /// `x x + y y`, rounded this way.
    pub(crate) fn squared(self, x: f64, y: f64) -> f64 {
        match self {
            Rounding::Fused => y.mul_add(y, x * x),
            Rounding::Plain => x * x + y * y,
        }
    }

    /// `a0 b0 + a1 b1`, rounded this way.
    pub(crate) fn dot(self, a: [f64; 2], b: [f64; 2]) -> f64 {
        match self {
            Rounding::Fused => a[1].mul_add(b[1], a[0] * b[0]),
            Rounding::Plain => a[0] * b[0] + a[1] * b[1],
        }
    }
}

/// Up to this many cores the distance ordering lives on the stack; more allocate once per call.
const STACK_CORES: usize = 16;

/// Flow velocity (m/s, world frame) at `(x, y)`: the sum of every core's tangential velocity.
///
/// Each core at distance `d` contributes speed `Gamma/(2 pi r0^2) * d` inside the core
/// (`d <= r0`) and `Gamma/(2 pi d)` outside, along `(-u.y, u.x)` (clockwise) or `(u.y, -u.x)`
/// (counter-clockwise), `u` the unit vector from the query point to the core.
///
/// The terms are added in order of increasing distance, ties in list order: the authors take
/// the order from a KDTree query, and addition order decides the last bits. A core at distance
/// exactly 0 contributes nothing (the limit of its speed `~ d`; the authors' code gets 0/0 =
/// NaN there), so the result is finite for finite inputs and continuous at core centres.
pub fn flow_at(cores: &[Core], core_radius: f64, x: f64, y: f64) -> [f64; 2] {
    flow_rounded(cores, core_radius, x, y, Rounding::Fused)
}

/// [`flow_at`] with the distances rounded `rounding`'s way.
pub(crate) fn flow_rounded(cores: &[Core], core_radius: f64, x: f64, y: f64, rounding: Rounding) -> [f64; 2] {
    if cores.len() <= STACK_CORES {
        let mut order = [(0.0, 0usize); STACK_CORES];
        sum_by_distance(cores, core_radius, x, y, &mut order[..cores.len()], rounding)
    } else {
        let mut order = vec![(0.0, 0usize); cores.len()];
        sum_by_distance(cores, core_radius, x, y, &mut order, rounding)
    }
}

fn sum_by_distance(
    cores: &[Core],
    r0: f64,
    x: f64,
    y: f64,
    order: &mut [(f64, usize)],
    rounding: Rounding,
) -> [f64; 2] {
    for (slot, (i, core)) in order.iter_mut().zip(cores.iter().enumerate()) {
        let dx = core.x - x;
        let dy = core.y - y;
        *slot = (rounding.squared(dx, dy), i);
    }
    // Insertion sort: stable (ties keep list order) and fastest for the 4 to 8 cores of the
    // paper's scenarios.
    for i in 1..order.len() {
        let mut j = i;
        while j > 0 && order[j - 1].0 > order[j].0 {
            order.swap(j - 1, j);
            j -= 1;
        }
    }

    let inner_scale = 2.0 * PI * r0 * r0;
    let mut vx = 0.0;
    let mut vy = 0.0;
    for &(squared, i) in order.iter() {
        let core = &cores[i];
        let dx = core.x - x;
        let dy = core.y - y;
        // numpy's norm of (dx, dy), from the square already computed for the ordering.
        let dis = squared.sqrt();
        if dis == 0.0 {
            continue;
        }
        let ux = dx / dis;
        let uy = dy / dis;
        let (tx, ty) = if core.clockwise { (-uy, ux) } else { (uy, -ux) };
        let speed = if dis <= r0 { core.gamma / inner_scale * dis } else { core.gamma / (2.0 * PI * dis) };
        vx += tx * speed;
        vy += ty * speed;
    }
    [vx, vy]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn single_core_profile() {
        let gamma = 2.0 * PI * 0.5 * 8.0;
        let core = Core { x: 10.0, y: 10.0, clockwise: true, gamma };
        // At the centre: zero, not NaN.
        assert_eq!(flow_at(&[core], 0.5, 10.0, 10.0), [0.0, 0.0]);
        // At the edge: v_edge = 8 m/s. The query is left of the core, u = (1, 0),
        // clockwise tangent (-u.y, u.x) = (0, 1).
        let v = flow_at(&[core], 0.5, 9.5, 10.0);
        assert!((v[0]).abs() < 1e-15 && (v[1] - 8.0).abs() < 1e-12, "{v:?}");
        // Outside: 1/d decay.
        let v = flow_at(&[core], 0.5, 6.0, 10.0);
        assert!((v[1] - gamma / (2.0 * PI * 4.0)).abs() < 1e-15);
        // Counter-clockwise flips it.
        let ccw = Core { clockwise: false, ..core };
        let v = flow_at(&[ccw], 0.5, 6.0, 10.0);
        assert!((v[1] + gamma / (2.0 * PI * 4.0)).abs() < 1e-15);
    }

    #[test]
    fn many_cores_take_the_heap_path() {
        let cores: Vec<Core> =
            (0..20).map(|i| Core { x: f64::from(i) * 2.0, y: 3.0, clockwise: i % 2 == 0, gamma: 20.0 }).collect();
        let v = flow_at(&cores, 0.5, 4.0, 3.0);
        assert!(v[0].is_finite() && v[1].is_finite());
    }
}
