//! The estimator's peers on the same windows (issue #23, item 4): `cardiotwin peer
//! windows` writes one trained model's inputs for its run's train, validation and test
//! records as `.npy` (so another toolkit, e.g. sbi with `examples/sbi/npe_sbi.py`,
//! trains on exactly the windows, split and test cases ours did), and `cardiotwin peer
//! evaluate` scores that toolkit's posterior draws with this crate's metrics, beside the
//! model's own.
//!
//! ```text
//! OUT/
//!   meta.json                 combination, signals, biomarkers, split sizes, record indices
//!   {train,val,test}_x.npy    f32 [n, signals, 1024]: the model's standardised windows
//!   {train,val,test}_s.npy    f32 [n, scalars]: its context scalars (if it takes any)
//!   {train,val,test}_theta.npy f64 [n, 13]: the biomarkers, physical units
//! ```
//!
//! Training windows are drawn as the trainer draws them: `--train-draws` per record,
//! each at a random window offset and, for a model trained through the measurement
//! model, through a sensor drawn for that copy (seeded); validation and test windows
//! are the evaluation's (the fixed offset, as simulated).

use super::evaluate::EvalOptions;
use super::metrics::compute_metrics;
use crate::npe::data::{Split, load_records_with};
use crate::npe::measurement::{MeasurementKind, draw_all};
use crate::npe::posterior::{Posterior, Samples};
use crate::util::npy::{self, Dtype};
use crate::util::rng::Rng;
use crate::util::write_json;
use anyhow::{Context, Result, bail};
use cardiotwin_shared::WINDOW_LEN;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What `peer windows` wrote.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerMeta {
    /// Combination.
    pub combo: String,
    /// Model signals, in window order.
    pub signals: Vec<String>,
    /// Context scalars per observation.
    pub n_scalars: usize,
    /// Biomarker keys and units.
    pub biomarkers: Vec<String>,
    /// Their units.
    pub units: Vec<String>,
    /// Training copies per training record.
    pub train_draws: usize,
    /// Whether the training copies went through the measurement model.
    pub train_sensor: bool,
    /// Dataset record index of every row, per split.
    pub index: std::collections::BTreeMap<String, Vec<u64>>,
    /// Seed of the offsets and sensors.
    pub seed: u64,
}

/// A stream id for the training copies' offsets (apart from the trainer's own).
const PEER_OFFSET_STREAM: u64 = 0x9EE2;

fn write_npy(path: &Path, dtype: Dtype, shape: &[usize], bytes: &[u8]) -> Result<()> {
    let mut buf = Vec::with_capacity(bytes.len() + 128);
    npy::write(&mut buf, dtype, shape, bytes)?;
    crate::util::atomic_write_path(path, &buf)
}

/// Writes model `model_dir`'s inputs for its run's splits into `out`.
pub fn export_windows(
    run: &Path,
    model_dir: &Path,
    out: &Path,
    train_draws: usize,
    seed: u64,
) -> Result<PeerMeta> {
    if !(1..=64).contains(&train_draws) {
        bail!("--train-draws must be 1 to 64, got {train_draws}");
    }
    let info = crate::npe::run::read_run_info(run)?;
    let dataset = crate::npe::run::run_dataset(run, &info, None)?;
    let split = Split::read(&run.join("split.json"))?;
    let post = Posterior::load(model_dir)?;
    let kinds = post.combo().signals().to_vec();
    let measurement = post.meta().config.measurement.clone();
    let train_sensor = measurement.model != MeasurementKind::Off;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut index = std::collections::BTreeMap::new();
    for (name, wanted) in [
        ("train", &split.train),
        ("val", &split.val),
        ("test", &split.test),
    ] {
        let records = load_records_with(&dataset, wanted, &kinds, name == "train" && train_sensor)?;
        let n = records.len();
        if n == 0 {
            bail!("{}: no usable {name} records", run.display());
        }
        let rows: Vec<usize> = (0..n).collect();
        let eval_offset = post.meta().eval_offset.min(records.max_offset);
        let copies = if name == "train" { train_draws } else { 1 };
        let (mut x, mut s, mut theta, mut idx) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for k in 0..copies {
            let mut rng = Rng::derived(&[seed, k as u64, PEER_OFFSET_STREAM]);
            // One offset per record and copy, as the trainer draws one per epoch.
            let offsets: Vec<u64> = rows
                .iter()
                .map(|_| {
                    if name == "train" {
                        rng.below(records.max_offset + 1)
                    } else {
                        eval_offset
                    }
                })
                .collect();
            for (&r, &o) in rows.iter().zip(&offsets) {
                let sensors = |row: usize| {
                    (name == "train" && train_sensor).then(|| {
                        draw_all(
                            &measurement,
                            &kinds,
                            seed.wrapping_add(k as u64),
                            records.index[row],
                        )
                    })
                };
                let obs = post.observations_as(&records, &[r], o, sensors)?;
                for w in &obs.windows {
                    x.extend_from_slice(&w[..WINDOW_LEN]);
                }
                s.extend_from_slice(&obs.scalars);
                let d = records.n_biomarkers;
                theta.extend_from_slice(&records.biomarkers[r * d..(r + 1) * d]);
                idx.push(records.index[r]);
            }
        }
        let rows_out = idx.len();
        write_npy(
            &out.join(format!("{name}_x.npy")),
            Dtype::F32,
            &[rows_out, kinds.len(), WINDOW_LEN],
            &npy::f32_bytes(&x),
        )?;
        if post.n_scalars() > 0 {
            write_npy(
                &out.join(format!("{name}_s.npy")),
                Dtype::F32,
                &[rows_out, post.n_scalars()],
                &npy::f32_bytes(&s),
            )?;
        }
        write_npy(
            &out.join(format!("{name}_theta.npy")),
            Dtype::F64,
            &[rows_out, records.n_biomarkers],
            &npy::f64_bytes(&theta),
        )?;
        index.insert(name.to_string(), idx);
    }
    let meta = PeerMeta {
        combo: post.combo().name(),
        signals: kinds.iter().map(|k| k.name().to_string()).collect(),
        n_scalars: post.n_scalars(),
        biomarkers: post.biomarker_names().to_vec(),
        units: post.biomarker_units().to_vec(),
        train_draws,
        train_sensor,
        index,
        seed,
    };
    write_json(&out.join("meta.json"), &meta)?;
    Ok(meta)
}

