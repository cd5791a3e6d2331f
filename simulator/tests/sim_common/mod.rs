//! Helpers shared by the simulator tests: data paths and reference files.
#![allow(dead_code)]

use std::path::PathBuf;

/// `simulator/data/boileau2015/<rel>`; panics with a clear message if it is missing.
pub fn data(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/boileau2015")
        .join(rel);
    assert!(
        p.exists(),
        "benchmark data file missing: {} (see simulator/data/boileau2015/README.md)",
        p.display()
    );
    p
}

/// Whitespace-separated numeric columns.
pub fn read_columns(rel: &str) -> Vec<Vec<f64>> {
    let path = data(rel);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split_whitespace()
                .map(|x| {
                    x.parse::<f64>()
                        .unwrap_or_else(|e| panic!("{}: '{x}': {e}", path.display()))
                })
                .collect()
        })
        .collect()
}

/// RMS of a − b(shifted): a[k] vs b[(k + lag) mod n].
pub fn rms_lag(model: &[f64], reference: &[f64], lag: i64) -> f64 {
    let n = reference.len();
    assert_eq!(
        model.len(),
        n,
        "model and reference must have the same sample count"
    );
    let s: f64 = (0..n)
        .map(|k| {
            let j = (k as i64 + lag).rem_euclid(n as i64) as usize;
            (model[j] - reference[k]).powi(2)
        })
        .sum();
    (s / n as f64).sqrt()
}

/// max − min.
pub fn range(x: &[f64]) -> f64 {
    x.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - x.iter().cloned().fold(f64::INFINITY, f64::min)
}
