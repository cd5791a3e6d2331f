//! Inference firmware on the emulated Cortex-M4F (QEMU mps2-an386): the board's
//! posterior samples are bit-identical to the firmware library on the host for the
//! same model, windows and seed; the budget report (flash, RAM, stack, guest
//! instructions per stage); portable and DSP kernels identical on the M4, one-pass
//! and naive MAF sampling identical with their instruction counts.

use cardiotwin_firmware::demo_infer::{self, SAMPLES, SEED};
use cardiotwin_firmware::{Scratch, load};
use cardiotwin_tests::fixtures::{demo_observation, embedded_model_path};
use cardiotwin_tests::qemu::{QemuRunner, board_binaries, elf_size, nrf52840_binary};

#[test]
fn qemu_posterior_samples_are_bit_identical_to_the_host_library() {
    let bins = board_binaries().unwrap();
    let out = QemuRunner::default()
        .run(&bins.join("qemu-infer"), &[])
        .unwrap();
    assert!(
        out.success(),
        "qemu-infer failed ({:?}):\n{}\n{}",
        out.code,
        out.stdout,
        out.stderr
    );
    let j = out.json_line().unwrap();
    let path = embedded_model_path().expect("a model to embed");
    let bytes = std::fs::read(&path).unwrap();
    let crc = u32::from_le_bytes([bytes[10], bytes[11], bytes[12], bytes[13]]);
    assert_eq!(
        j["model_crc"],
        format!("{crc:08x}").as_str(),
        "board embeds another model than {}",
        path.display()
    );
    let model = load(&bytes).unwrap();
    let (windows, scalars) = demo_observation(&model).unwrap();
    let refs: Vec<&[f32]> = windows.iter().map(|w| w.as_slice()).collect();
    let d = model.dim();
    let mut s = Box::new(Scratch::new());
    let mut th = vec![0.0f32; SAMPLES * d];
    let mut lq = vec![0.0f32; SAMPLES];
    model
        .posterior_scalars(&refs, &scalars, SAMPLES, SEED, &mut s, &mut th, &mut lq)
        .unwrap();
    // The bounds' rejections and the guard's distance are the host's too.
    assert_eq!(j["drawn"].as_u64(), Some(s.drawn() as u64), "draws made");
    match model.context_distance(&s).unwrap() {
        Some(dist) => {
            let g = &j["guard"];
            let board = g["distance"].as_f64().unwrap();
            assert!(
                (board - f64::from(dist)).abs() <= 1e-4 * (1.0 + board.abs()),
                "guard distance {board} on the board, {dist} on the host"
            );
            let threshold = model.guard().map(|g| g.threshold).unwrap();
            assert_eq!(g["outside"].as_bool(), Some(dist > threshold));
            println!(
                "qemu-infer guard: distance {dist:.2} (threshold {threshold:.2}), {} draws for {SAMPLES}",
                s.drawn()
            );
        }
        None => assert!(j["guard"].is_null()),
    }
    // The signal-quality checks and the verdict are the host's too (the board prints
    // 4 decimals).
    let mut verdict = cardiotwin_firmware::verdict::Verdict::new();
    for (i, (&kind, w)) in model.signals().iter().zip(&windows).enumerate() {
        let q = verdict.check_window(i, kind, w).unwrap();
        let b = &j["quality"][i];
        assert_eq!(b["signal"], kind.name());
        assert_eq!(
            b["flags"].as_u64(),
            Some(u64::from(q.flags.0)),
            "{} flags",
            kind.name()
        );
        for (key, x) in [("hr_bpm", q.hr_bpm), ("periodicity", q.periodicity)] {
            let board = b[key].as_f64().unwrap();
            assert!(
                (board - f64::from(x)).abs() <= 1e-4,
                "{} {key}: {board} on the board, {x} on the host",
                kind.name()
            );
        }
    }
    let threshold = model.guard().map(|g| g.threshold);
    verdict.set_guard(model.context_distance(&s).unwrap(), threshold);
    assert_eq!(j["hr_agreement"].as_bool(), Some(verdict.hr_agreement()));
    let expected = if verdict.suspect() { "suspect" } else { "ok" };
    assert_eq!(j["verdict"], expected, "verdict");
    println!("qemu-infer verdict: {expected}, quality {}", j["quality"]);
    let digest = format!("{:016x}", demo_infer::digest(&th, &lq));
    assert_eq!(
        j["digest"],
        digest.as_str(),
        "board samples differ from the host's"
    );
    let sums = cardiotwin_firmware::summarize(&th, &lq, SAMPLES, d).unwrap();
    for (k, sm) in sums.iter().enumerate() {
        let b = &j["summaries"][k];
        assert_eq!(b["name"], model.biomarker(k).0);
        let med = b["median"].as_f64().unwrap();
        assert!(
            (med - f64::from(sm.median)).abs() <= 1e-4 * (1.0 + med.abs()),
            "{}: median {med} vs {}",
            k,
            sm.median
        );
    }
    println!(
        "qemu-infer parity: {SAMPLES} samples × {d} biomarkers bit-identical to the host (digest {digest}, model {})",
        path.display()
    );
}

