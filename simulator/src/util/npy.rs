//! `.npy` writer (format 1.0, little-endian, C order: what `numpy.load` reads without
//! options) and reader (formats 1–3, every float and integer type NumPy writes, either
//! byte order).
//!
//! Hand-written rather than `npyz`/`ndarray-npy` on purpose: the dataset's checksums
//! pin the exact header bytes, NumPy's own (`'shape': (4, 2560)` padded to 64 bytes;
//! `npyz` 0.8 writes `(4, 2560, )`, which would change every shard's SHA-256), and the
//! reader must refuse a header that claims more data than the file holds *before*
//! allocating it (signal files come from users).

use std::io::{Read, Write};

/// Element types: the dataset writes `F32`, `F64` and `I32`; signal files may also be
/// any integer type a sensor logger writes (ADC counts are often `int16`/`uint16`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `<f4`.
    F32,
    /// `<f8`.
    F64,
    /// `|i1`.
    I8,
    /// `<i2`.
    I16,
    /// `<i4`.
    I32,
    /// `<i8`.
    I64,
    /// `|u1`.
    U8,
    /// `<u2`.
    U16,
    /// `<u4`.
    U32,
    /// `<u8`.
    U64,
}

impl Dtype {
    /// Every type the reader takes.
    pub const ALL: [Dtype; 10] = [
        Dtype::F32,
        Dtype::F64,
        Dtype::I8,
        Dtype::I16,
        Dtype::I32,
        Dtype::I64,
        Dtype::U8,
        Dtype::U16,
        Dtype::U32,
        Dtype::U64,
    ];

    /// NumPy's descr string (little-endian; `|` for single bytes).
    pub fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
            Dtype::I8 => "|i1",
            Dtype::I16 => "<i2",
            Dtype::I32 => "<i4",
            Dtype::I64 => "<i8",
            Dtype::U8 => "|u1",
            Dtype::U16 => "<u2",
            Dtype::U32 => "<u4",
            Dtype::U64 => "<u8",
        }
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::I8 | Dtype::U8 => 1,
            Dtype::I16 | Dtype::U16 => 2,
            Dtype::F32 | Dtype::I32 | Dtype::U32 => 4,
            Dtype::F64 | Dtype::I64 | Dtype::U64 => 8,
        }
    }

    /// The type of a descr such as `<i2`, `>f8` or `|u1`, and whether it is big-endian.
    fn parse(descr: &str) -> Option<(Dtype, bool)> {
        let (order, code) = descr.split_at_checked(1)?;
        let big = match order {
            "<" | "|" => false,
            ">" => true,
            "=" => cfg!(target_endian = "big"),
            _ => return None,
        };
        let d = Dtype::ALL.into_iter().find(|d| &d.descr()[1..] == code)?;
        Some((d, big))
    }
}

/// The header bytes for an array of `shape` and `dtype` (magic, version, padded dict).
pub fn header(dtype: Dtype, shape: &[usize]) -> Vec<u8> {
    let shape_txt = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {shape_txt}, }}",
        dtype.descr()
    );
    // Total header (10 fixed bytes + dict + '\n') padded to a multiple of 64.
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Writes a whole array: header then `data` (already little-endian bytes).
pub fn write<W: Write>(
    w: &mut W,
    dtype: Dtype,
    shape: &[usize],
    data: &[u8],
) -> std::io::Result<()> {
    let n: usize = shape.iter().product();
    if n * dtype.size() != data.len() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "npy: shape {shape:?} of {} needs {} bytes, got {}",
                dtype.descr(),
                n * dtype.size(),
                data.len()
            ),
        ));
    }
    w.write_all(&header(dtype, shape))?;
    w.write_all(data)
}

/// f32 values as little-endian bytes.
pub fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// f64 values as little-endian bytes.
pub fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// i32 values as little-endian bytes.
pub fn i32_bytes(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// An array read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Element type.
    pub dtype: Dtype,
    /// Shape.
    pub shape: Vec<usize>,
    /// Raw little-endian data.
    pub data: Vec<u8>,
}

