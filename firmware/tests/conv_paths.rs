//! Portable and DSP-layout convolution kernels agree on seeded random layers of
//! every shape class (odd/even blocks, channel tails, strides).
use cardiotwin_firmware::embed::conv_layer;
use cardiotwin_firmware::format::{Conv, Requant};
use cardiotwin_firmware::kernels::Path;
use cardiotwin_firmware::kernels::conv_dsp::PatchBuf;
use cardiotwin_firmware::le::Le;
use cardiotwin_firmware::rng::Rng;

/// A layer of shape `[c_in, c_out, kernel, stride]` over the given byte arrays.
fn layer<'a>(shape: [usize; 4], w: &'a [u8], b: &'a [u8], m: &'a [u8], s: &'a [u8]) -> Conv<'a> {
    let [ci, co, k, st] = shape;
    Conv {
        c_in: ci as u16,
        c_out: co as u16,
        kernel: k as u8,
        stride: st as u8,
        weight: Le::new(w),
        bias: Le::new(b),
        requant: Requant {
            mult: Le::new(m),
            shift: Le::new(s),
        },
    }
}

/// The layer through the portable and the DSP path: their outputs (the status of
/// both must agree too).
fn both_paths(conv: &Conv<'_>, x: &[i16], len: usize, pb: &mut PatchBuf) -> (Vec<i16>, Vec<i16>) {
    let mut w16 = vec![0i16; 16 * 1024];
    let mut o1 = vec![0i16; 64 * 64];
    let mut o2 = vec![0i16; 64 * 64];
    let a = conv_layer(conv, x, len, Path::Portable, &mut w16, pb, &mut o1);
    let d = conv_layer(conv, x, len, Path::Dsp, &mut w16, pb, &mut o2);
    assert_eq!(a, d);
    (o1, o2)
}

#[test]
fn conv_layer_paths_agree() {
    let mut rng = Rng::new(99);
    let mut pb = Box::new(PatchBuf::new());
    for case in 0..300 {
        let ci = 1 + (rng.next_u32() % 40) as usize;
        let co = 1 + (rng.next_u32() % 40) as usize;
        let k = 1 + (rng.next_u32() % 5) as usize;
        let st = 1 + (rng.next_u32() % 2) as usize;
        let len = k + (rng.next_u32() % 30) as usize;
        let w: Vec<u8> = (0..co * k * ci).map(|_| rng.next_u32() as u8).collect();
        let mut b = Vec::new();
        let mut m = Vec::new();
        let mut s = Vec::new();
        for _ in 0..co {
            b.extend(((rng.next_u32() % 20001) as i32 - 10000).to_le_bytes());
            m.extend(((1i32 << 30) + (rng.next_u32() >> 2) as i32).to_le_bytes());
            s.push(40 + (rng.next_u32() % 4) as u8);
        }
        let x: Vec<i16> = (0..len * ci)
            .map(|_| (rng.next_u32() % 32768) as i16)
            .collect();
        let conv = layer([ci, co, k, st], &w, &b, &m, &s);
        let (o1, o2) = both_paths(&conv, &x, len, &mut pb);
        assert_eq!(
            o1, o2,
            "case {case}: ci {ci} co {co} k {k} s {st} len {len}"
        );
    }
}

/// The first convolution's class (`c_in = 1`, kernel 3: the two-row kernel on the DSP
/// path), every loader-legal shift, odd and even row counts.
#[test]
fn k3c1_layer_paths_agree() {
    let mut rng = Rng::new(7);
    let mut pb = Box::new(PatchBuf::new());
    for case in 0..200 {
        let (ci, k) = (1usize, 3usize);
        let co = 1 + (rng.next_u32() % 64) as usize;
        let st = 1 + (rng.next_u32() % 3) as usize;
        let len = k + (rng.next_u32() % 40) as usize;
        let w: Vec<u8> = (0..co * k * ci).map(|_| rng.next_u32() as u8).collect();
        let mut b = Vec::new();
        let mut m = Vec::new();
        let mut s = Vec::new();
        for _ in 0..co {
            b.extend(((rng.next_u32() % 2_000_001) as i32 - 1_000_000).to_le_bytes());
            m.extend(((1i32 << 30) + (rng.next_u32() >> 2) as i32).to_le_bytes());
            s.push(33 + (rng.next_u32() % 30) as u8);
        }
        let x: Vec<i16> = (0..len * ci)
            .map(|_| (rng.next_u32() % 65535) as i32 as i16)
            .collect();
        let conv = layer([ci, co, k, st], &w, &b, &m, &s);
        let (o1, o2) = both_paths(&conv, &x, len, &mut pb);
        assert_eq!(o1, o2, "case {case}: co {co} s {st} len {len}");
    }
}
