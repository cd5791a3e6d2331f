//! Junctions: any number of vessels ending at a node and any number starting there
//! (bifurcation 1→2, 1→1 join, n-way). At t + dt each member's incoming characteristic
//! fixes u_j(A_j); Newton on the areas enforces mass conservation Σ±Q = 0 and continuity
//! of static (or total) pressure. The Jacobian is an arrowhead matrix (mass row full,
//! pressure rows k: −b₀δA₀ + b_kδA_k), solved exactly in O(n) without allocation.

use super::error::{SimError, SimResult};
use super::vessel::Vessel;

/// Most vessels that may meet at one junction.
pub const MAX_MEMBERS: usize = 8;
const NEWTON_MAX: usize = 30;
// Relative Newton step at which a junction counts as solved: far below anything
// physical, but above the ~1e-13 round-off floor that large areas can stagnate at.
const NEWTON_TOL: f64 = 1e-11;

/// Which pressure is continuous across a junction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum JunctionPressure {
    /// Static pressure P (the paper; openBF).
    #[default]
    Static,
    /// Total pressure P + ρu²/2.
    Total,
}

/// One vessel end at a junction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Member {
    /// Vessel index in the network.
    pub vessel: usize,
    /// `true` when the vessel ends at the junction (its outlet), `false` when it starts there.
    pub ends_here: bool,
}

/// A junction node of the network.
#[derive(Clone, Debug, PartialEq)]
pub struct Junction {
    /// Node id from the network file.
    pub node: i64,
    /// The vessel ends that meet here (at most [`MAX_MEMBERS`]).
    pub members: Vec<Member>,
    /// Newton iterations of the last solve.
    pub last_iterations: usize,
}

impl Junction {
    /// Net flow into the junction (Σ of flows of vessels ending here minus Σ of those
    /// starting here) in the current state, cm³/s, and the flow scale against which it
    /// is round-off: max over members of max(|Q|, A·c) (an area rounding error δA
    /// moves the characteristic flow by c·δA, so A·c is the natural scale).
    pub fn mass_imbalance(&self, vessels: &[Vessel]) -> (f64, f64) {
        let mut net = 0.0;
        let mut scale: f64 = 0.0;
        for m in &self.members {
            let v = &vessels[m.vessel];
            let i = if m.ends_here { v.nodes() - 1 } else { 0 };
            let (a, q) = (v.a[i], v.q[i]);
            net += if m.ends_here { q } else { -q };
            scale = scale.max(q.abs()).max(a * v.wave_speed(i, a));
        }
        (net, scale)
    }

    /// Solves the junction at t + dt from the old state; stores the new end states in
    /// the member vessels (applied after their interior update).
    pub(crate) fn apply(
        &mut self,
        vessels: &mut [Vessel],
        law: JunctionPressure,
        time: f64,
        dt: f64,
    ) -> SimResult<()> {
        let n = self.members.len();
        let mut w = [0.0; MAX_MEMBERS];
        let mut a = [0.0; MAX_MEMBERS];
        let mut u = [0.0; MAX_MEMBERS];
        let mut amax = [0.0; MAX_MEMBERS];
        for (j, m) in self.members.iter().enumerate() {
            let v = &vessels[m.vessel];
            let node = if m.ends_here { v.nodes() - 1 } else { 0 };
            w[j] = v.end_invariant(m.ends_here, dt);
            // Initial guess: the previous step's area.
            a[j] = v.a[node];
            amax[j] = v.a0(node);
        }
        let mut converged = false;
        let mut last = f64::INFINITY;
        let mut iterations = 0;
        for it in 0..NEWTON_MAX {
            iterations = it + 1;
            let mut mass = 0.0;
            let mut ca = [0.0; MAX_MEMBERS]; // ∂(mass)/∂A_j
            let mut pt = [0.0; MAX_MEMBERS]; // pressure (static or total)
            let mut cb = [0.0; MAX_MEMBERS]; // ∂pt_j/∂A_j
            for j in 0..n {
                let m = self.members[j];
                let v = &vessels[m.vessel];
                let e = v.end_eval(m.ends_here, w[j], a[j]);
                let (uj, du) = (e.u, e.du);
                u[j] = uj;
                let sgn = if m.ends_here { 1.0 } else { -1.0 };
                mass += sgn * a[j] * uj;
                ca[j] = sgn * (uj + a[j] * du);
                pt[j] = e.p;
                cb[j] = e.dp_da;
                if law == JunctionPressure::Total {
                    pt[j] += 0.5 * v.rho() * uj * uj;
                    cb[j] += v.rho() * uj * du;
                }
            }
            // Arrowhead elimination: δA_k = (−r_k + b0 δA0)/b_k.
            let (mut num, mut den) = (-mass, ca[0]);
            for k in 1..n {
                let rk = pt[k] - pt[0];
                num += ca[k] * rk / cb[k];
                den += ca[k] * cb[0] / cb[k];
            }
            let mut d = [0.0; MAX_MEMBERS];
            d[0] = num / den;
            for k in 1..n {
                d[k] = (-(pt[k] - pt[0]) + cb[0] * d[0]) / cb[k];
            }
            // Damp so that no area crosses zero.
            let mut scale: f64 = 1.0;
            for j in 0..n {
                if a[j] + d[j] <= 0.0 {
                    scale = scale.min(0.5 * a[j] / d[j].abs());
                }
            }
            last = 0.0;
            for j in 0..n {
                a[j] += scale * d[j];
                last = last.max((scale * d[j]).abs() / amax[j]);
            }
            if !last.is_finite() {
                break;
            }
            if last < NEWTON_TOL {
                converged = true;
                break;
            }
        }
        self.last_iterations = iterations;
        if !converged {
            return Err(SimError::Junction {
                node: self.node,
                vessels: self
                    .members
                    .iter()
                    .map(|m| vessels[m.vessel].label.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                time,
                iterations,
                residual: last,
            });
        }
        for j in 0..n {
            let m = self.members[j];
            let v = &mut vessels[m.vessel];
            let (uj, _) = v.end_velocity(m.ends_here, w[j], a[j]);
            if m.ends_here {
                v.new_right = (a[j], a[j] * uj);
            } else {
                v.new_left = (a[j], a[j] * uj);
            }
        }
        Ok(())
    }
}
