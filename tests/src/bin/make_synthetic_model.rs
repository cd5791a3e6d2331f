//! Writes the synthetic test model `tests/fixtures/synthetic.ctm`: the `device`
//! preset's shapes (3 signals, `docs/design.md` CNN, context 48, 5 × MADE [64, 64], 13
//! biomarkers) with seeded random weights, quantised by the firmware's own
//! `export::quantize`. `--check` only verifies that the file is up to date.
//!
//! Usage: `cargo run -p cardiotwin-tests --bin make-synthetic-model [-- --check] [--out PATH]`

use anyhow::{Context, Result, bail};
use cardiotwin_tests::fixtures::{SYNTHETIC_PATH, synthetic_device_model};
use cardiotwin_tests::qemu::workspace_root;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let check = args.iter().any(|a| a == "--check");
    let out = args
        .iter()
        .position(|a| a == "--out")
        .and_then(|i| args.get(i + 1))
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(SYNTHETIC_PATH));
    let bytes = synthetic_device_model()?;
    if check {
        let have = std::fs::read(&out).with_context(|| format!("cannot read {}", out.display()))?;
        if have != bytes {
            bail!(
                "{} is out of date: run `cargo run -p cardiotwin-tests --bin make-synthetic-model`",
                out.display()
            );
        }
        println!(
            "synthetic model up to date: {} ({} bytes)",
            out.display(),
            bytes.len()
        );
        return Ok(());
    }
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    std::fs::write(&out, &bytes).with_context(|| format!("cannot write {}", out.display()))?;
    println!("wrote {} ({} bytes)", out.display(), bytes.len());
    Ok(())
}
