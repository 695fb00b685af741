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
    if cores.len() <= STACK_CORES {
        let mut order = [(0.0, 0usize); STACK_CORES];
        sum_by_distance(cores, core_radius, x, y, &mut order[..cores.len()])
    } else {
        let mut order = vec![(0.0, 0usize); cores.len()];
        sum_by_distance(cores, core_radius, x, y, &mut order)
    }
}

fn sum_by_distance(cores: &[Core], r0: f64, x: f64, y: f64, order: &mut [(f64, usize)]) -> [f64; 2] {
    for (slot, (i, core)) in order.iter_mut().zip(cores.iter().enumerate()) {
        let dx = core.x - x;
        let dy = core.y - y;
        *slot = (dy.mul_add(dy, dx * dx), i);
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
        // `numpy_norm(dx, dy)`, from the square already computed for the ordering.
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
