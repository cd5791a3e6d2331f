//! `cardiotwin dataset …` end to end, on the toy preset: killed and resumed runs equal an
//! uninterrupted one, job-array shards merge into the single-machine dataset byte for
//! byte, a flipped byte is detected, NumPy reads the arrays, the plot renders, the
//! sensitivity analysis finds the toy's own parameters.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_cardiotwin")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cardiotwin-ds-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `cardiotwin dataset generate` on the toy preset with the tests' fixed settings.
fn generate_command(out: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(bin());
    c.args(["dataset", "generate", "--preset", "toy", "--seed", "11"])
        .args(["--shard-size", "100", "--jobs", "2"])
        .arg("--out")
        .arg(out)
        .args(extra);
    c
}

fn generate(out: &Path, extra: &[&str]) -> std::process::Output {
    generate_command(out, extra)
        .output()
        .expect("run cardiotwin")
}

/// Stdout of a finished command as JSON, after checking that it succeeded.
fn json_of(out: std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| {
            (
                e.file_name().to_string_lossy().to_string(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn assert_same_dataset(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(
        fa.keys().collect::<Vec<_>>(),
        fb.keys().collect::<Vec<_>>(),
        "file sets differ"
    );
    for (name, bytes) in &fa {
        assert!(
            bytes == &fb[name],
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

#[test]
fn killed_runs_resume_to_exactly_the_uninterrupted_dataset() {
    let n = "2400";
    let reference = scratch("ref");
    let out = generate(&reference, &["--n", n]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let resumed = scratch("killed");
    // SIGKILL at pseudo-random moments (fixed seed), several times.
    let mut state = 0x5eed_u64;
    let mut kills = 0;
    for _ in 0..5 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let after = Duration::from_millis(150 + (state >> 33) % 1200);
        let mut child = generate_command(&resumed, &["--n", n])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while t0.elapsed() < after {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            kills += 1;
        }
        let _ = child.wait();
    }
    assert!(
        kills >= 3,
        "only {kills} runs were killed mid-way; the test proves nothing"
    );
    let j = json_of(generate(&resumed, &["--n", n, "--json"]));
    assert_eq!(j["complete"], true);
    assert!(
        j["shards_resumed"].as_u64().unwrap() > 0,
        "nothing was resumed: {j}"
    );
    assert_same_dataset(&reference, &resumed);
    let _ = std::fs::remove_dir_all(&resumed);
    let _ = std::fs::remove_dir_all(&reference);
}

#[test]
fn job_array_shards_merge_into_the_single_machine_dataset() {
    let whole = scratch("whole");
    assert!(generate(&whole, &["--n", "450"]).status.success());
    let parts: Vec<PathBuf> = (0..3).map(|k| scratch(&format!("part{k}"))).collect();
    for (k, p) in parts.iter().enumerate() {
        let out = generate(p, &["--n", "450", "--shard", &format!("{k}/3")]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // Disjoint: no shard file appears in two parts.
    let names: Vec<String> = parts
        .iter()
        .flat_map(|p| files(p).into_keys())
        .filter(|n| n.starts_with("shard-"))
        .collect();
    let unique: std::collections::BTreeSet<_> = names.iter().collect();
    assert_eq!(unique.len(), names.len());
    let merged = scratch("merged");
    let out = Command::new(bin())
        .args(["dataset", "merge"])
        .args(&parts)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_same_dataset(&whole, &merged);
    // A dataset with another seed is refused, naming the field.
    let other = scratch("other");
    let out = Command::new(bin())
        .args([
            "dataset",
            "generate",
            "--preset",
            "toy",
            "--seed",
            "12",
            "--shard-size",
            "100",
            "--n",
            "450",
            "--shard",
            "0/3",
        ])
        .arg("--out")
        .arg(&other)
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = Command::new(bin())
        .args(["dataset", "merge"])
        .arg(&parts[1])
        .arg(&other)
        .arg("--out")
        .arg(scratch("bad"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("seed differs"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Regenerating into a directory of another dataset is refused too.
    let out = Command::new(bin())
        .args([
            "dataset",
            "generate",
            "--preset",
            "toy",
            "--seed",
            "99",
            "--n",
            "450",
            "--shard-size",
            "100",
        ])
        .arg("--out")
        .arg(&whole)
        .output()
        .unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("different dataset")
    );
    for d in parts.iter().chain([&whole, &merged, &other]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn info_detects_a_flipped_byte_and_numpy_reads_the_arrays() {
    let dir = scratch("info");
    assert!(generate(&dir, &["--n", "250"]).status.success());
    let j = json_of(
        Command::new(bin())
            .args(["dataset", "info", "--json"])
            .arg(&dir)
            .output()
            .unwrap(),
    );
    assert_eq!(j["done"], 250);
    assert_eq!(j["verified_files"], 15);
    assert!(j["bytes_per_simulation"].as_f64().unwrap() > 51_200.0);

    // NumPy: shapes and dtypes as the manifest claims.
    let script = r#"
import json, sys, numpy as np
d = sys.argv[1]
m = json.load(open(d + "/manifest.json"))
nc, ns, nb, npar = len(m["channels"]), m["signal_samples"], len(m["biomarkers"]), len(m["params"])
total = 0
for s in m["shards"]:
    f = {k: np.load(d + "/" + v["name"]) for k, v in s["files"].items() if k != "errors"}
    n = s["count"]
    assert f["params"].shape == (n, npar) and f["params"].dtype == np.float64
    assert f["biomarkers"].shape == (n, nb) and f["biomarkers"].dtype == np.float64
    assert f["signals"].shape == (n, nc, ns) and f["signals"].dtype == np.float32
    assert f["status"].shape == (n,) and f["status"].dtype == np.int32
    ok = f["status"] == 0
    assert np.isfinite(f["signals"][ok]).all() and np.isnan(f["biomarkers"][~ok]).all()
    total += n
print(total)
"#;
    let py = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&dir)
        .output()
        .expect("python3");
    assert!(
        py.status.success(),
        "numpy could not read the dataset (is numpy installed? `python3 -m pip install numpy`):\n{}",
        String::from_utf8_lossy(&py.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&py.stdout).trim(), "250");

    // The plot renders.
    let png = dir.join("overview.png");
    let out = Command::new(bin())
        .args(["dataset", "plot"])
        .arg(&dir)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG") && bytes.len() > 20_000);
    std::fs::remove_file(&png).unwrap();

    // One flipped byte in a shard: info fails and names the file.
    let target = dir.join("shard-00001-signals.npy");
    let mut b = std::fs::read(&target).unwrap();
    let k = b.len() / 2;
    b[k] ^= 0x01;
    std::fs::write(&target, &b).unwrap();
    let out = Command::new(bin())
        .args(["dataset", "info"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("shard-00001-signals.npy is corrupt"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sensitivity_finds_the_toy_models_own_parameters() {
    // The toy's HR and LV Ees biomarkers are its hr and lv_ees parameters: each depends on
    // that parameter alone, and sweeping it over the prior (40–150 bpm, 0.5–5 mmHg/mL)
    // moves the biomarker by exactly the range.
    let dir = scratch("sensitivity");
    assert!(generate(&dir, &["--n", "300"]).status.success());
    let png = dir.join("sensitivity.png");
    let j = json_of(
        Command::new(bin())
            .args(["dataset", "sensitivity", "--json", "--plot"])
            .arg(&png)
            .arg(&dir)
            .output()
            .unwrap(),
    );
    let params: Vec<&str> = j["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_str().unwrap())
        .collect();
    assert_eq!(
        params,
        ["hr", "k1", "k2", "k3", "lv_ees", "r2_scale", "c_scale"]
    );
    let target = |name: &str| {
        j["targets"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["name"] == name)
            .unwrap_or_else(|| panic!("no target {name}"))
            .clone()
    };
    for (name, k, sweep) in [("hr", 0, 110.0), ("lv_ees", 4, 4.5)] {
        let t = target(name);
        let share = |i: usize| t["unique_share"][i].as_f64().unwrap();
        let effect = |i: usize| t["sweep_effect"][i].as_f64().unwrap();
        assert!(share(k) > 0.999, "{name}: {t}");
        assert!((effect(k) - sweep).abs() < 1e-6 * sweep, "{name}: {t}");
        for i in (0..7).filter(|&i| i != k) {
            assert!(
                share(i).abs() < 1e-6 && effect(i).abs() < 1e-6 * sweep,
                "{name}: {t}"
            );
        }
    }
    // Signal features are analysed too.
    assert!(target("APW pulse pressure")["r2"].as_f64().unwrap() > 0.5);
    let bytes = std::fs::read(&png).unwrap();
    assert!(bytes.starts_with(b"\x89PNG"));

    // A reader that closes the pipe early (`… | head`) ends the command quietly: no
    // panic from `println!`. The read end is closed before the analysis has printed.
    let mut child = Command::new(bin())
        .args(["dataset", "sensitivity"])
        .arg(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert!(
            out.status.success() || out.status.signal() == Some(13),
            "{:?}: {err}",
            out.status
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn impossible_counts_are_refused_before_any_planning() {
    // The shard list is built up front: a huge --n must be refused at once, naming the
    // limit, and leave nothing behind.
    for (n, says) in [
        ("1000000000000", "more than the 100000000 simulations"),
        (
            "18446744073709551615",
            "more than the 100000000 simulations",
        ),
    ] {
        let out = scratch(&format!("huge-{n}"));
        let o = generate(&out, &["--n", n]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "--n {n}: {err}");
        assert!(err.contains(says), "--n {n}: {err}");
        assert!(!out.exists(), "--n {n}: {} was created", out.display());
    }
    // Too many shards for the count.
    let out = scratch("many-shards");
    let o = Command::new(bin())
        .args(["dataset", "generate", "--preset", "toy", "--seed", "11"])
        .args(["--n", "50000000", "--shard-size", "1", "--out"])
        .arg(&out)
        .output()
        .expect("run cardiotwin");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("use a larger --shard-size"),
        "{err}"
    );
    assert!(!out.exists());
}

#[test]
fn a_manifest_whose_counts_do_not_add_up_is_refused_by_info() {
    // Before: a hand-edited count gave "644/600 simulations" and exit 0.
    let dir = scratch("counts");
    assert!(generate(&dir, &["--n", "250"]).status.success());
    let manifest = dir.join("manifest.json");
    let original = std::fs::read_to_string(&manifest).unwrap();
    let info = || {
        Command::new(bin())
            .args(["dataset", "info"])
            .arg(&dir)
            .output()
            .unwrap()
    };
    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut m: serde_json::Value = serde_json::from_str(&original).unwrap();
        f(&mut m);
        std::fs::write(&manifest, serde_json::to_string_pretty(&m).unwrap()).unwrap();
    };
    type Edit<'a> = &'a dyn Fn(&mut serde_json::Value);
    let cases: [(&str, Edit); 5] = [
        ("lists simulations 100..244", &|m| {
            m["shards"][1]["count"] = 144.into();
            m["shards"][1]["ok"] = 144.into();
        }),
        ("do not add up to its 100 simulations", &|m| {
            m["shards"][0]["ok"] = 99.into()
        }),
        ("is listed twice", &|m| {
            let s = m["shards"][0].clone();
            m["shards"].as_array_mut().unwrap().push(s);
        }),
        ("is beyond the 3 shards", &|m| {
            m["shards"][2]["index"] = 7.into()
        }),
        ("holds 50 simulations", &|m| {
            // Consistent manifest, arrays of another size: n 300 makes shard 2 hold 100.
            m["n"] = 300.into();
            m["shards"][2]["count"] = 100.into();
            let ok = m["shards"][2]["ok"].as_u64().unwrap();
            m["shards"][2]["ok"] = (ok + 50).into();
        }),
    ];
    for (says, f) in cases {
        edit(f);
        let o = info();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{says}: {err}");
        assert!(err.contains(says), "expected '{says}' in: {err}");
    }
    std::fs::write(&manifest, &original).unwrap();
    assert!(info().status.success());
    let _ = std::fs::remove_dir_all(&dir);
}
