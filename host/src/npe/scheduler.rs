//! `ReduceLROnPlateau` (mode `min`) with PyTorch's semantics: a metric counts as an
//! improvement if it is below `best·(1 − threshold)` (`rel`) or `best − threshold`
//! (`abs`); after more than `patience` epochs without one the rate is multiplied by
//! `factor` (not below `min_lr`; changes smaller than `eps` are ignored), then
//! `cooldown` epochs pass before bad epochs count again.

use super::config::{PlateauConfig, ThresholdMode};
use serde::{Deserialize, Serialize};

/// Scheduler state (serialisable for checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReduceLrOnPlateau {
    cfg: PlateauConfig,
    lr: f64,
    best: f64,
    num_bad_epochs: usize,
    cooldown_counter: usize,
    reductions: usize,
}

impl ReduceLrOnPlateau {
    /// Starts at `lr`.
    pub fn new(cfg: PlateauConfig, lr: f64) -> Self {
        Self {
            cfg,
            lr,
            best: f64::INFINITY,
            num_bad_epochs: 0,
            cooldown_counter: 0,
            reductions: 0,
        }
    }

    /// Current learning rate.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    /// Reductions so far.
    pub fn reductions(&self) -> usize {
        self.reductions
    }

    fn is_better(&self, metric: f64) -> bool {
        match self.cfg.threshold_mode {
            ThresholdMode::Rel => metric < self.best * (1.0 - self.cfg.threshold),
            ThresholdMode::Abs => metric < self.best - self.cfg.threshold,
        }
    }

    /// Feeds one epoch's metric; returns the learning rate for the next epoch.
    /// A non-finite metric counts as a bad epoch.
    pub fn step(&mut self, metric: f64) -> f64 {
        if metric.is_finite() && self.is_better(metric) {
            self.best = metric;
            self.num_bad_epochs = 0;
        } else {
            self.num_bad_epochs += 1;
        }
        if self.cooldown_counter > 0 {
            self.cooldown_counter -= 1;
            self.num_bad_epochs = 0;
        }
        if self.num_bad_epochs > self.cfg.patience {
            let new_lr = (self.lr * self.cfg.factor).max(self.cfg.min_lr);
            if self.lr - new_lr > self.cfg.eps {
                self.lr = new_lr;
                self.reductions += 1;
            }
            self.cooldown_counter = self.cfg.cooldown;
            self.num_bad_epochs = 0;
        }
        self.lr
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(patience: usize, cooldown: usize) -> PlateauConfig {
        PlateauConfig {
            factor: 0.1,
            patience,
            threshold: 1e-4,
            threshold_mode: ThresholdMode::Rel,
            cooldown,
            min_lr: 1e-5,
            eps: 1e-8,
        }
    }

    #[test]
    fn reduces_after_patience_bad_epochs_like_pytorch() {
        // PyTorch: ReduceLROnPlateau(opt, factor=0.1, patience=2) fed
        // [1, 1, 1, 1, 1, 1, 1] gives lrs after each step
        // [1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-5].
        let mut s = ReduceLrOnPlateau::new(cfg(2, 0), 1e-3);
        let lrs: Vec<f64> = (0..7).map(|_| s.step(1.0)).collect();
        let want = [1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-5];
        for (a, b) in lrs.iter().zip(want) {
            assert!((a - b).abs() < 1e-15, "{lrs:?}");
        }
        // Floor at min_lr: no further reduction.
        for _ in 0..10 {
            s.step(1.0);
        }
        assert!((s.lr() - 1e-5).abs() < 1e-15);
        assert_eq!(s.reductions(), 2);
    }

    #[test]
    fn improvements_reset_and_threshold_and_cooldown_apply() {
        let mut s = ReduceLrOnPlateau::new(cfg(1, 0), 1.0);
        // Strict improvements never reduce.
        for k in 0..10 {
            assert_eq!(s.step(10.0 - k as f64), 1.0);
        }
        // 1.0 → 0.99999 is below the 1e-4 relative threshold: a bad epoch.
        let mut s = ReduceLrOnPlateau::new(cfg(1, 0), 1.0);
        s.step(1.0);
        s.step(0.99999);
        assert_eq!(s.step(0.99998), 0.1);
        // Cooldown: after a reduction, `cooldown` epochs do not count as bad.
        let mut s = ReduceLrOnPlateau::new(cfg(0, 2), 1.0);
        s.step(1.0);
        assert!((s.step(2.0) - 0.1).abs() < 1e-15); // first bad epoch > patience 0
        assert!((s.step(2.0) - 0.1).abs() < 1e-15); // cooldown 2 → 1
        assert!((s.step(2.0) - 0.1).abs() < 1e-15); // cooldown 1 → 0
        assert!((s.step(2.0) - 0.01).abs() < 1e-15); // counts again
        // Abs mode.
        let mut c = cfg(0, 0);
        c.threshold_mode = ThresholdMode::Abs;
        c.threshold = 0.5;
        let mut s = ReduceLrOnPlateau::new(c, 1.0);
        s.step(1.0);
        assert_eq!(s.step(0.6), 0.1); // 0.6 is not below 1.0 − 0.5
        // Non-finite metric is a bad epoch.
        let mut s = ReduceLrOnPlateau::new(cfg(0, 0), 1.0);
        s.step(1.0);
        assert_eq!(s.step(f64::NAN), 0.1);
    }
}
