//! Firmware on the emulated Cortex-M4F (QEMU mps2-an386): the golden vectors match the
//! host bit for bit, a sabotaged vector fails the run, the demo prints its JSON line
//! with a reproducible instruction count and the digests the host computes.

use cardiotwin_firmware::demo;
use cardiotwin_shared::digest::{digest_f32, digest_i8};
use cardiotwin_shared::golden::{CASE_HEADER_LEN, CaseHeader, FILE_HEADER_LEN};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{SignalKind, WINDOW_LEN};
use cardiotwin_tests::qemu::{QemuRunner, board_binaries, elf_size, workspace_root};

const GOLDEN: &str = "shared/golden/preprocess.ctgv";

fn golden_case_count() -> u32 {
    let bytes = std::fs::read(workspace_root().join(GOLDEN)).expect("golden file");
    u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]])
}

#[test]
fn golden_vectors_match_the_host_bit_for_bit_on_cortex_m4() {
    let bins = board_binaries().unwrap();
    let out = QemuRunner::default()
        .run(&bins.join("qemu-golden"), &[GOLDEN])
        .unwrap();
    assert!(
        out.success(),
        "qemu-golden failed ({:?}):\n{}\n{}",
        out.code,
        out.stdout,
        out.stderr
    );
    let j = out.json_line().unwrap();
    let cases = golden_case_count();
    assert_eq!(j["cases"], cases);
    assert_eq!(j["passed"], cases);
    assert_eq!(out.stdout.matches(" ok: ").count() as u32, cases);
    println!(
        "golden cases passed on QEMU Cortex-M4F: {cases}/{cases}; peak stack {} B",
        j["stack_peak_bytes"]
    );
}

#[test]
fn a_sabotaged_golden_vector_makes_the_qemu_run_fail() {
    let bins = board_binaries().unwrap();
    let mut bytes = std::fs::read(workspace_root().join(GOLDEN)).unwrap();
    let mut hb = [0u8; CASE_HEADER_LEN];
    hb.copy_from_slice(&bytes[FILE_HEADER_LEN..FILE_HEADER_LEN + CASE_HEADER_LEN]);
    let h = CaseHeader::parse(&hb);
    // Flip one bit of the first case's expected f32 digest.
    bytes[FILE_HEADER_LEN + CASE_HEADER_LEN + 4 * h.n_raw as usize + 4] ^= 0x10;
    let dir = std::env::temp_dir().join(format!("cardiotwin-sabotage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("sabotaged.ctgv");
    std::fs::write(&path, &bytes).unwrap();
    let runner = QemuRunner {
        cwd: dir.clone(),
        ..QemuRunner::default()
    };
    let out = runner
        .run(&bins.join("qemu-golden"), &["sabotaged.ctgv"])
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.timed_out);
    assert_eq!(
        out.code,
        Some(1),
        "a wrong golden vector must fail the run:\n{}",
        out.stdout
    );
    assert!(
        out.stdout.contains(&format!("case {} FAIL", h.name_str())),
        "{}",
        out.stdout
    );
    assert_eq!(out.json_line().unwrap()["passed"], golden_case_count() - 1);
}

fn host_demo_digests(kind: SignalKind) -> (String, String, u64) {
    let (cfg, quant) = demo::config(kind).unwrap();
    let raw: Vec<f32> = (0..demo::SAMPLES).map(|i| demo::sample(kind, i)).collect();
    let mut w = vec![0.0f32; WINDOW_LEN];
    Preprocessor::new(demo::RATE_HZ, &cfg)
        .unwrap()
        .window(&raw, 0, &mut w)
        .unwrap();
    let mut q = vec![0i8; WINDOW_LEN];
    let r = quant.quantize(&w, &mut q);
    (
        format!("{:016x}", digest_f32(&w)),
        format!("{:016x}", digest_i8(&q)),
        u64::from(r.saturated),
    )
}

#[test]
fn demo_prints_json_with_a_reproducible_instruction_count() {
    let bins = board_binaries().unwrap();
    let elf = bins.join("qemu-demo");
    let runner = QemuRunner::default();
    let a = runner.run(&elf, &[]).unwrap();
    let b = runner.run(&elf, &[]).unwrap();
    assert!(a.success() && b.success(), "{}\n{}", a.stdout, a.stderr);
    let (ja, jb) = (a.json_line().unwrap(), b.json_line().unwrap());
    let total = ja["instructions_total"].as_u64().unwrap();
    assert!(total > 1_000_000, "implausible instruction count {total}");
    assert_eq!(
        total,
        jb["instructions_total"].as_u64().unwrap(),
        "instruction count changed between runs"
    );
    // The SysTick ratio is right: a loop of known length counts exactly.
    assert_eq!(
        ja["calibration"]["counted"],
        ja["calibration"]["loop_instructions"]
    );
    for (k, kind) in SignalKind::ALL.into_iter().enumerate() {
        let s = &ja["signals"][k];
        assert_eq!(s["signal"], kind.name());
        let (f, q, sat) = host_demo_digests(kind);
        assert_eq!(
            s["digest_f32"],
            f.as_str(),
            "{}: board window differs from host",
            kind.name()
        );
        assert_eq!(
            s["digest_i8"],
            q.as_str(),
            "{}: board int8 window differs from host",
            kind.name()
        );
        assert_eq!(s["saturated"], sat);
    }
    let (text, data, bss) = elf_size(&elf).unwrap();
    let stack = ja["stack_peak_bytes"].as_u64().unwrap();
    assert!(text + data <= 1024 * 1024 && data + bss + stack <= 256 * 1024);
    println!(
        "qemu-demo: {total} guest instructions; flash {} B, static RAM {} B, peak stack {stack} B",
        text + data,
        data + bss
    );
}