impl Array {
    /// Elements as f64 (any dtype; 64-bit integers beyond 2^53 round).
    pub fn to_f64(&self) -> Vec<f64> {
        let s = self.dtype.size();
        self.data
            .chunks_exact(s)
            .map(|c| {
                let mut b = [0u8; 8];
                b[..s].copy_from_slice(c);
                match self.dtype {
                    Dtype::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    Dtype::F64 => f64::from_le_bytes(b),
                    Dtype::I8 => b[0] as i8 as f64,
                    Dtype::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
                    Dtype::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    Dtype::I64 => i64::from_le_bytes(b) as f64,
                    Dtype::U8 => b[0] as f64,
                    Dtype::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
                    Dtype::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
                    Dtype::U64 => u64::from_le_bytes(b) as f64,
                }
            })
            .collect()
    }
}

/// Longest header accepted (format 2.0 allows 4 GiB; real ones are under 1 KiB).
const MAX_HEADER: usize = 1 << 16;

/// The quoted value of `key` in a header dict such as `{'descr': '<f4', ...}`.
fn quoted_value<'a>(h: &'a str, key: &str) -> Option<&'a str> {
    let rest = h.split(&format!("'{key}':")).nth(1)?.trim_start();
    let q = rest.chars().next().filter(|c| *c == '\'' || *c == '"')?;
    rest[1..].split(q).next()
}

