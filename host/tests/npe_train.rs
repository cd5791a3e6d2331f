//! NPE training end to end on a small toy dataset: reproducibility, resumption, the
//! `cardiotwin train` run directory, and the posterior API on the trained models.
#![allow(clippy::needless_range_loop)]

use cardiotwin::npe::config::{Combo, NpeConfig};
use cardiotwin::npe::data::{Split, load_records};
use cardiotwin::npe::posterior::{MapOptions, Posterior};
use cardiotwin::npe::train::{TrainData, TrainOptions, train_model};
use cardiotwin_shared::SignalKind;
use std::path::{Path, PathBuf};
use std::process::Command;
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
max_epochs = 3
theta_noise = 0.05
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "cardiotwin-npe-train-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn toy() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tmp("toy300");
        let st = Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
            .args([
                "dataset", "generate", "--preset", "toy", "--n", "300", "--seed", "2", "--out",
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
    })
}

fn tiny() -> NpeConfig {
    toml::from_str(TINY).expect("tiny config")
}

fn data(cfg: &NpeConfig) -> TrainData {
    let split = Split::make(toy(), &cfg.data).expect("split");
    TrainData::prepare(toy(), &split, &SignalKind::ALL, cfg).expect("prepare")
}

fn quiet(stop_after: Option<usize>) -> TrainOptions {
    TrainOptions {
        max_epochs: None,
        progress: false,
        stop_after,
        bars: None,
    }
}

