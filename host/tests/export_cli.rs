//! `cardiotwin export-model` and `cardiotwin infer` end to end through the binary on a
//! toy dataset and a tiny trained model: the `.ctm` and its card, determinism, the
//! calibration's training-only cases, named errors; `infer` on CSV and `.npy` files
//! of a test record, equal to the firmware library on the training preprocessing's
//! windows, and its errors for missing signals, bad files and missing rates.

use cardiotwin::dataset::manifest::Manifest;
use cardiotwin::dataset::store::read_array;
use cardiotwin::npe::Posterior;
use cardiotwin::npe::data::{Split, channel_index};
use cardiotwin::util::npy;
use cardiotwin_shared::SignalKind;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

const TINY: &str = r#"
name = "tiny"
[embedding]
channels = [8, 8, 8, 4, 4]
context = 16
[flow]
transforms = 2
hidden = [24, 24]
[train]
batch_size = 64
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "cardiotwin-export-cli-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn cardiotwin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args(args)
        .output()
        .expect("run cardiotwin")
}

fn ok(args: &[&str]) -> String {
    let out = cardiotwin(args);
    assert!(
        out.status.success(),
        "cardiotwin {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(args: &[&str]) -> String {
    let out = cardiotwin(args);
    assert!(!out.status.success(), "cardiotwin {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Toy dataset and a tiny ppg+apw+bcg model trained for 2 epochs.
fn fixture() -> &'static (PathBuf, PathBuf) {
    static F: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    F.get_or_init(|| {
        let ds = tmp("toy");
        let run = tmp("run");
        let cfg = tmp("tiny.toml");
        std::fs::write(&cfg, TINY).expect("write config");
        ok(&[
            "dataset",
            "generate",
            "--preset",
            "toy",
            "--n",
            "300",
            "--seed",
            "5",
            "--out",
            &s(&ds),
        ]);
        ok(&[
            "train",
            "--dataset",
            &s(&ds),
            "--combos",
            "ppg+apw+bcg",
            "--config",
            &s(&cfg),
            "--max-epochs",
            "2",
            "--quiet",
            "--out",
            &s(&run),
        ]);
        (ds, run)
    })
}

fn export(run: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "export-model".to_string(),
        "--run".into(),
        s(run),
        "--combo".into(),
        "apw+bcg+ppg".into(),
        "--calibration-n".into(),
        "64".into(),
        "--samples".into(),
        "40".into(),
        "--max-test".into(),
        "12".into(),
        "--out".into(),
        s(out),
        "--json".into(),
        "--quiet".into(),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    let refs: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
    serde_json::from_str(&ok(&refs)).expect("card JSON on stdout")
}

/// Raw channel `kind` of dataset record `idx`.
fn raw_signal(ds: &Path, idx: u64, kind: SignalKind) -> Vec<f32> {
    let m = Manifest::read(ds).expect("read").expect("manifest");
    let shard = m
        .shards
        .iter()
        .find(|sh| idx >= sh.first && idx < sh.first + sh.count)
        .expect("shard");
    let sig = read_array(ds, shard, "signals").expect("signals");
    let (nc, ns) = (m.channels.len(), m.signal_samples);
    let r = (idx - shard.first) as usize;
    let c = channel_index(kind);
    sig.data[(r * nc + c) * ns * 4..(r * nc + c + 1) * ns * 4]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn export_writes_a_deterministic_ctm_and_card_and_infer_runs_on_files() {
    let (ds, run) = fixture();
    let dir = tmp("export");
    let ctm = dir.join("models").join("tiny.ctm");
    let card = export(run, &ctm, &[]);
    let bytes = std::fs::read(&ctm).expect("ctm written");
    let card_file: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("models").join("tiny.card.json")).expect("card written"),
    )
    .expect("card JSON");
    assert_eq!(card, card_file, "--json prints the card it writes");
    assert_eq!(card["combo"], "ppg+apw+bcg");
    assert_eq!(card["config"], "tiny");
    assert_eq!(card["dataset"]["n"], 300);
    assert_eq!(
        card["sizes"]["file_bytes"].as_u64(),
        Some(bytes.len() as u64)
    );
    assert!(
        card["sizes"]["weight_bytes"]
            .as_u64()
            .expect("weight bytes")
            > 1000
    );
    let sha: String = Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(card["model_sha256"], sha.as_str());

    // Posterior bounds: the prior's support for HR and LV Ees, the widened training
    // range for the others, carried in a format-4 file; the fidelity's quantised
    // draws all lie inside them and their acceptance is reported.
    assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), 4);
    let bounds = card["bounds"].as_array().expect("bounds");
    assert_eq!(bounds.len(), 13);
    let hr = bounds.iter().find(|b| b["name"] == "hr").expect("hr bound");
    assert_eq!(
        (hr["source"].as_str(), hr["lo"].as_f64(), hr["hi"].as_f64()),
        (Some("prior"), Some(40.0), Some(150.0))
    );
    let ees = bounds
        .iter()
        .find(|b| b["name"] == "lv_ees")
        .expect("lv_ees bound");
    assert_eq!(ees["source"], "prior");
    assert!(bounds.iter().filter(|b| b["source"] != "prior").count() == 11);
    let acc = card["acceptance"].as_f64().expect("acceptance");
    assert!(acc > 0.0 && acc <= 1.0, "acceptance {acc}");
    let model = cardiotwin_firmware::load(&bytes).expect("load");
    assert_eq!(model.bounds().len(), 13);
    // The guard: fitted on the 64 calibration cases, its threshold at 1 % on the
    // validation records, the same threshold in the file as on the card.
    let guard = &card["guard"];
    assert_eq!(guard["fit_cases"], 64);
    assert_eq!(guard["false_alarm"].as_f64(), Some(0.01));
    let threshold = guard["threshold"].as_f64().expect("threshold");
    assert!(threshold > 0.0);
    // (the card's JSON writes the f32 at its shortest: compare as f32)
    assert_eq!(model.guard().map(|g| g.threshold), Some(threshold as f32));

    // Calibration cases come from the training split only.
    let split = Split::read(&run.join("split.json")).expect("split");
    let cal: Vec<u64> = card["calibration"]["records"]
        .as_array()
        .expect("records")
        .iter()
        .map(|v| v.as_u64().expect("index"))
        .collect();
    assert_eq!(cal.len(), 64);
    assert!(
        cal.iter().all(|i| split.train.contains(i)),
        "calibration outside train"
    );
    assert!(
        cal.iter()
            .all(|i| !split.test.contains(i) && !split.val.contains(i))
    );

    // Fidelity table: one row per biomarker, finite R² for the varying ones.
    let f = &card["fidelity"];
    assert_eq!(f["n_test"], 12);
    assert_eq!(f["samples"], 40);
    let rows = f["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 13);
    let finite = rows.iter().filter(|r| r["quant_r2"].is_number()).count();
    assert!(finite >= 5, "{rows:?}");
    for r in rows {
        if let (Some(a), Some(b), Some(d)) = (
            r["float_mace"].as_f64(),
            r["quant_mace"].as_f64(),
            r["delta_mace"].as_f64(),
        ) {
            assert!((b - a - d).abs() < 1e-12);
            assert!((0.0..=1.0).contains(&a) && (0.0..=1.0).contains(&b));
        }
        let flagged = r["flagged"].as_bool().expect("flag");
        let dm = r["delta_mace"].as_f64().unwrap_or(0.0).abs();
        let dr = r["delta_r2"].as_f64().unwrap_or(0.0).abs();
        assert_eq!(flagged, dm > 0.01 || dr > 0.005, "{r}");
    }

    // Same command, same bytes.
    let again = dir.join("again.ctm");
    export(run, &again, &[]);
    assert_eq!(
        bytes,
        std::fs::read(&again).expect("again"),
        "export is deterministic"
    );
    // Another calibration seed gives another file (the check above can fail).
    let other = dir.join("other.ctm");
    export(run, &other, &["--calibration-seed", "9"]);
    assert_ne!(bytes, std::fs::read(&other).expect("other"));

    // infer on a test record written as CSV (ppg, with a header), CSV (apw) and .npy (bcg).
    let idx = split.test[0];
    let raw: Vec<(SignalKind, Vec<f32>)> = [SignalKind::Ppg, SignalKind::Apw, SignalKind::Bcg]
        .into_iter()
        .map(|k| (k, raw_signal(ds, idx, k)))
        .collect();
    let ppg = dir.join("ppg.csv");
    let apw = dir.join("apw.csv");
    let bcg = dir.join("bcg.npy");
    let csv = |name: &str, v: &[f32]| {
        let mut t = format!("{name}\n");
        for x in v {
            t.push_str(&format!("{x:e}\n"));
        }
        t
    };
    std::fs::write(&ppg, csv("ppg_ml", &raw[0].1)).expect("ppg.csv");
    std::fs::write(&apw, csv("apw_mmhg", &raw[1].1)).expect("apw.csv");
    let mut buf = Vec::new();
    npy::write(
        &mut buf,
        npy::Dtype::F32,
        &[raw[2].1.len()],
        &npy::f32_bytes(&raw[2].1),
    )
    .expect("npy");
    std::fs::write(&bcg, buf).expect("bcg.npy");
    let p = |f: &Path| format!("{}@250", f.display());
    let out = ok(&[
        "infer",
        "--model",
        &s(&ctm),
        "--ppg",
        &p(&ppg),
        "--apw",
        &p(&apw),
        "--bcg",
        &p(&bcg),
        "--samples",
        "64",
        "--seed",
        "3",
        "--json",
    ]);
    let rep: serde_json::Value = serde_json::from_str(&out).expect("infer JSON");
    let bms = rep["biomarkers"].as_array().expect("biomarkers");
    assert_eq!(bms.len(), 13);
    for b in bms {
        let (lo, med, hi) = (
            b["q05"].as_f64().expect("q05"),
            b["median"].as_f64().expect("median"),
            b["q95"].as_f64().expect("q95"),
        );
        assert!(lo <= med && med <= hi, "{b}");
    }
    let offset = rep["offset"].as_u64().expect("offset");
    // The guard's reading and the bounds' acceptance are in the report.
    let g = &rep["guard"];
    assert!(g["distance"].as_f64().is_some_and(|d| d >= 0.0), "{g}");
    assert_eq!(
        g["outside"].as_bool(),
        Some(g["distance"].as_f64() > g["threshold"].as_f64())
    );
    let acc = rep["acceptance"].as_f64().expect("acceptance");
    assert!(acc > 0.0 && acc <= 1.0);

    // The same through the library on the training preprocessing's windows.
    let post = Posterior::load(&run.join("ppg+apw+bcg").join("seed0")).expect("posterior");
    assert_eq!(
        offset,
        post.meta().max_offset,
        "default offset: the latest window"
    );
    let obs = post
        .observation_from_raw(
            &raw.iter()
                .map(|(k, v)| (*k, v.as_slice(), 250))
                .collect::<Vec<_>>(),
            offset,
        )
        .expect("observation");
    let model = cardiotwin_firmware::load(&bytes).expect("load");
    let refs: Vec<&[f32]> = obs.windows.iter().map(|w| w.as_slice()).collect();
    let d = model.dim();
    let mut th = vec![0.0f32; 64 * d];
    let mut lq = vec![0.0f32; 64];
    let mut scratch = Box::new(cardiotwin_firmware::Scratch::new());
    model
        .posterior(&refs, 64, 3, &mut scratch, &mut th, &mut lq)
        .expect("posterior");
    let sum = cardiotwin_firmware::summarize(&th, &lq, 64, d).expect("summary");
    for (j, b) in bms.iter().enumerate() {
        let med = b["median"].as_f64().expect("median") as f32;
        assert_eq!(med, sum[j].median, "{}: CLI vs library", b["name"]);
    }

    // Table output names the biomarkers.
    let table = ok(&[
        "infer",
        "--model",
        &s(&ctm),
        "--ppg",
        &p(&ppg),
        "--apw",
        &p(&apw),
        "--bcg",
        &p(&bcg),
    ]);
    assert!(table.contains("lv_ef") && table.contains("90 %"), "{table}");

    // Errors: missing signal, bad file, missing rate.
    let err = fails(&[
        "infer",
        "--model",
        &s(&ctm),
        "--ppg",
        &p(&ppg),
        "--apw",
        &p(&apw),
    ]);
    assert!(err.contains("needs signal(s) bcg"), "{err}");
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "1.0\n2.0\nabc\n").expect("bad.csv");
    let err = fails(&[
        "infer",
        "--model",
        &s(&ctm),
        "--ppg",
        &p(&bad),
        "--apw",
        &p(&apw),
        "--bcg",
        &p(&bcg),
    ]);
    assert!(err.contains("bad.csv") && err.contains("line 3"), "{err}");
    let err = fails(&[
        "infer",
        "--model",
        &s(&ctm),
        "--ppg",
        &s(&ppg),
        "--apw",
        &p(&apw),
        "--bcg",
        &p(&bcg),
    ]);
    assert!(err.contains("no rate"), "{err}");
    // A draw count beyond the firmware's limit is refused before anything is allocated
    // for it: a clean error, not an out-of-memory abort or a capacity-overflow panic.
    for n in [
        "1048577",
        "1000000000",
        "4294967296",
        "18446744073709551615",
        "0",
    ] {
        let (model, signals) = (s(&ctm), [p(&ppg), p(&apw), p(&bcg)]);
        let mut args = vec!["infer", "--model", &model, "--samples", n];
        for (flag, file) in ["--ppg", "--apw", "--bcg"].into_iter().zip(&signals) {
            args.extend([flag, file.as_str()]);
        }
        let o = cardiotwin(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "--samples {n}: {err}");
        assert!(
            err.contains(&format!("--samples must be 1 to 1048576, got {n}")),
            "--samples {n}: {err}"
        );
    }
    let err = fails(&[
        "infer",
        "--model",
        &s(&dir.join("nope.ctm")),
        "--ppg",
        &p(&ppg),
    ]);
    assert!(err.contains("nope.ctm"), "{err}");
    std::fs::write(dir.join("junk.ctm"), b"not a model").expect("junk");
    let err = fails(&[
        "infer",
        "--model",
        &s(&dir.join("junk.ctm")),
        "--ppg",
        &p(&ppg),
    ]);
    assert!(err.contains("junk.ctm"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn export_errors_name_the_problem() {
    let (_, run) = fixture();
    let dir = tmp("errors");
    let out = s(&dir.join("x.ctm"));
    let base = |combo: &str| {
        vec![
            "export-model".to_string(),
            "--run".into(),
            s(run),
            "--combo".into(),
            combo.into(),
            "--out".into(),
            out.clone(),
            "--quiet".into(),
        ]
    };
    let run_args = |v: Vec<String>| {
        let refs: Vec<&str> = v.iter().map(|a| a.as_str()).collect();
        fails(&refs)
    };
    let err = run_args(base("ppg"));
    assert!(
        err.contains("ppg is not in run") && err.contains("ppg+apw+bcg"),
        "{err}"
    );
    let err = run_args(base("ecg"));
    assert!(err.contains("unknown signal 'ecg'"), "{err}");
    let mut v = base("ppg+apw+bcg");
    v.extend(["--seed".into(), "1".into()]);
    let err = run_args(v);
    assert!(err.contains("--seed 1"), "{err}");
    let mut v = base("ppg+apw+bcg");
    v[2] = s(&dir.join("no-run"));
    let err = run_args(v);
    assert!(
        err.contains("no-run") && err.contains("not a training run"),
        "{err}"
    );
    // A run directory whose model was never trained.
    let empty = dir.join("untrained");
    std::fs::create_dir_all(&empty).expect("mkdir");
    for f in ["run.json", "split.json"] {
        std::fs::copy(run.join(f), empty.join(f)).expect("copy");
    }
    let mut v = base("ppg+apw+bcg");
    v[2] = s(&empty);
    let err = run_args(v);
    assert!(err.contains("no trained model in"), "{err}");
    assert!(!dir.join("x.ctm").exists(), "no file on failure");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A model trained for real sensors (the device contract and the measurement model)
/// exports as format 4 with its conditioning, context scalar, bounds and a guard
/// whose threshold was set on sensor windows, and `infer` runs it on raw files.
#[test]
fn a_sensor_trained_model_exports_and_infers() {
    let (ds, _) = fixture();
    let dir = tmp("sensor");
    let cfg = dir.join("sensor.toml");
    std::fs::create_dir_all(&dir).expect("dir");
    std::fs::write(
        &cfg,
        format!(
            "{TINY}[data.contract]\napw_level = \"context\"\namplitude = \"normalised\"\n[measurement]\nmodel = \"sensor\"\n"
        ),
    )
    .expect("config");
    let run = dir.join("run");
    ok(&[
        "train",
        "--dataset",
        &s(ds),
        "--combos",
        "ppg+apw+bcg",
        "--config",
        &s(&cfg),
        "--max-epochs",
        "2",
        "--quiet",
        "--out",
        &s(&run),
    ]);
    let ctm = dir.join("sensor.ctm");
    let card = export(&run, &ctm, &[]);
    let bytes = std::fs::read(&ctm).expect("ctm");
    assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), 4);
    let model = cardiotwin_firmware::load(&bytes).expect("load");
    assert_eq!(model.scalars(), 1, "the APW level");
    let apw = model
        .signals()
        .iter()
        .position(|k| *k == SignalKind::Apw)
        .expect("apw input");
    assert_eq!(
        model.conditioning(apw).condition,
        cardiotwin_shared::Condition::Centre
    );
    assert_eq!(card["guard"]["sensor"], true);
    assert!(card["guard"]["threshold"].as_f64().is_some_and(|t| t > 0.0));
    // infer on a test record's raw channels.
    let split = Split::read(&run.join("split.json")).expect("split");
    let idx = split.test[0];
    let mut args = vec!["infer".to_string(), "--model".into(), s(&ctm)];
    for kind in [SignalKind::Ppg, SignalKind::Apw, SignalKind::Bcg] {
        let f = dir.join(format!("{}.csv", kind.name()));
        let text: String = raw_signal(ds, idx, kind)
            .iter()
            .map(|v| format!("{v}\n"))
            .collect();
        std::fs::write(&f, text).expect("csv");
        args.push(format!("--{}", kind.name()));
        args.push(format!("{}@250", s(&f)));
    }
    args.push("--json".into());
    let refs: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
    let rep: serde_json::Value = serde_json::from_str(&ok(&refs)).expect("infer JSON");
    assert_eq!(rep["biomarkers"].as_array().map(|b| b.len()), Some(13));
    assert!(rep["guard"]["distance"].as_f64().is_some());
    let _ = std::fs::remove_dir_all(&dir);
}