/// Reads an f32 or f64 `.npy` file whose shape `check` accepts (it returns the
/// expected shape for the error message, or `None` when the shape is right).
fn read_checked(
    path: &Path,
    check: impl Fn(&[usize]) -> Option<Vec<usize>>,
) -> Result<(Vec<usize>, Vec<f64>)> {
    let mut f =
        std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let a = npy::read(&mut f).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    if let Some(expected) = check(&a.shape) {
        bail!(
            "{}: shape {:?}, expected {:?} (test cases, draws, biomarkers)",
            path.display(),
            a.shape,
            expected
        );
    }
    let v = a.to_f64();
    if let Some(i) = v.iter().position(|x| x.is_nan()) {
        bail!("{}: value {i} is NaN", path.display());
    }
    Ok((a.shape, v))
}

/// Reads an f32 or f64 `.npy` file of `shape`.
fn read_values(path: &Path, shape: &[usize]) -> Result<Vec<f64>> {
    let ok = |s: &[usize]| (s != shape).then(|| shape.to_vec());
    Ok(read_checked(path, ok)?.1)
}

/// Scores a peer's posterior draws on the test records of `windows` (a `peer
/// windows` directory): `samples.npy` `[n_test, draws, d]` in physical units and
/// `log_prob.npy` `[n_test, draws]` (its density, for the mode), with this crate's
/// metrics. Truth and prior variance are the test records' own, as `evaluate` takes
/// them.
pub fn evaluate_peer(
    windows: &Path,
    samples: &Path,
    log_prob: &Path,
    opts: &EvalOptions,
) -> Result<super::metrics::Metrics> {
    let meta: PeerMeta = serde_json::from_slice(
        &std::fs::read(windows.join("meta.json"))
            .with_context(|| format!("cannot read {}/meta.json", windows.display()))?,
    )
    .with_context(|| format!("{}/meta.json", windows.display()))?;
    let n = meta.index.get("test").map_or(0, Vec::len);
    let d = meta.biomarkers.len();
    let truth = read_values(&windows.join("test_theta.npy"), &[n, d])?;
    // One read: the draws per case come from the file's own shape.
    let (shape, theta) = read_checked(samples, |s| {
        (s.len() != 3 || s[0] != n || s[2] != d || s[1] < 2)
            .then(|| vec![n, s.get(1).copied().unwrap_or(0).max(2), d])
    })?;
    let draws = shape[1];
    let log_prob = read_values(log_prob, &[n, draws])?;
    let prior_var: Vec<f64> = (0..d)
        .map(|j| {
            let col: Vec<f64> = (0..n).map(|i| truth[i * d + j]).collect();
            let s = super::metrics::mean_sd(&col).1;
            s * s
        })
        .collect();
    let s = Samples {
        n_obs: n,
        n_samples: draws,
        dim: d,
        theta,
        log_prob,
    };
    Ok(compute_metrics(
        &s,
        &truth,
        &prior_var,
        &meta.biomarkers,
        &meta.units,
        &opts.metric_options(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_samples_file_of_the_wrong_shape_is_named() {
        let dir = std::env::temp_dir().join(format!("ct-peer-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.npy");
        write_npy(&p, Dtype::F32, &[2, 3], &npy::f32_bytes(&[0.0; 6])).unwrap();
        let e = read_values(&p, &[2, 4]).unwrap_err().to_string();
        assert!(e.contains("shape [2, 3], expected [2, 4]"), "{e}");
        write_npy(&p, Dtype::F32, &[2], &npy::f32_bytes(&[0.0, f32::NAN])).unwrap();
        assert!(
            read_values(&p, &[2])
                .unwrap_err()
                .to_string()
                .contains("value 1 is NaN")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
