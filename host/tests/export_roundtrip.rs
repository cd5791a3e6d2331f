//! Export in memory, without a dataset: a small random (non-identity) NPE model →
//! `FloatModel` → `.ctm` → the firmware library.
//!
//! - The conversion is exact: the f32 reference of the firmware crate
//!   (`export::float_posterior`) reports, for its own draws, the log density the burn
//!   model gives them (CNNs, projection, every MADE, permutations, log-scale bound and
//!   de-standardisation all enter), to ~1e-4.
//! - The quantised posterior follows the f32 one (same seed, common random numbers).
//! - The `.ctm` carries the model's preprocessing, names and units.
//! - `infer` on windows errors on missing and (strictly) on extra signals.
#![allow(clippy::needless_range_loop)]

use burn::tensor::Device;
use cardiotwin::export::calibrate::model_kinds;
use cardiotwin::export::convert::float_model;
use cardiotwin::export::pipeline::case_scalars;
use cardiotwin::infer::{Recording, infer};
use cardiotwin::npe::config::{Combo, NpeConfig};
use cardiotwin::npe::contract::{Amplitude, ApwLevel, InputContract};
use cardiotwin::npe::data::BiomarkerScaler;
use cardiotwin::npe::train::{
    AffineConst, DatasetRef, MODEL_FORMAT, MODEL_FORMAT_VERSION, SignalInput,
};
use cardiotwin::npe::{ModelMeta, NpeModel, Observations, Posterior};
use cardiotwin::util::rng::Rng;
use cardiotwin_firmware::export::{self, Calibration, FloatModel, QuantizeOptions};
use cardiotwin_shared::{MODEL_RATE_HZ, WINDOW_LEN};

const TINY: &str = r#"
name = "tiny"
[embedding]
channels = [8, 8, 8, 4, 4]
context = 16
[flow]
transforms = 3
hidden = [32, 32]
zero_init_output = false
log_scale_bound = 2.0
permutation = "random"
"#;

const NAMES: [(&str, &str); 5] = [
    ("co", "L/min"),
    ("hr", "bpm"),
    ("map", "mmHg"),
    ("svr", "dyn·s·cm⁻⁵"),
    ("lv_ef", "%"),
];

/// A random model of `combo` with a hand-made scaler (two log-scaled biomarkers).
fn posterior(combo: &str, seed: u64) -> Posterior {
    posterior_with(combo, seed, InputContract::default())
}

/// [`posterior`] under input `contract` (its context scalars with hand-made
/// standardisations).
fn posterior_with(combo: &str, seed: u64, contract: InputContract) -> Posterior {
    let mut cfg: NpeConfig = toml::from_str(TINY).expect("tiny config");
    cfg.data.contract = contract;
    let combo = Combo::parse(combo).expect("combo");
    let device = Device::default();
    let d = NAMES.len();
    let n_scalars = contract.total_scalars(combo.signals());
    let model =
        NpeModel::init(&cfg, combo.signals().len(), n_scalars, d, seed, &device).expect("init");
    let params = model.param_counts();
    let meta = ModelMeta {
        format: MODEL_FORMAT.into(),
        format_version: MODEL_FORMAT_VERSION,
        combo: combo.clone(),
        seed,
        config: cfg,
        signals: combo
            .signals()
            .iter()
            .enumerate()
            .map(|(i, k)| SignalInput {
                kind: k.name().into(),
                affine: AffineConst {
                    shift: 0.1 * i as f32,
                    scale: 1.0 + 0.25 * i as f32,
                },
                scalar: (contract.scalars(*k) == 1).then_some(AffineConst {
                    shift: 0.3 + i as f32,
                    scale: 0.5,
                }),
            })
            .collect(),
        scaler: BiomarkerScaler {
            names: NAMES.iter().map(|n| n.0.to_string()).collect(),
            units: NAMES.iter().map(|n| n.1.to_string()).collect(),
            log: vec![true, false, false, true, false],
            mean: vec![1.6, 90.0, 95.0, 7.1, 55.0],
            std: vec![0.3, 25.0, 12.0, 0.35, 9.0],
            constant: vec![false; d],
        },
        eval_offset: 243,
        max_offset: 243,
        window_len: WINDOW_LEN,
        model_rate_hz: MODEL_RATE_HZ,
        dataset: DatasetRef {
            path: "none".into(),
            simulator: "test".into(),
            preset: "none".into(),
            seed: 0,
            n: 0,
            code_version: "test".into(),
        },
        params,
    };
    Posterior::from_parts(model, meta, device)
}