/// The device budgets (issue 8) and what this firmware is held to. Where a budget is
/// not met yet, the limit is the measured value plus a small margin, so a regression
/// fails CI; tighten each to the budget once it is met.
const FLASH_BUDGET: u64 = 256 * 1024;
const RAM_BUDGET: u64 = 64 * 1024;
const INSTRUCTION_BUDGET: u64 = 20_000_000;
/// Held limits, all three budgets met and held at the budget. Measured on
/// models/device.ctm (format v4: conditioning, bounds, guard; trained through the
/// measurement model) and the int8 demo record at the prior's centre, with the
/// signal-quality checks on the board (profile `firmware`): nRF52840 image 260,112 B,
/// RAM 49,168 B static + 8,096 B stack = 57,264 B, 19,708,000 instructions (preprocess
/// 3.00 M, quality 0.72 M, CNN and guard 6.61 M, flow 9.00 M for 256 draws, all inside
/// the bounds, summaries 0.38 M). Before the checks (profile `release`, int16 record):
/// 261,296 B, 55,976 B, 19,407,080; before format 4: 253,716 B, 55,664 B, 19,018,320.
const FLASH_HELD: u64 = FLASH_BUDGET;
const RAM_HELD: u64 = RAM_BUDGET;
const INSTRUCTIONS_HELD: u64 = INSTRUCTION_BUDGET;

#[test]
fn qemu_infer_budget_report() {
    let bins = board_binaries().unwrap();
    let elf = bins.join("qemu-infer");
    let out = QemuRunner::default().run(&elf, &[]).unwrap();
    assert!(out.success(), "{}\n{}", out.stdout, out.stderr);
    let j = out.json_line().unwrap();
    let ins = &j["instructions"];
    let total = ins["total"].as_u64().unwrap();
    let (text, data, bss) = elf_size(&elf).unwrap();
    let stack = j["stack_peak_bytes"].as_u64().unwrap();
    let (qemu_flash, ram) = (text + data, data + bss + stack);
    let nrf = nrf52840_binary().unwrap();
    let (nt, nd, nb) = elf_size(nrf).unwrap();
    let flash = nt + nd;
    let met = |ok: bool| if ok { "met" } else { "OVER" };
    println!(
        "qemu-infer budget: flash (nRF52840 image) {flash} B (≤ {FLASH_BUDGET} {}; QEMU image {qemu_flash} B), \
         static RAM + peak stack {ram} B = {} + {stack} (≤ {RAM_BUDGET} {}; nRF static {}), \
         guest instructions: preprocess {} quality {} cnn {} flow {} summaries {} total {total} (≤ {INSTRUCTION_BUDGET} {}); load {}",
        met(flash <= FLASH_BUDGET),
        data + bss,
        met(ram <= RAM_BUDGET),
        nd + nb,
        ins["preprocess"],
        ins["quality"],
        ins["cnn"],
        ins["flow"],
        ins["summaries"],
        met(total <= INSTRUCTION_BUDGET),
        ins["load"]
    );
    // The wearable's hard limits (nRF52840).
    assert!(
        flash <= 1024 * 1024 && ram <= 256 * 1024,
        "flash {flash} B, RAM {ram} B"
    );
    assert!(
        flash <= FLASH_BUDGET.max(FLASH_HELD),
        "nRF52840 image {flash} B over the held limit {FLASH_HELD} B"
    );
    assert!(
        ram <= RAM_BUDGET.max(RAM_HELD),
        "static RAM + peak stack {ram} B over the held limit {RAM_HELD} B"
    );
    assert!(
        total <= INSTRUCTION_BUDGET.max(INSTRUCTIONS_HELD),
        "{total} guest instructions over the held limit {INSTRUCTIONS_HELD}"
    );
}

#[test]
fn qemu_kernels_portable_and_dsp_agree_and_one_pass_equals_naive() {
    let bins = board_binaries().unwrap();
    let out = QemuRunner::default()
        .run(&bins.join("qemu-kernels"), &[])
        .unwrap();
    assert!(
        out.success(),
        "qemu-kernels failed ({:?}):\n{}\n{}",
        out.code,
        out.stdout,
        out.stderr
    );
    let j = out.json_line().unwrap();
    assert_eq!(j["identical"], true);
    assert_eq!(j["sampling"]["bit_identical"], true);
    let one = j["sampling"]["one_pass_instructions_per_sample"]
        .as_u64()
        .unwrap();
    let naive = j["sampling"]["naive_instructions_per_sample"]
        .as_u64()
        .unwrap();
    let mpk = |name: &str| j[name]["dsp_macs_per_kilo_instruction"].as_u64().unwrap();
    // Floors, MACs per 1000 DSP instructions, a little under the measured figures
    // (codegen shifts move them by ~1 %): 40→40 s2 and 40→20 s1 meet the budget of
    // 1000 (1 MAC per instruction; measured 1,183 and 1,033); 20→10 s1 (c_out = 10:
    // 3 padded groups of 4 and per-position call overhead, measured 591) and the first
    // layer 1→40 s2 (c_in = 1: 3 MACs per output against ~8.5 instructions of
    // accumulate, requantise and store, measured 308) are below it: see
    // firmware/README.md for why and what reaching it would take.
    for (name, floor) in [
        ("conv_40x40_s2", 1000),
        ("conv_40x20_s1", 1000),
        ("conv_20x10_s1", 570),
        ("conv_1x40_s2", 295),
    ] {
        let m = mpk(name);
        assert!(
            m >= floor,
            "{name}: {m} MACs per 1000 DSP instructions (floor {floor})"
        );
    }
    assert!(
        one * 4 < naive,
        "one-pass {one} vs naive {naive} instructions per sample"
    );
    let row = |name: &str| {
        format!(
            "{name}: {} MACs in {} DSP / {} portable instructions ({} per 1000)",
            j[name]["macs"],
            j[name]["dsp_instructions"],
            j[name]["portable_instructions"],
            j[name]["dsp_macs_per_kilo_instruction"]
        )
    };
    println!(
        "qemu-kernels: {} cases identical (portable vs SMLAD); {}; {}; {}; {}; \
         sampling per draw: one-pass {one}, naive {naive} instructions (bit-identical)",
        j["cases"],
        row("conv_40x40_s2"),
        row("conv_40x20_s1"),
        row("conv_20x10_s1"),
        row("conv_1x40_s2"),
    );
}
