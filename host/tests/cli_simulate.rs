//! `cardiotwin simulate` end to end — issue #4's check command: the files it writes,
//! the baseline's physiological ranges, and clear errors for bad parameters.

use std::path::PathBuf;
use std::process::Command;

fn cardiotwin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args(args)
        .output()
        .expect("run cardiotwin")
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cardiotwin-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn baseline_writes_signals_biomarkers_and_plot_in_the_physiological_ranges() {
    let out = temp("baseline");
    let o = cardiotwin(&[
        "simulate",
        "--baseline",
        "--preset",
        "quick",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--plot",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints JSON");
    let text = std::fs::read_to_string(out.join("biomarkers.json")).expect("biomarkers.json");
    let j: serde_json::Value = serde_json::from_str(&text).expect("biomarkers.json parses");
    assert_eq!(printed, j, "--json prints what biomarkers.json holds");
    assert_eq!(j["converged"], true);
    assert!(j["cycles"].as_u64().expect("cycles") >= 4);
    assert!(j["wall_s"].as_f64().expect("wall time") > 0.0);
    assert_eq!(j["theta"].as_array().expect("parameters").len(), 7);
    let b = j["biomarkers"].as_array().expect("biomarkers");
    assert_eq!(b.len(), 13);
    let value = |name: &str| {
        b.iter()
            .find(|x| x["name"] == name)
            .and_then(|x| x["value"].as_f64())
            .unwrap_or_else(|| panic!("no biomarker {name}: {text}"))
    };
    assert!(b.iter().all(|x| x["unit"].is_string()));
    // Issue #4's ranges at baseline.
    for (name, lo, hi) in [
        ("co", 4.0, 7.0),
        ("lv_ef", 50.0, 70.0),
        ("cvp", 2.0, 8.0),
        ("mpap", 10.0, 20.0),
        ("hr", 75.0, 75.0),
    ] {
        let v = value(name);
        assert!((lo..=hi).contains(&v), "{name} {v} outside {lo}–{hi}");
    }
    let h = &j["haemodynamics"];
    let sys = h["aortic_systolic_mmhg"].as_f64().expect("systolic");
    let dia = h["aortic_diastolic_mmhg"].as_f64().expect("diastolic");
    assert!(
        (100.0..=140.0).contains(&sys) && (60.0..=90.0).contains(&dia),
        "{sys}/{dia}"
    );
    assert!(h["pulse_amplification"].as_f64().expect("amplification") > 1.0);
    let sv = h["stroke_volume_ml"].as_f64().expect("stroke volume");
    let swing = value("lv_edv") - value("lv_esv");
    assert!(
        (sv - swing).abs() <= 2e-3 * swing,
        "ejected {sv} vs EDV − ESV {swing}"
    );
    // signals.csv: a header naming the signals and traces, then 2560 rows at 250 Hz.
    let csv = std::fs::read_to_string(out.join("signals.csv")).expect("signals.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    for col in [
        "t_s", "apw", "ppg", "bcg_hf", "bcg_lat", "bcg_dv", "p_root", "q_av", "p_lv",
    ] {
        assert!(header.contains(&col), "signals.csv lacks {col}: {header:?}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 2560);
    let t1: f64 = rows[1]
        .split(',')
        .next()
        .and_then(|v| v.parse().ok())
        .expect("t");
    assert!((t1 - 1.0 / 250.0).abs() < 1e-6, "second sample at {t1} s");
    let png = std::fs::metadata(out.join("simulation.png")).expect("simulation.png");
    assert!(png.len() > 10_000, "plot of {} bytes", png.len());

    // The same signals.csv feeds `infer` column by column (`FILE@HZ:COLUMN`, by header
    // name), and the shipped device model brackets the simulated HR, MAP and CO.
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/device.ctm");
    let col = |c: &str| format!("{}@250:{c}", out.join("signals.csv").display());
    let o = cardiotwin(&[
        "infer",
        "--model",
        model,
        "--ppg",
        &col("ppg"),
        "--apw",
        &col("apw"),
        "--bcg",
        &col("bcg_hf"),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let inferred: serde_json::Value = serde_json::from_slice(&o.stdout).expect("infer --json");
    for name in ["hr", "map", "co"] {
        let r = inferred["biomarkers"]
            .as_array()
            .and_then(|v| v.iter().find(|x| x["name"] == name))
            .unwrap_or_else(|| panic!("infer reports no {name}: {inferred}"));
        let (lo, hi) = (r["q05"].as_f64().unwrap(), r["q95"].as_f64().unwrap());
        let truth = value(name);
        assert!(
            (lo..=hi).contains(&truth),
            "{name}: simulated {truth} outside the 90 % interval [{lo}, {hi}]"
        );
    }
    // The simulated signals pass the signal-quality checks; white noise in the PPG
    // slot does not, and --strict then exits non-zero. The baseline's Olufsen wall law
    // (k1 2e7, k2 −22.5, k3 8.65e5) lies outside the prior the model was trained on,
    // and the model's guard says so: the verdict is `suspect` for the guard alone.
    for q in inferred["quality"].as_array().expect("quality") {
        assert_eq!(q["flags"].as_array().map(|f| f.len()), Some(0), "{q}");
    }
    assert_eq!(inferred["hr_agreement"], true);
    assert_eq!(inferred["guard"]["outside"], true, "{}", inferred["guard"]);
    assert_eq!(inferred["verdict"], "suspect");
    let mut noise = String::from("x\n");
    let mut s = 0x2545_f491_u32;
    for _ in 0..2560 {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        noise.push_str(&format!("{}\n", f64::from(s) / f64::from(u32::MAX) - 0.5));
    }
    let noise_path = out.join("noise.csv");
    std::fs::write(&noise_path, noise).expect("noise.csv");
    let noisy = format!("{}@250:x", noise_path.display());
    let (apw, bcg) = (col("apw"), col("bcg_hf"));
    for strict in [false, true] {
        let mut args = vec![
            "infer", "--model", model, "--ppg", &noisy, "--apw", &apw, "--bcg", &bcg, "--json",
        ];
        if strict {
            args.push("--strict");
        }
        let o = cardiotwin(&args);
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("infer --json");
        assert_eq!(report["verdict"], "suspect", "{}", report["quality"]);
        assert_eq!(report["quality"][0]["signal"], "ppg");
        let flags = report["quality"][0]["flags"].to_string();
        assert!(
            flags.contains("not_periodic"),
            "white noise PPG flags: {flags}"
        );
        assert_eq!(o.status.success(), !strict, "--strict {strict}");
        if strict {
            assert!(String::from_utf8_lossy(&o.stderr).contains("the verdict is 'suspect'"));
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn theta_takes_negative_numbers_and_names_what_lies_outside_the_prior() {
    // k2's whole prior range is negative; this θ is physical but k1 lies outside the prior.
    let out = temp("theta");
    let o = cardiotwin(&[
        "simulate",
        "--theta",
        "75",
        "2e7",
        "-22.53",
        "865000",
        "2.88",
        "1",
        "1",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("outside the prior box") && err.contains("k1 = 20000000"),
        "{err}"
    );
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints JSON");
    assert_eq!(j["theta"][2], -22.53);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_parameters_are_named_and_nothing_is_written() {
    for (params, says) in [
        ("hr=fast", "--params hr: 'fast' is not a number"),
        ("heart_rate=70", "unknown key 'heart_rate'"),
        ("hr", "is not key=value"),
        ("hr=inf", "parameters must be finite"),
        // Impossible values are typed errors naming the parameter, not runs (#24).
        ("lv_ees=-1", "lv_ees = -1 must be > 0"),
        ("lv_ees=0", "lv_ees = 0 must be > 0"),
        ("c_scale=0", "c_scale = 0 must be > 0"),
        ("r2_scale=-0.5", "r2_scale = -0.5 must be > 0"),
        ("hr=0", "hr = 0 must be > 0"),
        ("k3=-1e6", "gives Eh/r0"),
        // Stiff beyond any artery: before, k1 = 1e308 never finished.
        ("k1=1e308", "more than 100 m/s"),
        ("k3=4294967296", "more than 100 m/s"),
    ] {
        let out = temp("bad");
        let o = cardiotwin(&[
            "simulate",
            "--params",
            params,
            "--out",
            out.to_str().expect("utf-8 path"),
        ]);
        assert!(!o.status.success(), "{params} was accepted");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{params}: {err}");
        assert!(!out.exists(), "{params}: output directory created");
    }
    let o = cardiotwin(&[
        "simulate",
        "--out",
        temp("none").to_str().expect("utf-8 path"),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("give --baseline"));
}

#[test]
fn a_rerun_replaces_every_output_and_an_unusable_out_fails_before_simulating() {
    let out = temp("rerun");
    std::fs::create_dir_all(&out).expect("dir");
    // A plot left by an earlier run must not survive a run without --plot.
    std::fs::write(out.join("simulation.png"), b"stale").expect("stale plot");
    let o = cardiotwin(&[
        "simulate",
        "--baseline",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join("simulation.png").exists(), "stale plot kept");
    let names: Vec<String> = std::fs::read_dir(&out)
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.starts_with(".tmp-")),
        "temporary files left: {names:?}"
    );
    // --out naming a regular file: refused at once, nothing simulated.
    let file = out.join("signals.csv");
    let t0 = std::time::Instant::now();
    let o = cardiotwin(&[
        "simulate",
        "--baseline",
        "--out",
        file.to_str().expect("utf-8"),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cannot create"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(t0.elapsed().as_secs_f64() < 5.0, "it simulated first");
    let _ = std::fs::remove_dir_all(&out);
}

/// `sim-1d` on an openBF network writes one CSV per vessel and the summary.
#[test]
fn cli_writes_csvs_and_summary() {
    let out = std::env::temp_dir().join(format!("cardiotwin-sim1d-{}", std::process::id()));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args(["sim-1d", "--network"])
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../simulator/data/boileau2015/ibif/ibif.yaml"
        ))
        .args(["--dx", "0.2", "--out"])
        .arg(&out)
        .arg("--json")
        .output()
        .expect("run cardiotwin");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&status.stdout).expect("summary on stdout");
    for key in [
        "cycles_run",
        "converged",
        "wall_time_s",
        "node_count",
        "steps",
        "node_updates_per_s",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(summary["converged"], serde_json::Value::Bool(true));
    let text = std::fs::read_to_string(out.join("d1.csv")).expect("d1.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,p_in_kpa,p_mid_kpa,p_out_kpa,q_in_ml_s,q_mid_ml_s,q_out_ml_s,r_mid_mm")
    );
    assert_eq!(lines.count(), 1100, "one 1.1 s cycle at 1 ms");
    assert!(out.join("summary.json").exists() && out.join("parent.csv").exists());
    let _ = std::fs::remove_dir_all(&out);
}
