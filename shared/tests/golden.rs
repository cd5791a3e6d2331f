//! The golden vectors on the host: the same file and the same code path the
//! Cortex-M4F test binary runs (`firmware/src/bin/qemu_golden.rs`).

use cardiotwin_shared::Stream;
use cardiotwin_shared::golden::{self, CASE_HEADER_LEN, CaseHeader, EXPECTED_LEN, FILE_HEADER_LEN};

const FILE: &[u8] = include_bytes!("../golden/preprocess.ctgv");

fn run(bytes: &[u8]) -> (golden::Summary, Vec<(String, bool, u32)>) {
    let mut raw = vec![0.0f32; 20_000];
    let mut scratch = vec![0u8; 4096];
    let mut src = bytes;
    let mut cases = Vec::new();
    let summary = golden::run_file(
        &mut src,
        &mut raw,
        &mut scratch,
        &mut Stream::idle(),
        |h, r, e| {
            cases.push((h.name_str().to_string(), r.passes(e), e.status));
        },
    )
    .expect("golden file parses");
    (summary, cases)
}

#[test]
fn every_golden_case_matches_on_the_host() {
    let (summary, cases) = run(FILE);
    let failed: Vec<_> = cases.iter().filter(|c| !c.1).map(|c| &c.0).collect();
    assert!(failed.is_empty(), "failing golden cases: {failed:?}");
    assert_eq!(summary.cases, summary.passed);
    println!(
        "golden cases passed on the host: {}/{}",
        summary.passed, summary.cases
    );
}

#[test]
fn golden_cases_cover_every_input_error() {
    let (_, cases) = run(FILE);
    for code in 1..=6 {
        assert!(
            cases.iter().any(|c| c.2 == code),
            "no golden case expects error code {code}"
        );
    }
    assert!(cases.iter().filter(|c| c.2 == 0).count() >= 10);
}

/// Byte offset of the first case's expected f32 digest.
fn first_digest_offset(bytes: &[u8]) -> usize {
    let mut hb = [0u8; CASE_HEADER_LEN];
    hb.copy_from_slice(&bytes[FILE_HEADER_LEN..FILE_HEADER_LEN + CASE_HEADER_LEN]);
    let h = CaseHeader::parse(&hb);
    FILE_HEADER_LEN + CASE_HEADER_LEN + 4 * h.n_raw as usize + 4
}

#[test]
fn a_sabotaged_golden_vector_fails() {
    let mut bad = FILE.to_vec();
    let at = first_digest_offset(&bad);
    bad[at] ^= 0x01;
    let (summary, cases) = run(&bad);
    assert_eq!(summary.passed + 1, summary.cases);
    assert!(!cases[0].1, "the flipped case must fail");
    // A corrupted input sample must fail too (top mantissa bit of raw sample 100).
    let mut bad_input = FILE.to_vec();
    bad_input[FILE_HEADER_LEN + CASE_HEADER_LEN + 4 * 100 + 2] ^= 0x40;
    let (summary, _) = run(&bad_input);
    assert_eq!(summary.passed + 1, summary.cases);
}

#[test]
fn truncated_or_foreign_files_are_errors_not_panics() {
    let mut raw = vec![0.0f32; 20_000];
    let mut scratch = vec![0u8; 64];
    for cut in [
        0,
        5,
        FILE_HEADER_LEN,
        FILE_HEADER_LEN + 10,
        FILE.len() - EXPECTED_LEN / 2,
    ] {
        let mut src = &FILE[..cut];
        assert!(
            golden::run_file(
                &mut src,
                &mut raw,
                &mut scratch,
                &mut Stream::idle(),
                |_, _, _| {}
            )
            .is_err()
        );
    }
    let mut foreign: &[u8] = b"NOTAGOLDENFILE..";
    assert!(
        golden::run_file(
            &mut foreign,
            &mut raw,
            &mut scratch,
            &mut Stream::idle(),
            |_, _, _| {}
        )
        .is_err()
    );
}
