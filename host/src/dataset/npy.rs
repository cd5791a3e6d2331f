//! Minimal `.npy` (format 1.0) writer and reader for little-endian C-order arrays:
//! what `numpy.load` reads without options.

use std::io::{Read, Write};

/// Element types used by the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    /// `<f4`.
    F32,
    /// `<f8`.
    F64,
    /// `<i4`.
    I32,
}

impl Dtype {
    /// NumPy's descr string.
    pub fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
            Dtype::I32 => "<i4",
        }
    }
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::F64 => 8,
        }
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
    /// Elements as f64 (any dtype).
    pub fn to_f64(&self) -> Vec<f64> {
        let s = self.dtype.size();
        self.data
            .chunks_exact(s)
            .map(|c| match self.dtype {
                Dtype::F32 => f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
                Dtype::F64 => f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]),
                Dtype::I32 => i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
            })
            .collect()
    }
}

/// Reads an array written by [`write`] (or by NumPy with the same dtypes).
pub fn read<R: Read>(r: &mut R) -> Result<Array, String> {
    let mut pre = [0u8; 10];
    r.read_exact(&mut pre)
        .map_err(|e| format!("npy header: {e}"))?;
    if &pre[..6] != b"\x93NUMPY" || pre[6] != 1 {
        return Err("not an .npy file of format version 1".into());
    }
    let hlen = u16::from_le_bytes([pre[8], pre[9]]) as usize;
    let mut h = vec![0u8; hlen];
    r.read_exact(&mut h)
        .map_err(|e| format!("npy header: {e}"))?;
    let h = String::from_utf8(h).map_err(|_| "npy header is not text".to_string())?;
    let dtype = [Dtype::F32, Dtype::F64, Dtype::I32]
        .into_iter()
        .find(|d| h.contains(&format!("'descr': '{}'", d.descr())))
        .ok_or_else(|| format!("unsupported npy dtype in header {h:?}"))?;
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
    let n: usize = shape.iter().product();
    let mut data = vec![0u8; n * dtype.size()];
    r.read_exact(&mut data)
        .map_err(|e| format!("npy data ({} bytes expected): {e}", data.len()))?;
    let mut extra = [0u8; 1];
    if r.read(&mut extra).map_err(|e| e.to_string())? != 0 {
        return Err("npy file has bytes after its data".into());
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
}