/// A pulse-like standardised window: a fundamental at `hz`, a harmonic, noise.
fn window(hz: f64, phase: f64, rng: &mut Rng) -> Vec<f32> {
    let w = 2.0 * std::f64::consts::PI * hz / f64::from(MODEL_RATE_HZ);
    (0..WINDOW_LEN)
        .map(|t| {
            let t = t as f64;
            ((w * t + phase).sin() + 0.4 * (2.0 * w * t + 0.5 * phase).sin() + 0.1 * rng.normal())
                as f32
        })
        .collect()
}

/// `n` cases of windows for `signals` inputs.
fn observations(n: usize, signals: usize, seed: u64) -> Observations {
    observations_with(n, signals, 0, seed)
}

/// [`observations`] with `scalars` standard-normal context scalars per case.
fn observations_with(n: usize, signals: usize, scalars: usize, seed: u64) -> Observations {
    let mut rng = Rng::new(seed);
    let mut sc = Rng::new(seed ^ 0x5CA1);
    let mut windows = vec![Vec::with_capacity(n * WINDOW_LEN); signals];
    for _ in 0..n {
        let hz = rng.uniform_range(0.8, 2.2);
        for w in windows.iter_mut() {
            let phase = rng.uniform_range(0.0, std::f64::consts::TAU);
            w.extend(window(hz, phase, &mut rng));
        }
    }
    Observations {
        n,
        windows,
        scalars: (0..n * scalars).map(|_| sc.normal() as f32).collect(),
    }
}

fn case(obs: &Observations, i: usize) -> Vec<&[f32]> {
    obs.windows
        .iter()
        .map(|w| &w[i * WINDOW_LEN..(i + 1) * WINDOW_LEN])
        .collect()
}

fn calibration(obs: &Observations, dim: usize) -> Calibration {
    let mut rng = Rng::new(99);
    Calibration {
        windows: (0..obs.n)
            .map(|i| case(obs, i).iter().map(|w| w.to_vec()).collect())
            .collect(),
        scalars: (0..obs.n).map(|i| case_scalars(obs, i).to_vec()).collect(),
        theta_z: (0..obs.n)
            .map(|_| (0..dim).map(|_| rng.normal() as f32).collect())
            .collect(),
    }
}

/// Per biomarker, the median over `n` paired draws of |a − b| in the scaler's
/// standardised units (draws `[n][d]`, physical units).
fn median_z_error(sc: &BiomarkerScaler, a: &[f32], b: &[f32], n: usize) -> Vec<f64> {
    let d = sc.dim();
    (0..d)
        .map(|j| {
            let z = |v: f32| {
                let v = f64::from(v);
                let v = if sc.log[j] { v.ln() } else { v };
                (v - sc.mean[j]) / sc.std[j]
            };
            let mut e: Vec<f64> = (0..n)
                .map(|k| (z(a[k * d + j]) - z(b[k * d + j])).abs())
                .collect();
            e.sort_by(f64::total_cmp);
            e[n / 2]
        })
        .collect()
}

fn quantised(post: &Posterior, fm: &FloatModel) -> Vec<u8> {
    let obs = observations_with(96, post.meta().signals.len(), post.n_scalars(), 5);
    let cal = calibration(&obs, post.dim());
    export::quantize(fm, &cal, &QuantizeOptions::default()).expect("quantize")
}

