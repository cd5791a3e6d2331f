//! The device's verdict (`firmware::verdict`: signal quality of every window, heart-rate
//! agreement, embedding guard) on the demo record with the shipped model, and on each
//! of issue #22's broken inputs in every slot: white noise, a flat line with spikes,
//! inverted, time-reversed, a tenfold rate error. (The BCG given as the PPG is caught
//! in about half the cases and is measured as a rate by `cardiotwin quality`, not
//! asserted on one record.)

use cardiotwin_firmware::verdict::Verdict;
use cardiotwin_firmware::{Model, Scratch, load};
use cardiotwin_tests::fixtures::{demo_observation, embedded_model_path};

/// The verdict on `windows` (model order) with the observation's context scalars.
fn verdict(model: &Model<'_>, windows: &[Vec<f32>], scalars: &[f32]) -> Verdict {
    let mut v = Verdict::new();
    for (i, (&kind, w)) in model.signals().iter().zip(windows).enumerate() {
        v.check_window(i, kind, w).expect("an input slot");
    }
    let refs: Vec<&[f32]> = windows.iter().map(|w| w.as_slice()).collect();
    let mut s = Box::new(Scratch::new());
    model
        .embed_scalars(&refs, scalars, &mut s)
        .expect("embedding");
    let d = model.context_distance(&s).expect("guard");
    v.set_guard(d, model.guard().map(|g| g.threshold));
    v
}

/// Deterministic white noise of unit scale (xorshift).
fn noise(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.max(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s as f32 / u32::MAX as f32 - 0.5
        })
        .collect()
}

#[test]
fn the_demo_record_is_ok_and_every_broken_input_suspect() {
    let path = embedded_model_path().expect("a model");
    let bytes = std::fs::read(&path).expect("model bytes");
    let model = load(&bytes).expect("model loads");
    let (windows, scalars) = demo_observation(&model).expect("demo windows");
    let genuine = verdict(&model, &windows, &scalars);
    assert!(!genuine.suspect(), "demo record: {genuine:?}");
    for (i, &kind) in model.signals().iter().enumerate() {
        let w = &windows[i];
        let n = w.len();
        let rms = (w.iter().map(|v| v * v).sum::<f32>() / n as f32).sqrt();
        let mut spikes = vec![0.0f32; n];
        for k in [101, 377, 613, 901] {
            spikes[k] = 10.0 * rms;
        }
        let inverted: Vec<f32> = w.iter().map(|v| -v).collect();
        let reversed: Vec<f32> = w.iter().rev().copied().collect();
        // Declared at a tenth of its rate, the window holds ten times the beats.
        let tenfold: Vec<f32> = (0..n).map(|t| w[(10 * t) % n]).collect();
        let white: Vec<f32> = noise(n, 7 + i as u32).iter().map(|v| v * rms).collect();
        for (case, bad) in [
            ("white noise", white),
            ("flat line with spikes", spikes),
            ("inverted", inverted),
            ("time-reversed", reversed),
            ("rate declared 10x too low", tenfold),
        ] {
            let mut obs = windows.clone();
            obs[i] = bad;
            let v = verdict(&model, &obs, &scalars);
            assert!(
                v.suspect(),
                "{case} in the {} slot passes: {:?}",
                kind.name(),
                v.quality(i)
            );
        }
    }
}