/// Reads an array of format 1.0, 2.0 or 3.0 in C order, of any [`Dtype`] in either byte
/// order (big-endian data is swapped, so [`Array::data`] is always little-endian). The
/// data size claimed by the header is not allocated up front: a header claiming more
/// than the file holds is an error, not an allocation.
pub fn read<R: Read>(r: &mut R) -> Result<Array, String> {
    let mut pre = [0u8; 8];
    r.read_exact(&mut pre)
        .map_err(|e| format!("npy header: {e}"))?;
    if &pre[..6] != b"\x93NUMPY" || !(1..=3).contains(&pre[6]) {
        return Err("not an .npy file (format version 1, 2 or 3)".into());
    }
    let hlen = if pre[6] == 1 {
        let mut l = [0u8; 2];
        r.read_exact(&mut l)
            .map_err(|e| format!("npy header: {e}"))?;
        u16::from_le_bytes(l) as usize
    } else {
        let mut l = [0u8; 4];
        r.read_exact(&mut l)
            .map_err(|e| format!("npy header: {e}"))?;
        u32::from_le_bytes(l) as usize
    };
    if hlen > MAX_HEADER {
        return Err(format!(
            "npy header of {hlen} bytes is longer than {MAX_HEADER}"
        ));
    }
    let mut h = vec![0u8; hlen];
    r.read_exact(&mut h)
        .map_err(|e| format!("npy header: {e}"))?;
    let h = String::from_utf8(h).map_err(|_| "npy header is not text".to_string())?;
    let descr =
        quoted_value(&h, "descr").ok_or_else(|| format!("npy header without descr: {h:?}"))?;
    let (dtype, big_endian) = Dtype::parse(descr).ok_or_else(|| {
        format!(
            "unsupported npy dtype '{descr}' (supported: {}, either byte order)",
            Dtype::ALL.map(|d| &d.descr()[1..]).join(", ")
        )
    })?;
    if !h.contains("'fortran_order': False") {
        return Err("Fortran-order npy arrays are not supported".into());
    }
    let shape_txt = h
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| format!("npy header without shape: {h:?}"))?;
    let shape = shape_txt
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad npy shape {shape_txt:?}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = shape
        .iter()
        .try_fold(dtype.size(), |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| format!("npy shape {shape:?} is too large"))?;
    let mut data = Vec::new();
    r.take(bytes as u64)
        .read_to_end(&mut data)
        .map_err(|e| format!("npy data: {e}"))?;
    if data.len() != bytes {
        return Err(format!(
            "npy data: shape {shape:?} of {descr} needs {bytes} bytes, the file holds {}",
            data.len()
        ));
    }
    let mut extra = [0u8; 1];
    if r.read(&mut extra).map_err(|e| e.to_string())? != 0 {
        return Err("npy file has bytes after its data".into());
    }
    if big_endian {
        for c in data.chunks_exact_mut(dtype.size()) {
            c.reverse();
        }
    }
    Ok(Array { dtype, shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_round_trips() {
        for shape in [vec![3], vec![2, 7], vec![4, 5, 2560]] {
            let h = header(Dtype::F32, &shape);
            assert_eq!(h.len() % 64, 0);
            let n: usize = shape.iter().product();
            let vals: Vec<f32> = (0..n).map(|i| i as f32 * 0.5).collect();
            let mut buf = Vec::new();
            write(&mut buf, Dtype::F32, &shape, &f32_bytes(&vals)).unwrap();
            let a = read(&mut buf.as_slice()).unwrap();
            assert_eq!(a.shape, shape);
            assert_eq!(a.to_f64()[n - 1], (n - 1) as f64 * 0.5);
        }
    }

    #[test]
    fn truncated_files_are_errors() {
        let mut buf = Vec::new();
        write(
            &mut buf,
            Dtype::F64,
            &[4],
            &f64_bytes(&[1.0, 2.0, 3.0, 4.0]),
        )
        .unwrap();
        assert!(read(&mut &buf[..buf.len() - 1]).is_err());
        assert!(read(&mut &buf[..20]).is_err());
        assert!(write(&mut Vec::new(), Dtype::F64, &[5], &f64_bytes(&[1.0])).is_err());
    }

    /// A file as NumPy writes it: format 1.0 header around `descr`, `shape`, `data`.
    fn numpy_file(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}\n");
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        out.extend_from_slice(dict.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn every_integer_type_and_both_byte_orders_read_the_same_values() {
        let want = [-3.0, 0.0, 7.0];
        let cases: Vec<(&str, Vec<u8>)> = vec![
            ("|i1", vec![0xfd, 0, 7]),
            (
                "<i2",
                [-3i16, 0, 7].iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
            (
                ">i2",
                [-3i16, 0, 7].iter().flat_map(|v| v.to_be_bytes()).collect(),
            ),
            (
                "<i8",
                [-3i64, 0, 7].iter().flat_map(|v| v.to_le_bytes()).collect(),
            ),
            (
                ">f4",
                [-3f32, 0.0, 7.0]
                    .iter()
                    .flat_map(|v| v.to_be_bytes())
                    .collect(),
            ),
            (
                ">f8",
                [-3f64, 0.0, 7.0]
                    .iter()
                    .flat_map(|v| v.to_be_bytes())
                    .collect(),
            ),
        ];
        for (descr, data) in cases {
            let a = read(&mut numpy_file(descr, "(3,)", &data).as_slice())
                .unwrap_or_else(|e| panic!("{descr}: {e}"));
            assert_eq!(a.to_f64(), want, "{descr}");
        }
        let u: Vec<u8> = [0u16, 4095, 65535]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let a = read(&mut numpy_file("<u2", "(3,)", &u).as_slice()).unwrap();
        assert_eq!(a.to_f64(), [0.0, 4095.0, 65535.0]);
        let e = read(&mut numpy_file("<c8", "(1,)", &[0; 8]).as_slice()).unwrap_err();
        assert!(
            e.contains("unsupported npy dtype '<c8'") && e.contains("i2"),
            "{e}"
        );
    }

    #[test]
    fn a_header_claiming_more_than_the_file_holds_is_an_error_not_an_allocation() {
        // 2^61 f8 elements would be 16 EiB; the product overflows usize.
        let e = read(&mut numpy_file("<f8", "(2305843009213693952, 4)", &[0; 8]).as_slice())
            .unwrap_err();
        assert!(e.contains("too large"), "{e}");
        // Fits in usize but not in the file: refused after reading what is there.
        let e = read(&mut numpy_file("<f4", "(1000000000000,)", &[0; 8]).as_slice()).unwrap_err();
        assert!(e.contains("the file holds 8"), "{e}");
    }
}