#[test]
fn conversion_is_exact_the_f32_reference_has_the_burn_density() {
    let post = posterior("ppg+apw+bcg", 11);
    let fm = float_model(&post).expect("convert");
    assert_eq!(fm.cnns.len(), 3);
    assert_eq!(fm.flow.transforms.len(), 3);
    assert_eq!(fm.flow.perms.len(), 2);
    let obs = observations(6, 3, 1);
    let n = 48;
    let d = post.dim();
    let mut worst = 0.0f64;
    let mut spread = 0.0f64;
    for i in 0..obs.n {
        let (theta, log_q) = export::float_posterior(&fm, &case(&obs, i), n, 1000 + i as u64)
            .expect("float posterior");
        assert_eq!((theta.len(), log_q.len()), (n * d, n));
        let one = obs.select(&vec![i; n]);
        let th: Vec<f64> = theta.iter().map(|&v| f64::from(v)).collect();
        let burn = post.log_prob(&one, &th).expect("burn log prob");
        for k in 0..n {
            let (a, b) = (f64::from(log_q[k]), burn[k]);
            assert!(
                a.is_finite() && b.is_finite(),
                "case {i} draw {k}: {a} vs {b}"
            );
            worst = worst.max((a - b).abs() / (1.0 + b.abs()));
        }
        let (lo, hi) = burn
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        spread = spread.max(hi - lo);
    }
    eprintln!(
        "f32 reference vs burn: worst relative log q difference {worst:e}, spread {spread:.2}"
    );
    assert!(
        worst < 1e-4,
        "f32 reference vs burn log q: worst relative difference {worst:e}"
    );
    // The test is not vacuous: the densities vary across draws by far more than that.
    assert!(spread > 1.0, "log q spread {spread}");

    // A different model gives different densities (the comparison can fail).
    let other = float_model(&posterior("ppg+apw+bcg", 12)).expect("convert other");
    let (t, lq) = export::float_posterior(&other, &case(&obs, 0), n, 1000).expect("other");
    let th: Vec<f64> = t.iter().map(|&v| f64::from(v)).collect();
    let burn = post.log_prob(&obs.select(&vec![0; n]), &th).expect("burn");
    let max_diff = lq
        .iter()
        .zip(&burn)
        .map(|(a, b)| (f64::from(*a) - b).abs())
        .fold(0.0f64, f64::max);
    assert!(
        max_diff > 0.1,
        "another model's densities agree: {max_diff}"
    );
}

#[test]
fn quantised_posterior_follows_the_f32_reference_and_carries_the_preprocessing() {
    let post = posterior("ppg+apw+bcg", 21);
    let fm = float_model(&post).expect("convert");
    let ctm = quantised(&post, &fm);
    let model = cardiotwin_firmware::load(&ctm).expect("load");
    assert_eq!(model.dim(), post.dim());
    assert_eq!(model.window_len(), WINDOW_LEN);
    let configs = post.signal_configs().expect("configs");
    assert_eq!(
        cardiotwin::infer::model_signals(&model),
        model_kinds(&post).expect("kinds")
    );
    for (i, (_, cfg)) in configs.iter().enumerate() {
        assert_eq!(model.signal_config(i), *cfg, "preprocessing of input {i}");
    }
    for (j, (name, unit)) in NAMES.iter().enumerate() {
        assert_eq!(model.biomarker(j), (*name, *unit));
    }

    let obs = observations(8, 3, 2);
    let n = 200;
    let d = post.dim();
    let sc = &post.meta().scaler;
    let mut scratch = Box::new(cardiotwin_firmware::Scratch::new());
    let mut rel = vec![0.0f64; d];
    for i in 0..obs.n {
        let seed = 77 + i as u64;
        let (ft, _) = export::float_posterior(&fm, &case(&obs, i), n, seed).expect("float");
        let mut qt = vec![0.0f32; n * d];
        let mut ql = vec![0.0f32; n];
        model
            .posterior(&case(&obs, i), n, seed, &mut scratch, &mut qt, &mut ql)
            .expect("quantised posterior");
        assert!(qt.iter().chain(&ql).all(|v| v.is_finite()));
        // Per-draw error in standardised units (common random numbers).
        for (r, e) in rel.iter_mut().zip(median_z_error(sc, &qt, &ft, n)) {
            *r = r.max(e);
        }
    }
    eprintln!("median |quantised − f32| per biomarker (standardised): {rel:?}");
    for j in 0..d {
        assert!(
            rel[j] < 0.1,
            "{}: median |quantised − f32| draw difference {:.4} standardised units",
            NAMES[j].0,
            rel[j]
        );
    }
    // Different seeds give different draws (the comparison above can fail).
    let (a, _) = export::float_posterior(&fm, &case(&obs, 0), n, 1).expect("a");
    let (b, _) = export::float_posterior(&fm, &case(&obs, 0), n, 2).expect("b");
    assert_ne!(a, b);
}

