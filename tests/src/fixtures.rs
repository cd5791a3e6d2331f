//! The synthetic test model and the demo inputs the QEMU inference tests share with
//! the host: the same model bytes and windows give the same posterior bits.

use anyhow::{Result, anyhow};
use cardiotwin_firmware::demo;
use cardiotwin_firmware::export::{self, QuantizeOptions, synthetic};
use cardiotwin_shared::WINDOW_LEN;
use cardiotwin_shared::pipeline::Preprocessor;

/// Where the synthetic model lives, relative to the workspace.
pub const SYNTHETIC_PATH: &str = "tests/fixtures/synthetic.ctm";
/// Seed of its weights.
pub const SYNTHETIC_SEED: u64 = 8;

/// The synthetic `device`-shaped model's `.ctm` bytes (deterministic).
pub fn synthetic_device_model() -> Result<Vec<u8>> {
    let spec = synthetic::SyntheticSpec::device();
    let mut fm = synthetic::model(&spec, SYNTHETIC_SEED);
    // The demo's affine scaling brings the demo record to roughly unit range, the
    // range the synthetic calibration windows have.
    for (cfg, &kind) in fm.preprocess.iter_mut().zip(&fm.signals) {
        *cfg = demo::config(kind).map_err(|e| anyhow!("{e}"))?.0;
    }
    let cal = synthetic::calibration(&fm, 32, SYNTHETIC_SEED + 1);
    export::quantize(&fm, &cal, &QuantizeOptions::default()).map_err(|e| anyhow!("{e}"))
}

/// The model the board binaries embed (same rule as `firmware/build.rs`):
/// `$CARDIOTWIN_MODEL`, else `models/device.ctm`, else the synthetic model.
pub fn embedded_model_path() -> Option<std::path::PathBuf> {
    let root = crate::qemu::workspace_root();
    let candidates: Vec<String> = match std::env::var("CARDIOTWIN_MODEL") {
        Ok(p) => vec![p],
        Err(_) => vec!["models/device.ctm".into(), SYNTHETIC_PATH.into()],
    };
    candidates
        .into_iter()
        .map(|p| root.join(p))
        .find(|p| p.is_file())
}

/// The demo windows for `model`'s inputs (batch preprocessing, bit-identical to the
/// board's streaming form).
pub fn demo_windows(model: &cardiotwin_firmware::Model<'_>) -> Result<Vec<Vec<f32>>> {
    Ok(demo_observation(model)?.0)
}

/// The demo windows for `model`'s inputs and the context scalars their conditioning
/// hands over (empty for a format-3 model), as the board preprocesses them.
pub fn demo_observation(
    model: &cardiotwin_firmware::Model<'_>,
) -> Result<(Vec<Vec<f32>>, Vec<f32>)> {
    let mut windows = Vec::new();
    let mut scalars = Vec::new();
    for (i, &kind) in model.signals().iter().enumerate() {
        let raw: Vec<f32> = (0..demo::SAMPLES).map(|k| demo::sample(kind, k)).collect();
        let mut w = vec![0.0f32; WINDOW_LEN];
        let report = Preprocessor::new(demo::RATE_HZ, &model.signal_config(i))
            .map(|p| p.with_conditioning(&model.conditioning(i)))
            .and_then(|p| p.window(&raw, 0, &mut w))
            .map_err(|e| anyhow!("{}: {e}", kind.name()))?;
        scalars.extend(report.scalar);
        windows.push(w);
    }
    Ok((windows, scalars))
}
