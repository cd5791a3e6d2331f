//! `cardiotwin train --shard K/M`: the parts of a job array, run at once into one run
//! directory, leave it as one `cardiotwin train` of the whole run does (the same
//! run-level files, models, losses and metrics; timings aside).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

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
max_epochs = 2
theta_noise = 0.05
"#;

const COMBOS: [&str; 3] = ["ppg", "bcg", "apw+bcg"];

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "cardiotwin-npe-shard-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn train(dataset: &Path, cfg: &Path, out: &Path, shard: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cardiotwin"));
    c.args(["train", "--dataset"])
        .arg(dataset)
        .args(["--combos", &COMBOS.join(","), "--seeds", "2", "--config"])
        .arg(cfg)
        .args(["--quiet", "--jobs", "1", "--shard", shard, "--out"])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    c
}

fn wait_ok(child: Child, what: &str) {
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A JSON text with its wall-clock fields' values blanked.
fn untimed(text: &str) -> String {
    text.lines()
        .map(|l| match l.split_once(": ") {
            Some((k, _)) if k.trim().starts_with("\"seconds") => format!("{k}: ?"),
            _ => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// `train_log.csv` without its `seconds` column (the last).
fn losses(p: &Path) -> String {
    read(p)
        .lines()
        .map(|l| l.rsplit_once(',').map(|(a, _)| a).unwrap_or(l))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn array_parts_at_once_equal_one_run() {
    let dir = tmp("parts");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let ds = dir.join("toy");
    let st = Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args([
            "dataset", "generate", "--preset", "toy", "--n", "300", "--seed", "4", "--out",
        ])
        .arg(&ds)
        .output()
        .expect("run cardiotwin");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");

    let (one, parts) = (dir.join("one"), dir.join("parts"));
    wait_ok(
        train(&ds, &cfg, &one, "0/1").spawn().expect("spawn"),
        "one run",
    );
    // Six models in four parts, all started together: parts 0 and 1 train two models,
    // 2 and 3 one, and all four write the run-level files at once.
    let children: Vec<Child> = (0..4)
        .map(|k| {
            train(&ds, &cfg, &parts, &format!("{k}/4"))
                .spawn()
                .expect("spawn")
        })
        .collect();
    for (k, c) in children.into_iter().enumerate() {
        wait_ok(c, &format!("part {k}/4"));
    }

    for f in ["run.json", "split.json", "config.toml"] {
        assert_eq!(read(&one.join(f)), read(&parts.join(f)), "{f}");
    }
    assert_eq!(
        untimed(&read(&one.join("metrics.json"))),
        untimed(&read(&parts.join("metrics.json"))),
        "metrics.json"
    );
    for combo in COMBOS {
        for k in 0..2 {
            let (a, b) = (
                one.join(combo).join(format!("seed{k}")),
                parts.join(combo).join(format!("seed{k}")),
            );
            assert_eq!(
                losses(&a.join("train_log.csv")),
                losses(&b.join("train_log.csv")),
                "{combo} seed{k}: losses"
            );
            for f in ["metrics.json", "model.json"] {
                assert_eq!(
                    untimed(&read(&a.join(f))),
                    untimed(&read(&b.join(f))),
                    "{combo} seed{k}: {f}"
                );
            }
        }
    }
    let temporaries: Vec<_> = std::fs::read_dir(&parts)
        .expect("list")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".tmp-"))
        .collect();
    assert!(temporaries.is_empty(), "left behind: {temporaries:?}");

    // More parts than models is refused, naming the count.
    let out = train(&ds, &cfg, &dir.join("seven"), "0/7")
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("only 6 models"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