#[test]
fn unsupported_models_are_named_errors() {
    let cfg: NpeConfig = toml::from_str(&format!("{TINY}activation = \"tanh\"\n")).expect("cfg");
    assert_eq!(
        cfg.flow.activation,
        cardiotwin::npe::config::Activation::Tanh
    );
    let post = posterior("ppg", 3);
    let mut w = post.model().export();
    w.flow.transforms[0].activation = cardiotwin::npe::config::Activation::Tanh;
    let err = cardiotwin::export::convert::float_model_from(
        &w,
        post.meta(),
        &post.signal_configs().expect("configs"),
    )
    .expect_err("tanh must be refused");
    assert!(format!("{err:#}").contains("ReLU"), "{err:#}");
}

#[test]
fn infer_names_missing_and_extra_signals() {
    let post = posterior("ppg", 31);
    let fm = float_model(&post).expect("convert");
    let ctm = quantised(&post, &fm);
    let model = cardiotwin_firmware::load(&ctm).expect("load");
    let mut rng = Rng::new(4);
    // 12 s at 250 Hz: one window fits.
    let raw = |hz: f64, rng: &mut Rng| -> Vec<f32> {
        (0..3000)
            .map(|t| {
                let t = t as f64 / 250.0;
                (50.0 + 10.0 * (2.0 * std::f64::consts::PI * hz * t).sin() + 0.2 * rng.normal())
                    as f32
            })
            .collect()
    };
    let rec = |kind, rng: &mut Rng| Recording {
        kind,
        samples: raw(1.2, rng),
        rate_hz: 250,
        source: format!("test {kind:?}"),
    };
    use cardiotwin_shared::SignalKind::{Apw, Bcg, Ppg};
    let err = infer(&model, "m.ctm", &[rec(Apw, &mut rng)], 32, 0, None, false)
        .expect_err("ppg is missing");
    let msg = format!("{err:#}");
    assert!(msg.contains("needs signal(s) ppg"), "{msg}");
    let err = infer(
        &model,
        "m.ctm",
        &[rec(Ppg, &mut rng), rec(Bcg, &mut rng)],
        32,
        0,
        None,
        true,
    )
    .expect_err("strict: bcg is extra");
    assert!(
        format!("{err:#}").contains("does not use signal(s) bcg"),
        "{err:#}"
    );
    let ok = infer(
        &model,
        "m.ctm",
        &[rec(Ppg, &mut rng), rec(Bcg, &mut rng)],
        64,
        5,
        None,
        false,
    )
    .expect("extra signals are ignored with a warning");
    assert_eq!(ok.ignored, vec!["bcg".to_string()]);
    assert_eq!(ok.biomarkers.len(), NAMES.len());
    for b in &ok.biomarkers {
        assert!(b.q05 <= b.median && b.median <= b.q95, "{b:?}");
    }
    let err = infer(
        &model,
        "m.ctm",
        &[rec(Ppg, &mut rng)],
        8,
        0,
        Some(10_000),
        false,
    )
    .expect_err("offset past the end");
    assert!(format!("{err:#}").contains("--offset 10000"), "{err:#}");
}