fn history(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("train_log.csv"))
        .expect("log")
        .lines()
        .map(|l| l.rsplit_once(',').map(|(a, _)| a).unwrap_or(l).to_string()) // drop seconds
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn same_seed_same_losses_and_resume_equals_uninterrupted() {
    let cfg = tiny();
    let data = data(&cfg);
    let combo = Combo::parse("ppg+bcg").expect("combo");
    let (a, b, c, r) = (tmp("rep-a"), tmp("rep-b"), tmp("rep-c"), tmp("rep-r"));
    let oa = train_model(&data, &combo, &cfg, 7, &a, &quiet(None)).expect("train a");
    let ob = train_model(&data, &combo, &cfg, 7, &b, &quiet(None)).expect("train b");
    assert_eq!(
        history(&a),
        history(&b),
        "same seed must give the same loss history"
    );
    assert_eq!(oa.best_val_loss.to_bits(), ob.best_val_loss.to_bits());
    train_model(&data, &combo, &cfg, 8, &c, &quiet(None)).expect("train c");
    assert_ne!(
        history(&a),
        history(&c),
        "another seed gives another history"
    );
    // Interrupted after one epoch, then resumed from the checkpoint.
    assert!(train_model(&data, &combo, &cfg, 7, &r, &quiet(Some(1))).is_err());
    assert!(r.join("checkpoint").join("state.json").is_file());
    let or = train_model(&data, &combo, &cfg, 7, &r, &quiet(None)).expect("resume");
    assert_eq!(
        history(&a),
        history(&r),
        "resumed training must equal the uninterrupted one"
    );
    assert_eq!(oa.best_val_loss.to_bits(), or.best_val_loss.to_bits());
    assert!(!r.join("checkpoint").exists());
    // A finished model is not reused under another configuration.
    let mut longer = cfg.clone();
    longer.train.max_epochs += 1;
    let e = format!(
        "{:#}",
        train_model(&data, &combo, &longer, 7, &r, &quiet(None)).expect_err("refused")
    );
    assert!(e.contains("another configuration"), "{e}");
    // The biomarker jitter changes training (and only training).
    let mut clean = cfg.clone();
    clean.train.theta_noise = 0.0;
    let n = tmp("rep-n");
    train_model(&data, &combo, &clean, 7, &n, &quiet(None)).expect("train clean");
    assert_ne!(history(&a), history(&n), "theta_noise must change training");
    for d in [a, b, c, r, n] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn train_command_writes_the_run_directory_and_posterior_works() {
    let run = tmp("run");
    let cfg_path = tmp("tiny.toml");
    std::fs::write(&cfg_path, TINY).expect("write config");
    let args = |out: &Path| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_cardiotwin"));
        c.args(["train", "--dataset"])
            .arg(toy())
            .args(["--combos", "ppg,apw+bcg", "--config"])
            .arg(&cfg_path)
            .args(["--max-epochs", "3", "--quiet", "--out"])
            .arg(out);
        c
    };
    let st = args(&run).output().expect("run train");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    for f in ["run.json", "split.json", "metrics.json", "config.toml"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    for combo in ["ppg", "apw+bcg"] {
        let d = run.join(combo).join("seed0");
        for f in [
            "model.bpk",
            "model.json",
            "metrics.json",
            "config.toml",
            "train_log.csv",
            "loss.png",
        ] {
            assert!(d.join(f).is_file(), "missing {combo}/seed0/{f}");
        }
        assert!(!d.join("checkpoint").exists());
        assert_eq!(
            std::fs::read_to_string(d.join("train_log.csv"))
                .expect("log")
                .lines()
                .count(),
            4
        );
    }
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).expect("metrics"))
            .expect("json");
    assert!(metrics["apw+bcg"]["seed0"]["best_val_loss"].is_number());
    // Rerunning keeps finished models.
    let before = std::fs::read(run.join("ppg").join("seed0").join("model.bpk")).expect("weights");
    let st = args(&run).output().expect("rerun");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert_eq!(
        before,
        std::fs::read(run.join("ppg").join("seed0").join("model.bpk")).expect("weights")
    );

    // Posterior API on the held-out test set.
    let post = Posterior::load(&run.join("apw+bcg").join("seed0")).expect("load posterior");
    assert_eq!(post.combo().name(), "apw+bcg");
    assert_eq!(post.dim(), 13);
    let split = Split::read(&run.join("split.json")).expect("split");
    let kinds: Vec<SignalKind> = post
        .signal_configs()
        .expect("configs")
        .iter()
        .map(|(k, _)| *k)
        .collect();
    let test = load_records(toy(), &split.test[..4], &kinds).expect("test records");
    let obs = post
        .observations(&test, &[0, 1, 2, 3], post.meta().eval_offset)
        .expect("observations");
    let s = post.sample(&obs, 64, 3).expect("sample");
    assert_eq!((s.n_obs, s.n_samples, s.theta.len()), (4, 64, 4 * 64 * 13));
    assert_eq!(
        s,
        post.sample(&obs, 64, 3).expect("again"),
        "sampling is seeded"
    );
    // Observation i's draws do not depend on the batch it is in.
    let s1 = post.sample(&obs.select(&[1]), 64, 3).expect("one");
    let lp_s1 = post
        .log_prob(&obs.select(&[1]), &s1.of(0)[..13])
        .expect("lp");
    assert!((lp_s1[0] - s1.log_prob_of(0)[0]).abs() < 1e-2 * (1.0 + lp_s1[0].abs()));
    // log_prob at a draw equals the density returned with it.
    let firsts: Vec<f64> = (0..4).flat_map(|i| s.of(i)[..13].to_vec()).collect();
    let lp = post.log_prob(&obs, &firsts).expect("log_prob");
    for i in 0..4 {
        let want = s.log_prob_of(i)[0];
        assert!(
            (lp[i] - want).abs() < 1e-2 * (1.0 + want.abs()),
            "obs {i}: {} vs {want}",
            lp[i]
        );
    }
    // The mode is the highest-density draw; MAP refinement does not lower the density.
    let mode = s.mode();
    let lp_mode = post.log_prob(&obs, &mode).expect("lp mode");
    for i in 0..4 {
        let best = s
            .log_prob_of(i)
            .iter()
            .cloned()
            .fold(f64::NEG_INFINITY, f64::max);
        assert!((lp_mode[i] - best).abs() < 1e-2 * (1.0 + best.abs()));
    }
    let map = post
        .map_refine(
            &obs,
            &mode,
            MapOptions {
                steps: 30,
                lr: 0.01,
            },
        )
        .expect("map");
    let lp_map = post.log_prob(&obs, &map).expect("lp map");
    for i in 0..4 {
        assert!(
            lp_map[i] >= lp_mode[i] - 1e-3 * (1.0 + lp_mode[i].abs()),
            "MAP lowered obs {i}"
        );
    }
    let w = post.model().export();
    assert_eq!(w.embedding.cnns.len(), 2);
    assert_eq!(w.flow.transforms.len(), 2);
    let _ = std::fs::remove_dir_all(&run);
    let _ = std::fs::remove_file(&cfg_path);
}

#[test]
fn parallel_jobs_train_the_same_models_as_one_job() {
    let cfg_path = tmp("tiny-jobs.toml");
    std::fs::write(&cfg_path, TINY).expect("write config");
    let train = |out: &Path, jobs: &str| {
        let st = Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
            .args(["train", "--dataset"])
            .arg(toy())
            .args(["--combos", "ppg,bcg,apw+bcg", "--config"])
            .arg(&cfg_path)
            .args(["--max-epochs", "2", "--quiet", "--jobs", jobs, "--out"])
            .arg(out)
            .output()
            .expect("run train");
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
    };
    let (one, two) = (tmp("jobs1"), tmp("jobs2"));
    train(&one, "1");
    train(&two, "2");
    for combo in ["ppg", "bcg", "apw+bcg"] {
        let a = history(&one.join(combo).join("seed0"));
        let b = history(&two.join(combo).join("seed0"));
        assert_eq!(a, b, "{combo}: losses differ between --jobs 1 and --jobs 2");
    }
}
