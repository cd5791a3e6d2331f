//! Puts `memory.x` where cortex-m-rt's `link.x` finds it, and picks the model the
//! board binaries embed: `$CARDIOTWIN_MODEL` (relative to the workspace), else
//! `models/device.ctm`, else the synthetic test model `tests/fixtures/synthetic.ctm`.
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let manifest =
        PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let root = manifest
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.clone());
    let memory: &[u8] = if env::var_os("CARGO_FEATURE_BOARD_NRF52840").is_some() {
        include_bytes!("memory-nrf52840.x")
    } else {
        include_bytes!("memory.x")
    };
    fs::write(out.join("memory.x"), memory).expect("write memory.x to OUT_DIR");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=memory-nrf52840.x");

    // The DSP extension (SMLAD, SXTB16) is part of ARMv7E-M and ARMv8-M Mainline;
    // `target_feature = "dsp"` is unstable, so the target name decides.
    println!("cargo::rustc-check-cfg=cfg(cardiotwin_dsp)");
    let target = env::var("TARGET").unwrap_or_default();
    if target.starts_with("thumbv7em") || target.starts_with("thumbv8m.main") {
        println!("cargo:rustc-cfg=cardiotwin_dsp");
    }
    println!("cargo:rerun-if-env-changed=CARDIOTWIN_MODEL");
    println!("cargo:rerun-if-changed={}", root.join("models").display());
    println!(
        "cargo:rerun-if-changed={}",
        root.join("tests/fixtures").display()
    );
    let candidates: Vec<String> = match env::var("CARDIOTWIN_MODEL") {
        Ok(p) => vec![p],
        Err(_) => vec![
            "models/device.ctm".into(),
            "tests/fixtures/synthetic.ctm".into(),
        ],
    };
    let chosen = candidates.iter().find(|p| root.join(p).is_file());
    let (name, bytes) = match chosen {
        Some(p) => (p.clone(), fs::read(root.join(p)).expect("read the model")),
        // No model yet: the board binaries build and report the load error.
        None => ("none".to_string(), Vec::new()),
    };
    if let Some(p) = chosen {
        println!("cargo:rerun-if-changed={}", root.join(p).display());
    }
    fs::write(out.join("model.ctm"), bytes).expect("write model.ctm to OUT_DIR");

    // The demo record as int8 + an f32 centre and step per channel (a quarter of the
    // f32 file's flash: the image is the product's, and the product reads a sensor, not
    // a record; the demo and the host tests read it through `demo::sample` alike).
    let rec = root.join("shared/golden/demo_250hz.f32");
    println!("cargo:rerun-if-changed={}", rec.display());
    let raw = fs::read(&rec).unwrap_or_default();
    let vals: Vec<f32> = raw
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    let per = vals.len() / 3;
    let mut enc = Vec::with_capacity(vals.len() + 24);
    for ch in vals.chunks_exact(per.max(1)).take(3) {
        let (lo, hi) = ch
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let centre = 0.5 * (lo + hi);
        let step = if hi > lo { (hi - lo) / 254.0 } else { 1.0 };
        enc.extend_from_slice(&centre.to_le_bytes());
        enc.extend_from_slice(&step.to_le_bytes());
        for v in ch {
            enc.push(((v - centre) / step).round().clamp(-127.0, 127.0) as i8 as u8);
        }
    }
    fs::write(out.join("demo_250hz.i8"), enc).expect("write the demo record to OUT_DIR");
    println!("cargo:rustc-env=CARDIOTWIN_MODEL_NAME={name}");
}