/// The contract's conditioning and context scalars survive the export: the f32
/// reference has the burn density with the scalars in the context, the `.ctm` is
/// format 4 and carries each input's conditioning, the quantised posterior follows
/// the f32 one, and the scalars matter (changing one changes the draws).
#[test]
fn a_contract_model_exports_as_format_4_with_its_scalars() {
    let contract = InputContract {
        apw_level: ApwLevel::Context,
        amplitude: Amplitude::Context,
        bcg_amplitude: None,
    };
    let post = posterior_with("ppg+apw+bcg", 41, contract);
    assert_eq!(post.n_scalars(), 3);
    let fm = float_model(&post).expect("convert");
    assert_eq!(fm.scalars(), 3);
    let obs = observations_with(4, 3, 3, 7);
    let n = 32;
    let mut worst = 0.0f64;
    for i in 0..obs.n {
        let (theta, log_q) =
            export::float_posterior_scalars(&fm, &case(&obs, i), case_scalars(&obs, i), n, 500)
                .expect("float posterior");
        let th: Vec<f64> = theta.iter().map(|&v| f64::from(v)).collect();
        let burn = post.log_prob(&obs.select(&vec![i; n]), &th).expect("burn");
        for k in 0..n {
            worst = worst.max((f64::from(log_q[k]) - burn[k]).abs() / (1.0 + burn[k].abs()));
        }
    }
    assert!(
        worst < 1e-4,
        "f32 reference vs burn with scalars: {worst:e}"
    );
    assert!(
        export::float_posterior(&fm, &case(&obs, 0), n, 500).is_err(),
        "a scalar model without its scalars must be refused"
    );

    let ctm = quantised(&post, &fm);
    assert_eq!(u16::from_le_bytes([ctm[4], ctm[5]]), 4, "format version");
    let model = cardiotwin_firmware::load(&ctm).expect("load");
    assert_eq!((model.format_version(), model.scalars()), (4, 3));
    let kinds = model_kinds(&post).expect("kinds");
    for (i, k) in kinds.iter().enumerate() {
        let want = contract.conditioning(*k, post.meta().signals[i].scalar.map(Into::into));
        assert_eq!(model.conditioning(i), want, "conditioning of input {i}");
    }
    let d = post.dim();
    let mut scratch = Box::new(cardiotwin_firmware::Scratch::new());
    let (mut qt, mut ql) = (vec![0.0f32; n * d], vec![0.0f32; n]);
    let mut worst_z = 0.0f64;
    let sc = &post.meta().scaler;
    for i in 0..obs.n {
        let (ft, _) =
            export::float_posterior_scalars(&fm, &case(&obs, i), case_scalars(&obs, i), n, 9)
                .expect("float");
        model
            .posterior_scalars(
                &case(&obs, i),
                case_scalars(&obs, i),
                n,
                9,
                &mut scratch,
                &mut qt,
                &mut ql,
            )
            .expect("quantised");
        for e in median_z_error(sc, &qt, &ft, n) {
            worst_z = worst_z.max(e);
        }
    }
    assert!(
        worst_z < 0.1,
        "median |quantised − f32| {worst_z:.4} standardised units"
    );
    // Without its scalars the quantised model refuses too; with another scalar it
    // draws differently.
    assert!(
        model
            .posterior(&case(&obs, 0), n, 9, &mut scratch, &mut qt, &mut ql)
            .is_err()
    );
    let mut moved = case_scalars(&obs, 0).to_vec();
    model
        .posterior_scalars(&case(&obs, 0), &moved, n, 9, &mut scratch, &mut qt, &mut ql)
        .expect("a");
    let a = qt.clone();
    moved[0] += 2.0;
    model
        .posterior_scalars(&case(&obs, 0), &moved, n, 9, &mut scratch, &mut qt, &mut ql)
        .expect("b");
    assert_ne!(a, qt, "the APW level scalar does not reach the flow");

    // The default contract still exports as format 3.
    let plain = posterior("ppg+apw+bcg", 41);
    let ctm3 = quantised(&plain, &float_model(&plain).expect("convert"));
    assert_eq!(u16::from_le_bytes([ctm3[4], ctm3[5]]), 3);
}
