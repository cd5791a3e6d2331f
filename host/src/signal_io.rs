//! Reading raw signal files at their own rates: `FILE[@HZ]` arguments, CSV and raw
//! little-endian `f32` files.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// A signal file argument: `path` or `path@rate_hz`.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalArg {
    /// The file.
    pub path: PathBuf,
    /// Rate from the `@HZ` suffix, if given.
    pub rate_hz: Option<u32>,
}

impl std::str::FromStr for SignalArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.rsplit_once('@') {
            Some((path, rate)) if !path.is_empty() => {
                let rate_hz = rate.parse::<u32>().map_err(|_| {
                    format!("'{rate}' after '@' in '{s}' is not an integer rate in Hz")
                })?;
                Ok(Self {
                    path: PathBuf::from(path),
                    rate_hz: Some(rate_hz),
                })
            }
            _ => Ok(Self {
                path: PathBuf::from(s),
                rate_hz: None,
            }),
        }
    }
}

/// The longest recording worth reading, samples: one hour at the preprocessing's highest
/// input rate (2000 Hz). The wearable keeps only the latest 8.2 s window, so anything
/// longer is a wrong file, refused before it is read into memory.
pub const MAX_SIGNAL_SAMPLES: u64 = 3600 * 2000;

/// Reads the bytes of a signal file after checking its size against
/// [`MAX_SIGNAL_SAMPLES`] at `bytes_per_sample` (plus 1 MiB for headers).
pub fn read_signal_bytes(path: &Path, bytes_per_sample: u64) -> Result<Vec<u8>> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("cannot read signal file {}", path.display()))?
        .len();
    let limit = MAX_SIGNAL_SAMPLES * bytes_per_sample + (1 << 20);
    if len > limit {
        bail!(
            "{}: {len} bytes is longer than any recording worth reading (at most {limit} bytes: one hour at 2000 Hz, {bytes_per_sample} bytes per sample)",
            path.display()
        );
    }
    std::fs::read(path).with_context(|| format!("cannot read signal file {}", path.display()))
}

/// Reads a one-channel signal.
///
/// - `.csv` / `.txt`: one number per line, or several comma-separated columns of
///   which `column` (0-based) is taken; a first line that is not numeric is a header.
/// - `.f32`: raw little-endian `f32` samples.
pub fn read_signal(path: &Path, column: usize) -> Result<Vec<f32>> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    // A CSV line of one sample is at most ~32 bytes (more columns: more per line).
    let per_sample = if ext == "f32" { 4 } else { 32 };
    let bytes = read_signal_bytes(path, per_sample)?;
    let values = match ext.as_str() {
        "csv" | "txt" => parse_csv(&bytes, column)
            .with_context(|| format!("in signal file {}", path.display()))?,
        "f32" => {
            if bytes.len() % 4 != 0 {
                bail!(
                    "{}: {} bytes is not a whole number of f32 samples",
                    path.display(),
                    bytes.len()
                );
            }
            bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        }
        other => bail!(
            "{}: unsupported signal file type '.{other}' (use .csv, .txt or .f32)",
            path.display()
        ),
    };
    if values.is_empty() {
        bail!("{}: no samples", path.display());
    }
    Ok(values)
}

fn parse_csv(bytes: &[u8], column: usize) -> Result<Vec<f32>> {
    let text = std::str::from_utf8(bytes).context("not UTF-8 text")?;
    // A UTF-8 byte-order mark (spreadsheet exports) is not part of the first sample.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = Vec::new();
    for (line_no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let field = line
            .split(',')
            .nth(column)
            .map(str::trim)
            .with_context(|| format!("line {}: has no column {column} (0-based)", line_no + 1))?;
        match field.parse::<f32>() {
            Ok(v) => out.push(v),
            Err(_) if line_no == 0 && is_header(line) => continue,
            Err(_) => bail!("line {}: '{field}' is not a number", line_no + 1),
        }
    }
    Ok(out)
}

/// A header line names its columns: every field starts with a letter, `_` or a quote
/// (a damaged first sample such as `1.0x` is an error, not a header).
fn is_header(line: &str) -> bool {
    line.split(',').all(|f| {
        f.trim()
            .chars()
            .next()
            .is_some_and(|c| c.is_alphabetic() || c == '_' || c == '"')
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_byte_order_mark_keeps_the_first_sample_and_only_names_make_a_header() {
        assert_eq!(
            parse_csv("\u{feff}1.5\n2.5\n".as_bytes(), 0).unwrap(),
            vec![1.5, 2.5]
        );
        assert_eq!(
            parse_csv("\u{feff}t,ppg\n0,1\n".as_bytes(), 1).unwrap(),
            vec![1.0]
        );
        let e = format!("{:#}", parse_csv(b"1.0x\n2\n", 0).unwrap_err());
        assert!(
            e.contains("line 1") && e.contains("'1.0x' is not a number"),
            "{e}"
        );
    }

    #[test]
    fn parses_rate_suffix() {
        let a: SignalArg = "x/ppg.csv@500".parse().unwrap();
        assert_eq!(a.rate_hz, Some(500));
        let b: SignalArg = "ppg.csv".parse().unwrap();
        assert_eq!(b.rate_hz, None);
        assert!("ppg.csv@fast".parse::<SignalArg>().is_err());
    }

    #[test]
    fn csv_with_header_and_columns() {
        let v = parse_csv(b"t,p\n0,1.5\n0.1,2.5\n", 1).unwrap();
        assert_eq!(v, vec![1.5, 2.5]);
        let err = parse_csv(b"1\nx\n", 0).unwrap_err();
        assert!(format!("{err:#}").contains("line 2"));
    }

    #[test]
    fn an_oversized_file_is_refused_before_it_is_read() {
        // A sparse 1 GB file: refused from its size alone, no gigabyte read.
        let dir = std::env::temp_dir().join(format!("cardiotwin-sig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["big.csv", "big.f32"] {
            let path = dir.join(name);
            let f = std::fs::File::create(&path).unwrap();
            f.set_len(1 << 30).unwrap();
            drop(f);
            let e = format!("{:#}", read_signal(&path, 0).unwrap_err());
            assert!(e.contains("longer than any recording worth reading"), "{e}");
        }
        let small = dir.join("small.csv");
        std::fs::write(&small, "1\n2\n3\n").unwrap();
        assert_eq!(read_signal(&small, 0).unwrap(), vec![1.0, 2.0, 3.0]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
