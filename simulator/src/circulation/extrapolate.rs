//! Acceleration of the approach to the periodic state: the closed loop's slowest mode
//! (blood moving between the systemic veins and the pulmonary circulation until left and
//! right cardiac outputs balance) decays by a nearly constant factor λ ≈ 0.9 per cycle,
//! long after every other transient has died out. Sampled once per cycle at the same
//! phase, the compartment volumes then move as x_{n+1} − x_n ≈ λ (x_n − x_{n−1}) along one
//! fixed direction, and the periodic state lies at x_{n+1} + (x_{n+1} − x_n)·λ/(1 − λ)
//! (Aitken's Δ² extrapolation in vector form).
//!
//! [`SlowModeExtrapolator`] watches the per-cycle volumes and proposes that jump only when
//! the last two cycle-to-cycle differences are nearly parallel (one mode dominates) and
//! their ratio is a plausible decay factor. The proposed correction sums to what the two
//! differences sum to; applied to volumes whose sum is conserved it moves no blood in or
//! out of the loop.

/// Proposes extrapolation jumps from per-cycle samples of a state vector.
#[derive(Clone, Debug)]
pub struct SlowModeExtrapolator {
    history: Vec<Vec<f64>>,
    /// Smallest cosine between consecutive differences that counts as one mode.
    pub min_cosine: f64,
    /// Largest decay factor λ extrapolated (the jump is (λ/(1−λ))× the last difference).
    pub max_ratio: f64,
    /// Smallest decay factor worth a jump (below it, plain cycling converges fast).
    pub min_ratio: f64,
    /// Jumps proposed so far.
    pub jumps: usize,
}

impl Default for SlowModeExtrapolator {
    fn default() -> Self {
        Self {
            history: Vec::with_capacity(3),
            min_cosine: 0.98,
            max_ratio: 0.995,
            min_ratio: 0.3,
            jumps: 0,
        }
    }
}

impl SlowModeExtrapolator {
    /// Forgets the samples (after the state was changed from outside).
    pub fn reset(&mut self) {
        self.history.clear();
    }

    /// Adds the sample of the cycle just finished; returns the correction to add to it
    /// (estimated periodic state − sample) when one slow mode dominates, and then forgets
    /// the samples (the next jump needs three fresh cycles).
    pub fn push(&mut self, x: &[f64]) -> Option<Vec<f64>> {
        match self.observe(x, 0.0) {
            SlowMode::Jump(c) => Some(c),
            SlowMode::Unknown | SlowMode::Settled => None,
        }
    }

    /// As [`push`](Self::push), and says whether the slow mode is done with: a
    /// correction whose largest component is below `jump_min` is not proposed but
    /// reported as [`SlowMode::Settled`], as is a history whose differences are not one
    /// decaying mode (what is left then is fast transients or the non-periodic floor,
    /// which the cycle-to-cycle test judges).
    pub fn observe(&mut self, x: &[f64], jump_min: f64) -> SlowMode {
        if self.history.len() == 3 {
            self.history.remove(0);
        }
        self.history.push(x.to_vec());
        if self.history.len() < 3 {
            return SlowMode::Unknown;
        }
        let (x0, x1, x2) = (&self.history[0], &self.history[1], &self.history[2]);
        let d1: Vec<f64> = x1.iter().zip(x0).map(|(a, b)| a - b).collect();
        let d2: Vec<f64> = x2.iter().zip(x1).map(|(a, b)| a - b).collect();
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
        let (n1, n2, c12) = (dot(&d1, &d1), dot(&d2, &d2), dot(&d1, &d2));
        if !(n1 > 0.0 && n2 > 0.0 && c12.is_finite()) {
            return SlowMode::Settled;
        }
        let cosine = c12 / (n1 * n2).sqrt();
        let ratio = c12 / n1;
        if cosine < self.min_cosine || !(self.min_ratio..=self.max_ratio).contains(&ratio) {
            return SlowMode::Settled;
        }
        let factor = ratio / (1.0 - ratio);
        let c: Vec<f64> = d2.iter().map(|d| d * factor).collect();
        if c.iter().all(|v| v.abs() < jump_min) {
            return SlowMode::Settled;
        }
        self.jumps += 1;
        self.history.clear();
        SlowMode::Jump(c)
    }
}

/// What [`SlowModeExtrapolator::observe`] found.
#[derive(Clone, Debug, PartialEq)]
pub enum SlowMode {
    /// Fewer than three samples since the start or the last jump.
    Unknown,
    /// No slow mode left worth a jump.
    Settled,
    /// The correction to add to the last sample.
    Jump(Vec<f64>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_geometric_mode_is_extrapolated_to_its_limit() {
        let star = [3.0, -1.0, 7.0];
        let v = [1.0, 2.0, -3.0]; // sums to 0: a conserved-volume direction
        let lam: f64 = 0.9;
        let mut e = SlowModeExtrapolator::default();
        let mut out = None;
        for n in 0..3 {
            let x: Vec<f64> = star
                .iter()
                .zip(v)
                .map(|(s, d)| s + d * lam.powi(n))
                .collect();
            out = e.push(&x).map(|c| (x, c));
        }
        let (x, c) = out.expect("a jump after three samples");
        for k in 0..3 {
            assert!((x[k] + c[k] - star[k]).abs() < 1e-12, "{k}");
        }
        assert!(c.iter().sum::<f64>().abs() < 1e-12);
        assert_eq!(e.jumps, 1);
    }

    #[test]
    fn a_mode_below_the_jump_threshold_is_settled() {
        let lam: f64 = 0.9;
        let mut e = SlowModeExtrapolator::default();
        let mut last = SlowMode::Unknown;
        for n in 0..3 {
            let x = [1.0 + 0.01 * lam.powi(n), 2.0 - 0.01 * lam.powi(n)];
            last = e.observe(&x, 1.0);
            if n < 2 {
                assert_eq!(last, SlowMode::Unknown);
            }
        }
        // The remaining distance is 0.01·λ² = 0.0081 per component, below 1.
        assert_eq!(last, SlowMode::Settled);
        assert_eq!(e.jumps, 0);
        // With a threshold below it, the same history is a jump.
        let mut e = SlowModeExtrapolator::default();
        for n in 0..3 {
            last = e.observe(&[1.0 + 0.01 * lam.powi(n), 2.0 - 0.01 * lam.powi(n)], 0.001);
        }
        let SlowMode::Jump(c) = last else {
            panic!("expected a jump, got {last:?}");
        };
        assert!(
            (c[0] + 0.0081).abs() < 1e-12 && (c[1] - 0.0081).abs() < 1e-12,
            "{c:?}"
        );
    }

    #[test]
    fn two_competing_directions_are_left_alone() {
        let mut e = SlowModeExtrapolator::default();
        assert!(e.push(&[0.0, 0.0]).is_none());
        assert!(e.push(&[1.0, 0.0]).is_none());
        assert!(e.push(&[1.0, 1.0]).is_none(), "orthogonal differences");
        // Growth (ratio > 1) is not a decaying mode either.
        let mut e = SlowModeExtrapolator::default();
        for x in [0.0, 1.0, 3.0] {
            assert!(e.push(&[x]).is_none());
        }
    }
}
