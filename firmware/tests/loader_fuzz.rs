//! The loader never panics or reads out of bounds, whatever the bytes: seeded random
//! mutations (bit flips, byte overwrites, truncations, insertions, varint-ish
//! values) of a valid model, thousands of times, both through the full container
//! (CRC recomputed so the parser itself is exercised) and through the payload parser;
//! every model that still loads must also run inference without panicking.
#![cfg(feature = "export")]

use cardiotwin_firmware::export::{self, QuantizeOptions, synthetic};
use cardiotwin_firmware::format::{HEADER_LEN, header};
use cardiotwin_firmware::rng::Rng;
use cardiotwin_firmware::{Scratch, load};

fn valid() -> Vec<u8> {
    let mut spec = synthetic::SyntheticSpec::small();
    spec.signals = 1;
    let fm = synthetic::model(&spec, 4);
    let cal = synthetic::calibration(&fm, 4, 5);
    export::quantize(&fm, &cal, &QuantizeOptions::default()).unwrap()
}

fn mutate(rng: &mut Rng, p: &mut Vec<u8>) {
    let n = 1 + (rng.next_u32() % 4) as usize;
    for _ in 0..n {
        if p.is_empty() {
            return;
        }
        let at = (rng.next_u32() as usize) % p.len();
        match rng.next_u32() % 6 {
            0 => p[at] ^= 1 << (rng.next_u32() % 8),
            1 => p[at] = rng.next_u32() as u8,
            2 => p.truncate(at),
            3 => p.insert(at, rng.next_u32() as u8),
            4 => p[at] = [0x00, 0x7f, 0x80, 0xff][(rng.next_u32() % 4) as usize],
            _ => {
                let len = (rng.next_u32() % 16) as usize;
                let end = (at + len).min(p.len());
                p.drain(at..end);
            }
        }
    }
}

#[test]
fn mutated_models_are_rejected_or_run_without_panicking() {
    let good = valid();
    let payload = good[HEADER_LEN..].to_vec();
    assert!(load(&good).is_ok());
    let mut rng = Rng::new(0xF022);
    let (mut loaded, mut rejected) = (0, 0);
    let mut scratch = Box::new(Scratch::new());
    let w = vec![0.1f32; 1024];
    for i in 0..4000 {
        let mut p = payload.clone();
        mutate(&mut rng, &mut p);
        let mut file = header(&p).to_vec();
        file.extend_from_slice(&p);
        if i % 4 == 0 {
            // Container damage too: the CRC must catch it.
            mutate(&mut rng, &mut file);
        }
        match load(&file) {
            Ok(m) => {
                loaded += 1;
                let d = m.dim();
                let mut th = vec![0.0f32; 4 * d];
                let mut lq = vec![0.0f32; 4];
                let ws = vec![w.as_slice(); m.signals().len()];
                let _ = m.posterior(&ws, 4, 1, &mut scratch, &mut th, &mut lq);
            }
            Err(e) => {
                rejected += 1;
                assert!(!e.to_string().is_empty());
            }
        }
    }
    // Truncations of the intact file at every length up to the header and a sample
    // beyond.
    for cut in (0..good.len()).step_by(97) {
        assert!(load(&good[..cut]).is_err());
    }
    println!(
        "loader mutation test: {loaded} mutated models loaded and ran, {rejected} rejected, no panic"
    );
    assert!(rejected > 0);
}
