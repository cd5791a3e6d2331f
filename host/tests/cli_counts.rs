//! Fuzz-style test of every command-line count, rate and duration (issue #24): each
//! argument gets the values a careless script or a hostile user passes (negative,
//! 2³², 2⁶⁴ − 1, 2⁶⁴, 1e400, NaN, ±inf, empty, words, hex, and just past its own
//! limits). Every one must be refused at once — exit 1 or 2, a message that names
//! the argument, no panic, no abort, no hang. Before #24 this found a hang
//! (`--jobs 4294967295`), out-of-memory aborts (`--seeds`, `--samples`,
//! `--fidelity-seeds` at 2³²) and panics (`--log-every inf`, 2⁶⁴ − 1 draws).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Values no count, rate or duration accepts.
const HOSTILE: [&str; 11] = [
    "-1",
    "4294967296",
    "18446744073709551615",
    "18446744073709551616",
    "1e400",
    "NaN",
    "inf",
    "-inf",
    "",
    "abc",
    "0x10",
];

/// Longest a refusal may take (they are instant; a hang is a failure, not a timeout).
const LIMIT: Duration = Duration::from_secs(30);

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("cardiotwin-counts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch directory");
    d
}

/// Runs `args`, killing it after [`LIMIT`]: (exit code, stderr), `None` if it hung.
fn run(args: &[String]) -> Option<(Option<i32>, String)> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cardiotwin"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run cardiotwin");
    let started = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            let mut err = String::new();
            use std::io::Read;
            let _ = child.stderr.take().map(|mut e| e.read_to_string(&mut err));
            return Some((status.code(), err));
        }
        if started.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// One argument under test: the command line with `{}` where the value goes, the
/// values past its own limits (beside [`HOSTILE`]), hostile values that are in fact
/// valid for it, and what the refusal must mention.
struct Case {
    line: String,
    extra: &'static [&'static str],
    valid: &'static [&'static str],
    says: &'static str,
}

fn case(line: String, extra: &'static [&'static str], says: &'static str) -> Case {
    Case {
        line,
        extra,
        valid: &[],
        says,
    }
}

/// A 12 s, 250 Hz pulse-like recording every signal can be given.
fn recording(dir: &Path) -> String {
    let path = dir.join("pulse.csv");
    let text: String = (0..3000)
        .map(|i| {
            let t = i as f64 / 250.0;
            format!(
                "{}\n",
                80.0 + 20.0 * (2.0 * std::f64::consts::PI * 1.2 * t).sin()
            )
        })
        .collect();
    std::fs::write(&path, text).expect("write recording");
    path.display().to_string()
}

