//! End to end through the binary on the toy simulator: dataset → train (2 combinations,
//! 2 epochs) → evaluate → report; and `reproduce` with its stage reuse.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_cardiotwin")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cardiotwin-eval-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create temp dir");
    d
}

fn run(args: &[&str]) -> String {
    let out = Command::new(bin())
        .args(args)
        .output()
        .expect("run cardiotwin");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "cardiotwin {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// `cardiotwin dataset generate --preset toy` of `n` records with prior seed `seed`.
fn toy_dataset(out: &Path, n: u64, seed: u64) {
    let (n, seed, out) = (n.to_string(), seed.to_string(), out.display().to_string());
    run(&[
        "dataset", "generate", "--preset", "toy", "--n", &n, "--seed", &seed, "--out", &out,
    ]);
}

fn read_json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn evaluate_a_toy_run() {
    let dir = tmp("evaluate");
    let ds = dir.join("ds");
    let runp = dir.join("run");
    let ev = dir.join("eval");
    let s = |p: &Path| p.display().to_string();
    toy_dataset(&ds, 300, 3);
    run(&[
        "train",
        "--dataset",
        &s(&ds),
        "--combos",
        "ppg,ppg+apw+bcg",
        "--config",
        "device",
        "--max-epochs",
        "2",
        "--out",
        &s(&runp),
        "--quiet",
    ]);
    let stdout = run(&[
        "evaluate",
        "--run",
        &s(&runp),
        "--samples",
        "60",
        "--out",
        &s(&ev),
        "--quiet",
    ]);
    assert!(
        stdout.contains("ppg+apw+bcg") && stdout.contains("report:"),
        "{stdout}"
    );
    for f in [
        "report.md",
        "metrics.json",
        "summary.json",
        "summary.csv",
        "fig3_coverage.png",
        "fig4_widths.png",
        "fig5_pairplot.png",
        "mace_bars.png",
        "r2_bars.png",
        "tarp.png",
        "sbc.png",
        "ppg/seed0/metrics.json",
        "ppg+apw+bcg/seed0/metrics.json",
    ] {
        let p = ev.join(f);
        let len = std::fs::metadata(&p)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
            .len();
        assert!(len > 100, "{} is empty", p.display());
    }
    // metrics.json: combo → biomarker → {mace_mean, mace_std, r2_mean, r2_std, width90_median}.
    let m = read_json(&ev.join("metrics.json"));
    for combo in ["ppg", "ppg+apw+bcg"] {
        let co = &m[combo]["co"];
        for key in [
            "mace_mean",
            "mace_std",
            "r2_mean",
            "r2_std",
            "width90_median",
        ] {
            assert!(co.get(key).is_some(), "{combo}/co lacks {key}: {co}");
        }
        let mace = co["mace_mean"].as_f64().expect("mace is a number");
        assert!((0.0..=0.5).contains(&mace), "MACE {mace}");
        assert!(co["width90_median"].as_f64().expect("width") > 0.0);
        assert!(co["r2_median_mean"].as_f64().is_some(), "{co}");
    }
    // Per-model metrics: the test set is the split's, and 60 draws were used.
    let split = read_json(&runp.join("split.json"));
    let per = read_json(&ev.join("ppg/seed0/metrics.json"));
    assert_eq!(per["test_index"], split["test"]);
    assert_eq!(per["metrics"]["n_samples"], 60);
    let report = std::fs::read_to_string(ev.join("report.md")).expect("report");
    assert!(report.contains("Table 2") && report.contains("paper 0.0518±0.0337"));
    assert!(report.contains("Table 3") && report.contains("paper 0.935±0.019"));
    assert!(report.contains("## Findings"));
    assert!(report.contains("| ppg+apw+bcg | "), "{report}");
    assert!(report.contains("R² of the posterior median"), "{report}");
    // JSON output and reuse of the per-model results (same numbers).
    let json: serde_json::Value = serde_json::from_str(&run(&[
        "evaluate",
        "--run",
        &s(&runp),
        "--samples",
        "60",
        "--out",
        &s(&ev),
        "--quiet",
        "--json",
    ]))
    .expect("--json prints JSON");
    assert_eq!(json["combos"].as_array().map(|a| a.len()), Some(2));
    let again = read_json(&ev.join("ppg/seed0/metrics.json"));
    assert_eq!(again["metrics"], per["metrics"]);
    assert_eq!(json["split"], "test");
    // --split val evaluates the validation records and the report says so.
    let ev_val = dir.join("eval-val");
    let val: serde_json::Value = serde_json::from_str(&run(&[
        "evaluate",
        "--run",
        &s(&runp),
        "--samples",
        "60",
        "--split",
        "val",
        "--out",
        &s(&ev_val),
        "--quiet",
        "--json",
    ]))
    .expect("--json prints JSON");
    assert_eq!(val["split"], "val");
    let per_val = read_json(&ev_val.join("ppg/seed0/metrics.json"));
    assert_eq!(per_val["test_index"], split["val"]);
    assert_ne!(split["val"], split["test"]);
    let report = std::fs::read_to_string(ev_val.join("report.md")).expect("report");
    assert!(report.contains("**Validation set**"), "{report}");

    // The regression baseline on the same run: all seven combinations, the toy's heart
    // rate read off the pulse features, and the posterior's R² taken from `ev`.
    let b: serde_json::Value = serde_json::from_str(&run(&[
        "baseline",
        "--run",
        &s(&runp),
        "--eval",
        &s(&ev),
        "--json",
    ]))
    .expect("baseline --json prints JSON");
    let combos = b["combos"].as_array().expect("combos");
    assert_eq!(combos.len(), 7);
    let cell = |combo: &str, key: &str| {
        combos
            .iter()
            .find(|c| c["combo"] == combo)
            .and_then(|c| c["cells"].as_array())
            .and_then(|cs| cs.iter().find(|x| x["biomarker"] == key))
            .cloned()
            .unwrap_or_else(|| panic!("no {combo}/{key} in {b}"))
    };
    // (Measured: ppg, apw and all three ≥ 0.98; the toy's BCG, a flow derivative whose
    // fundamental is weak beside its harmonics, 0.93.)
    for (combo, at_least) in [
        ("ppg", 0.95),
        ("apw", 0.95),
        ("bcg", 0.85),
        ("ppg+apw+bcg", 0.95),
    ] {
        let hr = cell(combo, "hr")["ridge_r2"].as_f64().expect("R²");
        assert!(hr > at_least, "{combo}: ridge gets HR at R² {hr}");
        eprintln!("toy {combo}: ridge HR R² {hr:.3}");
    }
    assert_eq!(cell("ppg", "co")["npe_mode_r2"], m["ppg"]["co"]["r2_mean"]);
    assert_eq!(
        cell("ppg", "co")["npe_median_r2"],
        m["ppg"]["co"]["r2_median_mean"]
    );
    assert!(
        cell("bcg", "co")["npe_mode_r2"].is_null(),
        "bcg was not trained"
    );
    // The validation evaluation is not the test set's: refused, not compared.
    let o = Command::new(bin())
        .args(["baseline", "--run", &s(&runp), "--eval", &s(&ev_val)])
        .output()
        .expect("run cardiotwin");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("evaluated other records"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The stage names of a `stages.json`, in order.
fn stage_names(stages: &serde_json::Value) -> Vec<&str> {
    stages["stages"]
        .as_array()
        .expect("stages")
        .iter()
        .filter_map(|v| v["stage"].as_str())
        .collect()
}

#[test]
fn reproduce_runs_and_reuses_stages() {
    let dir = tmp("reproduce");
    let out = dir.join("r");
    let s = out.display().to_string();
    let args = [
        "reproduce",
        "--preset",
        "quick",
        "--sim",
        "toy",
        "--n",
        "200",
        "--epochs",
        "2",
        "--device-epochs",
        "3",
        "--seeds",
        "1",
        "--samples",
        "30",
        "--combos",
        "ppg,ppg+apw+bcg",
        "--out",
        &s,
        "--quiet",
    ];
    let first = run(&args);
    assert!(first.contains("report:"), "{first}");
    assert!(out.join("eval/report.md").is_file());
    let stages = read_json(&out.join("stages.json"));
    let names = stage_names(&stages);
    // `quick` trains every combination in the device size and exports the run's own
    // ppg+apw+bcg model: no separate device training.
    assert_eq!(names, ["dataset", "train", "evaluate", "export"]);
    assert_eq!(read_json(&out.join("run/run.json"))["config"], "device");
    // The exported combination trains for its own epoch cap, the others for --epochs.
    let trained = read_json(&out.join("run/metrics.json"));
    assert_eq!(trained["ppg"]["seed0"]["epochs"], 2, "{trained}");
    assert_eq!(trained["ppg+apw+bcg"]["seed0"]["epochs"], 3, "{trained}");
    // The exported wearable model loads with the firmware library, and its
    // float-vs-quantised table is in the report.
    let ctm = std::fs::read(out.join("export/device.ctm")).expect("device.ctm");
    let model = cardiotwin_firmware::load(&ctm).expect("loads");
    assert_eq!(model.signals().len(), 3);
    let card = read_json(&out.join("export/device.card.json"));
    assert_eq!(card["combo"], "ppg+apw+bcg");
    assert_eq!(card["run"], out.join("run").display().to_string());
    assert_eq!(
        card["fidelity"]["rows"].as_array().map(|r| r.len()),
        Some(model.dim())
    );
    let second = run(&args);
    assert!(
        second.contains("stage dataset") && second.contains("(reused)"),
        "{second}"
    );
    let stages = read_json(&out.join("stages.json"));
    for st in stages["stages"].as_array().expect("stages") {
        assert_eq!(st["reused"], true, "{st}");
    }
    let report = std::fs::read_to_string(out.join("eval/report.md")).expect("report");
    assert!(report.contains("## Stage times"));
    assert!(report.contains("## Exported device model"));
    // What the biomarkers depend on: the toy's HR biomarker is its hr parameter.
    assert!(
        report.contains("## What the biomarkers depend on"),
        "{report}"
    );
    assert!(report.contains("| hr [bpm] | 1.000 | +0.9"), "{report}");
    assert!(out.join("eval/sensitivity.png").is_file());
    // A different plan in the same directory is refused, naming the stage.
    let bad = Command::new(bin())
        .args([
            "reproduce",
            "--preset",
            "quick",
            "--sim",
            "toy",
            "--n",
            "300",
            "--out",
            &s,
            "--quiet",
        ])
        .output()
        .expect("run");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("stage 'dataset'"));
    // Without the combination it exports, `quick` refuses before any work, naming it.
    let bad = Command::new(bin())
        .args(["reproduce", "--preset", "quick", "--combos", "ppg,apw"])
        .args(["--out", &dir.join("none").display().to_string(), "--quiet"])
        .output()
        .expect("run");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("must include ppg+apw+bcg"), "{err}");
    assert!(!dir.join("none").join("dataset").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--preset paper` compares clean-trained models with the paper; the wearable's model is
/// trained beside them through the measurement model (stage `train-device`, at the same
/// time as stage `train`), with the paper scale's jitter floor, and that one is exported.
#[test]
fn reproduce_paper_exports_a_separately_trained_device_model() {
    let dir = tmp("reproduce-paper");
    let out = dir.join("r");
    let s = out.display().to_string();
    let text = run(&[
        "reproduce",
        "--preset",
        "paper",
        "--sim",
        "toy",
        "--n",
        "200",
        "--epochs",
        "1",
        "--seeds",
        "1",
        "--samples",
        "30",
        "--combos",
        "ppg+apw+bcg",
        "--out",
        &s,
        "--quiet",
    ]);
    assert!(text.contains("report:"), "{text}");
    let stages = read_json(&out.join("stages.json"));
    let names = stage_names(&stages);
    assert_eq!(
        names,
        ["dataset", "train", "train-device", "evaluate", "export"]
    );
    assert_eq!(read_json(&out.join("run/run.json"))["config"], "clean");
    let card = read_json(&out.join("export/device.card.json"));
    assert_eq!(card["run"], out.join("run-device").display().to_string());
    assert_eq!(card["config"], "device");
    // The compared model saw clean windows; the exported one, sensors, with no floor.
    let model_config = |run: &str| {
        std::fs::read_to_string(out.join(run).join("ppg+apw+bcg/seed0/config.toml"))
            .expect("a trained model's config.toml")
    };
    let (clean, device) = (model_config("run"), model_config("run-device"));
    assert!(!clean.contains("[measurement]"), "{clean}");
    assert!(device.contains("model = \"sensor\""), "{device}");
    for text in [&clean, &device] {
        assert!(text.contains("theta_noise_min = 0.0\n"), "{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_learning_curve_trains_nested_subsets_against_one_test_set() {
    let dir = tmp("curve");
    let ds = dir.join("ds");
    let out = dir.join("curve");
    let s = |p: &Path| p.display().to_string();
    toy_dataset(&ds, 300, 5);
    let (ds_arg, out_arg) = (s(&ds), s(&out));
    let args = [
        "learning-curve",
        "--dataset",
        &ds_arg,
        "--sizes",
        "60,120",
        "--combos",
        "ppg",
        "--max-epochs",
        "2",
        "--samples",
        "30",
        "--out",
        &out_arg,
        "--quiet",
        "--json",
    ];
    let curve: serde_json::Value =
        serde_json::from_str(&run(&args)).expect("--json prints the curve");
    assert_eq!(curve["n_train"]["60"], 60);
    assert_eq!(curve["n_train"]["120"], 120);
    for n in ["60", "120"] {
        let hr = &curve["points"][n]["ppg"]["hr"];
        assert!(
            hr["r2_mode"].is_number() && hr["mace"].is_number(),
            "{curve}"
        );
    }
    // Nested training sets, one validation and one test set.
    let small = read_json(&out.join("n60/split.json"));
    let large = read_json(&out.join("n120/split.json"));
    let set = |v: &serde_json::Value| -> std::collections::BTreeSet<u64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect()
    };
    assert!(set(&small["train"]).is_subset(&set(&large["train"])));
    assert_eq!(small["test"], large["test"]);
    assert_eq!(small["val"], large["val"]);
    let per = read_json(&out.join("n60/eval/ppg/seed0/metrics.json"));
    assert_eq!(per["test_index"], small["test"]);
    for f in [
        "learning_curve.json",
        "learning_curve.md",
        "learning_curve.png",
    ] {
        assert!(
            std::fs::metadata(out.join(f))
                .map(|m| m.len() > 100)
                .unwrap_or(false),
            "{f}"
        );
    }
    // Resumable: a second call trains nothing new and gives the same curve.
    let again: serde_json::Value = serde_json::from_str(&run(&args)).expect("JSON");
    assert_eq!(again, curve);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `peer windows` writes a model's inputs per split; `peer evaluate` scores another
/// estimator's draws with the crate's metrics: an oracle's (the truth, jittered) come
/// out at R² ≈ 1, a prior's (other cases' truths, never the case's own) near or below 0.
#[test]
fn peer_windows_and_evaluate_score_another_estimators_draws() {
    use cardiotwin::util::npy::{self, Dtype};
    let dir = tmp("peer");
    let (ds, runp, win) = (dir.join("ds"), dir.join("run"), dir.join("win"));
    let s = |p: &Path| p.display().to_string();
    toy_dataset(&ds, 200, 3);
    run(&[
        "train",
        "--dataset",
        &s(&ds),
        "--combos",
        "ppg+apw+bcg",
        "--config",
        "device",
        "--max-epochs",
        "1",
        "--out",
        &s(&runp),
        "--quiet",
    ]);
    run(&[
        "peer",
        "windows",
        "--run",
        &s(&runp),
        "--combo",
        "ppg+apw+bcg",
        "--train-draws",
        "2",
        "--out",
        &s(&win),
    ]);
    let meta = read_json(&win.join("meta.json"));
    let split = read_json(&runp.join("split.json"));
    let n_train = split["train"].as_array().unwrap().len();
    assert_eq!(
        meta["index"]["train"].as_array().unwrap().len(),
        2 * n_train
    );
    assert_eq!(meta["signals"], serde_json::json!(["ppg", "apw", "bcg"]));
    let read = |name: &str| {
        let mut f = std::fs::File::open(win.join(name)).unwrap();
        npy::read(&mut f).unwrap()
    };
    let x = read("test_x.npy");
    let theta = read("test_theta.npy");
    let (n, d) = (theta.shape[0], theta.shape[1]);
    assert_eq!(x.shape, vec![n, 3, 1024]);
    assert_eq!(meta["index"]["test"].as_array().unwrap().len(), n);
    let truth = theta.to_f64();
    let draws = 20;
    let write = |name: &str, shape: &[usize], v: &[f64]| {
        let mut buf = Vec::new();
        npy::write(&mut buf, Dtype::F64, shape, &npy::f64_bytes(v)).unwrap();
        std::fs::write(win.join(name), buf).unwrap();
    };
    let score = |samples: Vec<f64>| -> serde_json::Value {
        write("samples.npy", &[n, draws, d], &samples);
        write("log_prob.npy", &[n, draws], &vec![0.0; n * draws]);
        let out = run(&["peer", "evaluate", "--windows", &s(&win), "--json"]);
        serde_json::from_str::<serde_json::Value>(&out).expect("--json")["peer"].clone()
    };
    let oracle: Vec<f64> = (0..n)
        .flat_map(|i| (0..draws).flat_map(move |k| (0..d).map(move |j| (i, k, j))))
        .map(|(i, k, j)| truth[i * d + j] * (1.0 + 1e-6 * k as f64))
        .collect();
    let prior: Vec<f64> = (0..n)
        .flat_map(|i| (0..draws).flat_map(move |k| (0..d).map(move |j| (i, k, j))))
        .map(|(i, k, j)| truth[((i + 1 + k % (n - 1)) % n) * d + j])
        .collect();
    let (good, bad) = (score(oracle), score(prior));
    let r2 = |m: &serde_json::Value| -> Vec<f64> {
        m["r2"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|v| v.as_f64())
            .collect()
    };
    assert!(!r2(&good).is_empty());
    assert!(
        r2(&good).iter().all(|v| *v > 0.99),
        "oracle: {:?}",
        r2(&good)
    );
    assert!(r2(&bad).iter().all(|v| *v < 0.3), "prior: {:?}", r2(&bad));
    // A file of the wrong shape is named.
    write(
        "samples.npy",
        &[n, draws, d + 1],
        &vec![0.0; n * draws * (d + 1)],
    );
    let o = Command::new(bin())
        .args(["peer", "evaluate", "--windows", &s(&win)])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("expected"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
