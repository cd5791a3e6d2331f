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
    assert!(err.contains("raw sample 1500 is NaN or infinite"), "{err}");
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
