//! `cardiotwin preprocess` end to end: the demo's digests equal the board demo's
//! computation, and bad files get a clear error and a non-zero exit.

use std::process::Command;

fn cardiotwin(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args(args)
        .output()
        .expect("run cardiotwin")
}

#[test]
fn demo_json_reports_three_channels_with_digests() {
    let out = cardiotwin(&["preprocess", "--demo", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let arr = j.as_array().unwrap();
    assert_eq!(arr.len(), 3);
    for (c, name) in arr.iter().zip(["apw", "ppg", "bcg"]) {
        assert_eq!(c["signal"], name);
        assert_eq!(c["rate_hz"], 250);
        assert_eq!(c["digest_f32"].as_str().unwrap().len(), 16);
        assert_eq!(c["quantized"]["saturated"], 0);
    }
}

#[test]
fn a_csv_with_a_nan_names_the_sample_and_fails() {
    let dir = std::env::temp_dir().join(format!("cardiotwin-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("apw.csv");
    let mut text = String::from("p_mmhg\n");
    for i in 0..3000 {
        let v = if i == 1500 {
            f32::NAN
        } else {
            80.0 + 20.0 * (i as f32 * 0.03).sin()
        };
        text.push_str(&format!("{v}\n"));
    }
    std::fs::write(&path, text).unwrap();
    let arg = format!("{}@250", path.display());
    let out = cardiotwin(&["preprocess", "--signal", "apw", "--input", &arg]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("sample 1500 is not a finite number"), "{err}");
    // Without a rate the command says how to give one.
    let out = cardiotwin(&[
        "preprocess",
        "--signal",
        "apw",
        "--input",
        path.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("FILE@HZ"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 3000-sample APW-like test signal.
fn apw_counts() -> Vec<i16> {
    (0..3000)
        .map(|i| (800.0 + 200.0 * (i as f32 * 0.03).sin()) as i16)
        .collect()
}

#[test]
fn an_int16_npy_preprocesses_like_the_same_csv() {
    // Before: preprocess refused .npy ("use .csv, .txt or .f32") while infer read it.
    let dir = std::env::temp_dir().join(format!("cardiotwin-npy-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let counts = apw_counts();
    let dict = format!(
        "{{'descr': '<i2', 'fortran_order': False, 'shape': ({},), }}\n",
        counts.len()
    );
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    npy.extend_from_slice(dict.as_bytes());
    npy.extend(counts.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(dir.join("apw.npy"), &npy).unwrap();
    let csv: String = counts.iter().map(|v| format!("{v}\n")).collect();
    std::fs::write(dir.join("apw.csv"), csv).unwrap();
    let digest = |name: &str| {
        let arg = format!("{}@250", dir.join(name).display());
        let o = cardiotwin(&["preprocess", "--signal", "apw", "--input", &arg, "--json"]);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        j[0]["digest_f32"].as_str().unwrap().to_string()
    };
    assert_eq!(digest("apw.npy"), digest("apw.csv"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn out_at_a_directory_is_refused_first_and_leaves_nothing_behind() {
    // Before: the window was computed, then `OUT.csv.tmp` was left beside the folder.
    let root = std::env::temp_dir().join(format!("cardiotwin-out-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let target = root.join("existing");
    std::fs::create_dir_all(&target).unwrap();
    let o = cardiotwin(&["preprocess", "--demo", "--out", target.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("is a directory"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left, vec![std::ffi::OsString::from("existing")]);
    assert_eq!(std::fs::read_dir(&target).unwrap().count(), 0);
    // A file path works and leaves only the file.
    let file = root.join("window.csv");
    let o = cardiotwin(&["preprocess", "--demo", "--out", file.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_dir(&root).unwrap().count(), 2);
    let _ = std::fs::remove_dir_all(&root);
}