#[test]
fn every_count_and_rate_argument_refuses_hostile_values_at_once() {
    let dir = scratch();
    let rec = recording(&dir);
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/device.ctm");
    let out = dir.join("out").display().to_string();
    let infer = |tail: &str| {
        format!("infer --model {model} --ppg {rec}@250 --apw {rec}@250 --bcg {rec}@250 {tail}")
    };
    let infer_rate =
        |tail: &str| format!("infer --model {model} --ppg {rec} --apw {rec} --bcg {rec} {tail}");
    let pre = |tail: &str| format!("preprocess --signal apw {tail}");
    let gen_ = |tail: &str| format!("dataset generate --preset toy --n 3 --out {out} {tail}");
    let missing = dir.join("no-such-run").display().to_string();
    const RATES: &[&str] = &["0", "1", "24", "2001", "4294967295"];
    let cases = vec![
        case(
            infer("--samples={}"),
            &["0", "1048577", "4294967295"],
            "--samples",
        ),
        case(infer_rate("--rate={}"), RATES, "rate"),
        case(
            format!("infer --model {model} --ppg={rec}@{{}} --apw {rec}@250 --bcg {rec}@250"),
            RATES,
            "rate",
        ),
        case(infer("--offset={}"), &["100000", "4294967295"], "offset"),
        case(pre(&format!("--input={rec}@{{}}")), RATES, "rate"),
        case(pre(&format!("--input={rec} --rate={{}}")), RATES, "rate"),
        case(
            pre(&format!("--input={rec}@250 --offset={{}}")),
            &["100000"],
            "offset",
        ),
        Case {
            line: pre(&format!("--input={rec}@250 --quant-scale={{}}")),
            extra: &["0"],
            // Scales this large are finite: a valid, if useless, quantiser.
            valid: &["4294967296", "18446744073709551615", "18446744073709551616"],
            says: "scale",
        },
        case(
            gen_("--n={}").replace("--n 3 ", ""),
            &["0", "100000001"],
            "--n",
        ),
        case(gen_("--jobs={}"), &["0", "1025"], "--jobs"),
        case(
            gen_("--log-every={}"),
            &["0", "86401", "1e308"],
            "--log-every",
        ),
        Case {
            line: gen_("--shard-size={}"),
            extra: &["0"],
            // One shard larger than the dataset is a valid layout.
            valid: &["4294967296", "18446744073709551615"],
            says: "--shard-size",
        },
        case(
            gen_("--shard={}"),
            &[
                "0/0",
                "1/1",
                "4294967296/1",
                "-1/2",
                "1/-2",
                "a/b",
                "1",
                "/",
            ],
            "--shard",
        ),
        case(
            format!("train --dataset {missing} --out {out} --seeds={{}}"),
            &["0", "1001"],
            "--seeds",
        ),
        case(
            format!("train --dataset {missing} --out {out} --jobs={{}}"),
            &["0", "1025"],
            "--jobs",
        ),
        case(
            format!("evaluate --run {missing} --out {out} --samples={{}}"),
            &["0", "1", "1048577"],
            "--samples",
        ),
        case(
            format!("export-model --run {missing} --combo ppg --out {out}.ctm --samples={{}}"),
            &["0", "1", "1048577"],
            "--samples",
        ),
        case(
            format!(
                "export-model --run {missing} --combo ppg --out {out}.ctm --fidelity-seeds={{}}"
            ),
            &["0", "1001"],
            "--fidelity-seeds",
        ),
        case(
            format!(
                "export-model --run {missing} --combo ppg --out {out}.ctm --context-balance={{}}"
            ),
            &["1.5", "-0.1"],
            "--context-balance",
        ),
        case(
            format!("reproduce --out {out} --n={{}}"),
            &["0", "9", "100000001"],
            "--n",
        ),
        case(
            format!("reproduce --out {out} --seeds={{}}"),
            &["0", "1001"],
            "--seeds",
        ),
        case(
            format!("reproduce --out {out} --samples={{}}"),
            &["0", "1", "1048577"],
            "--samples",
        ),
        case(
            format!("reproduce --out {out} --jobs={{}}"),
            &["0", "1025"],
            "--jobs",
        ),
        // An epoch count is a cap under early stopping: any positive one is valid.
        Case {
            line: format!("reproduce --out {out} --epochs={{}}"),
            extra: &["0"],
            valid: &["4294967296", "18446744073709551615"],
            says: "--epochs",
        },
        Case {
            line: format!("reproduce --out {out} --device-epochs={{}}"),
            extra: &["0"],
            valid: &["4294967296", "18446744073709551615"],
            says: "--device-epochs",
        },
        case(
            "bench robustness --no-corners --samples={}".into(),
            &["1000001"],
            "--samples",
        ),
        case(
            "bench robustness --no-corners --samples 0 --pairs={}".into(),
            &["1000001"],
            "--pairs",
        ),
        case(
            "bench robustness --no-corners --samples 0 --first={}".into(),
            &["1000001"],
            "--first",
        ),
        case(
            "bench robustness --no-corners --samples 0 --jobs={}".into(),
            &["0", "1025"],
            "--jobs",
        ),
        case(
            "bench closed-loop --samples={}".into(),
            &["1000001"],
            "--samples",
        ),
        case(
            "bench closed-loop --samples 0 --jobs={}".into(),
            &["0", "1025"],
            "--jobs",
        ),
    ];
    let mut failures = Vec::new();
    let mut tried = 0;
    for c in &cases {
        for v in HOSTILE
            .iter()
            .chain(c.extra)
            .filter(|v| !c.valid.contains(v))
        {
            let line = c.line.replace("{}", v);
            // Split on spaces, keeping an empty value (`--flag=`) as it is.
            let args: Vec<String> = line.split(' ').map(str::to_string).collect();
            tried += 1;
            match run(&args) {
                None => failures.push(format!("hung: {line}")),
                Some((code, err)) => {
                    if !matches!(code, Some(1) | Some(2)) || err.contains("panicked") {
                        failures.push(format!("exit {code:?}: {line}\n  {}", err.trim()));
                    } else if !err.contains(c.says) {
                        failures.push(format!(
                            "refused without naming '{}': {line}\n  {}",
                            c.says,
                            err.trim()
                        ));
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        failures.is_empty(),
        "{} of {tried} hostile arguments were not refused cleanly:\n{}",
        failures.len(),
        failures.join("\n")
    );
    eprintln!("{tried} hostile count/rate arguments refused cleanly");
}
