//! The NPE data pipeline: deterministic split with failures excluded and counted,
//! and training windows bit-identical to `Preprocessor::window`.

use cardiotwin::dataset::manifest::Manifest;
use cardiotwin::dataset::store::read_array;
use cardiotwin::npe::config::DataConfig;
use cardiotwin::npe::data::{Split, channel_index, device_config, fit_affine, load_records};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{SignalKind, WINDOW_LEN};
use std::path::PathBuf;
use std::process::Command;

fn dataset(n: u64, seed: u64) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "cardiotwin-npe-data-{}-{n}-{seed}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let st = Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args([
            "dataset",
            "generate",
            "--preset",
            "toy",
            "--n",
            &n.to_string(),
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("run cardiotwin");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    dir
}

#[test]
fn split_is_deterministic_disjoint_and_excludes_failures() {
    let dir = dataset(1200, 1);
    let cfg = DataConfig::default();
    let a = Split::make(&dir, &cfg).expect("split");
    let b = Split::make(&dir, &cfg).expect("split");
    assert_eq!(a, b);
    let other = Split::make(
        &dir,
        &DataConfig {
            split_seed: 9,
            ..cfg.clone()
        },
    )
    .expect("split");
    assert_ne!(a.test, other.test);
    let m = Manifest::read(&dir).expect("read").expect("manifest");
    let (done, ok, by_kind) = m.counts();
    let failed = done - ok;
    assert_eq!(by_kind.values().sum::<u64>(), failed);
    let excluded: u64 = a.failed.values().flat_map(|k| k.values()).sum();
    assert_eq!(
        excluded, failed,
        "every failed simulation is excluded and counted"
    );
    assert!(
        failed > 0,
        "the toy prior region should produce failures at n = 1200"
    );
    let total = a.train.len() + a.val.len() + a.test.len();
    assert_eq!(total as u64 + excluded, m.n);
    let mut all: Vec<u64> = a
        .train
        .iter()
        .chain(&a.val)
        .chain(&a.test)
        .copied()
        .collect();
    all.sort_unstable();
    all.dedup();
    assert_eq!(all.len(), total, "subsets are disjoint");
    assert!((a.test.len() as f64 - 120.0).abs() <= 5.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn windows_equal_preprocessor_window_bit_for_bit() {
    let dir = dataset(24, 3);
    let m = Manifest::read(&dir).expect("read").expect("manifest");
    let split = Split::make(&dir, &DataConfig::default()).expect("split");
    let wanted: Vec<u64> = split.train.iter().take(5).copied().collect();
    let kinds = SignalKind::ALL.to_vec();
    let rec = load_records(&dir, &wanted, &kinds).expect("load");
    assert_eq!(rec.len(), wanted.len());
    assert!(rec.rejected.is_empty());
    let rows: Vec<usize> = (0..rec.len()).collect();
    let shard = &m.shards[0];
    let sig = read_array(&dir, shard, "signals").expect("signals");
    let (nc, ns) = (m.channels.len(), m.signal_samples);
    let raw_f32: Vec<f32> = sig
        .data
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    for (slot, &kind) in kinds.iter().enumerate() {
        let affine = fit_affine(&rec, slot, &rows, rec.max_offset).expect("affine");
        let pre = Preprocessor::new(m.signal_rate_hz, &device_config(kind, affine)).expect("pre");
        assert_eq!(pre.max_offset(ns as u64, WINDOW_LEN), Some(rec.max_offset));
        for (row, &idx) in rec.index.iter().enumerate() {
            let r = (idx - shard.first) as usize;
            let c = channel_index(kind);
            let raw = &raw_f32[(r * nc + c) * ns..(r * nc + c + 1) * ns];
            for offset in [0, 1, 2, 57, 128, rec.max_offset - 1, rec.max_offset] {
                let mut want = vec![0.0f32; WINDOW_LEN];
                pre.window(raw, offset, &mut want).expect("window");
                let mut got = vec![0.0f32; WINDOW_LEN];
                rec.window(slot, row, offset, affine, &mut got)
                    .expect("window");
                let same = want
                    .iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(
                    same,
                    "{} record {idx} offset {offset}: windows differ",
                    kind.name()
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
