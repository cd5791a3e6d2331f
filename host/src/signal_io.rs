//! Reading raw signal files at their own rates: `FILE[@HZ[:COLUMN]]` arguments, CSV,
//! raw little-endian `f32` and `.npy` files. Every command that reads a recording
//! (`preprocess`, `infer`) reads it here.

use crate::util::npy;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Which CSV column holds the signal: a 0-based index, or a name in the header line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ColumnSel {
    /// 0-based column index.
    Index(usize),
    /// Column named in the header line.
    Name(String),
}

impl Default for ColumnSel {
    fn default() -> Self {
        ColumnSel::Index(0)
    }
}

impl std::fmt::Display for ColumnSel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ColumnSel::Index(i) => write!(f, "{i}"),
            ColumnSel::Name(n) => write!(f, "'{n}'"),
        }
    }
}

impl std::str::FromStr for ColumnSel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let s = s.trim();
        if s.is_empty() {
            return Err("empty column (give a 0-based index or a header name)".into());
        }
        if s.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '+') {
            return s.parse::<usize>().map(ColumnSel::Index).map_err(|_| {
                format!("column '{s}' is not a 0-based index (or a header name, which starts with a letter)")
            });
        }
        Ok(ColumnSel::Name(s.to_string()))
    }
}

/// A signal file argument: `path`, `path@rate_hz` or `path@rate_hz:column` (the column
/// as a 0-based index or a header name, so one CSV with several signals, such as
/// `simulate`'s `signals.csv`, can feed every signal).
#[derive(Debug, Clone, PartialEq)]
pub struct SignalArg {
    /// The file.
    pub path: PathBuf,
    /// Rate from the `@HZ` suffix, if given.
    pub rate_hz: Option<u32>,
    /// Column from the `:COLUMN` suffix, if given.
    pub column: Option<ColumnSel>,
}

impl SignalArg {
    /// The column to read: this argument's own, else `default` (the `--column` flag).
    pub fn column_or<'a>(&'a self, default: &'a ColumnSel) -> &'a ColumnSel {
        self.column.as_ref().unwrap_or(default)
    }
}

impl std::str::FromStr for SignalArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.rsplit_once('@') {
            Some((path, suffix)) if !path.is_empty() => {
                let (rate, column) = match suffix.split_once(':') {
                    Some((r, c)) => (r, Some(c.parse::<ColumnSel>()?)),
                    None => (suffix, None),
                };
                let rate_hz = rate.parse::<u32>().map_err(|_| {
                    format!("'{rate}' after '@' in '{s}' is not an integer rate in Hz")
                })?;
                Ok(Self {
                    path: PathBuf::from(path),
                    rate_hz: Some(rate_hz),
                    column,
                })
            }
            _ => Ok(Self {
                path: PathBuf::from(s),
                rate_hz: None,
                column: None,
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

/// Reads a one-channel signal; every sample must be finite.
///
/// - `.csv` / `.txt`: one number per line, or several comma-separated columns of
///   which `column` is taken; a first line of names is a header.
/// - `.f32`: raw little-endian `f32` samples.
/// - `.npy`: a 1-D array (or 2-D with one row or column) of any float or integer
///   type NumPy writes, in either byte order.
pub fn read_signal(path: &Path, column: &ColumnSel) -> Result<Vec<f32>> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    // A CSV line of one sample is at most ~32 bytes (more columns: more per line).
    let per_sample = match ext.as_str() {
        "f32" => 4,
        "npy" => 8,
        _ => 32,
    };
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
        "npy" => {
            let a = npy::read(&mut bytes.as_slice())
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            let one_signal = match a.shape.as_slice() {
                [_] => true,
                [r, c] => *r == 1 || *c == 1,
                _ => false,
            };
            if !one_signal {
                bail!(
                    "{}: array of shape {:?} is not one signal (use a 1-D array)",
                    path.display(),
                    a.shape
                );
            }
            a.to_f64().into_iter().map(|v| v as f32).collect()
        }
        other => bail!(
            "{}: unsupported signal file type '.{other}' (use .csv, .txt, .f32 or .npy)",
            path.display()
        ),
    };
    if values.is_empty() {
        bail!("{}: no samples", path.display());
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!("{}: sample {i} is not a finite number", path.display());
    }
    Ok(values)
}

fn parse_csv(bytes: &[u8], column: &ColumnSel) -> Result<Vec<f32>> {
    let text = std::str::from_utf8(bytes).context("not UTF-8 text")?;
    // A UTF-8 byte-order mark (spreadsheet exports) is not part of the first sample.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut out = Vec::new();
    let mut index = match column {
        ColumnSel::Index(i) => Some(*i),
        ColumnSel::Name(_) => None,
    };
    let mut first = true;
    for (line_no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let is_first = std::mem::take(&mut first);
        if is_first && is_header(line) {
            if let ColumnSel::Name(name) = column {
                let names: Vec<&str> = line
                    .split(',')
                    .map(|f| f.trim().trim_matches('"'))
                    .collect();
                index = Some(names.iter().position(|n| n == name).with_context(|| {
                    format!(
                        "line {}: no column named '{name}' (the header has {})",
                        line_no + 1,
                        names.join(", ")
                    )
                })?);
            }
            continue;
        }
        let Some(col) = index else {
            bail!(
                "line {}: column {column} needs a header line of column names, and this file has none (give a 0-based index)",
                line_no + 1
            );
        };
        let field = line
            .split(',')
            .nth(col)
            .map(str::trim)
            .with_context(|| format!("line {}: has no column {col} (0-based)", line_no + 1))?;
        match field.parse::<f32>() {
            Ok(v) => out.push(v),
            Err(_) => bail!("line {}: '{field}' is not a number", line_no + 1),
        }
    }
    Ok(out)
}

/// A header line names its columns: every field starts with a letter, `_` or a quote
/// and is not a number (a damaged first sample such as `1.0x` is an error, and a first
/// sample `NaN` stays a sample, to be refused as not finite).
fn is_header(line: &str) -> bool {
    line.split(',').all(|f| {
        let f = f.trim();
        f.parse::<f32>().is_err()
            && f.chars()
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
            parse_csv("\u{feff}1.5\n2.5\n".as_bytes(), &ColumnSel::Index(0)).unwrap(),
            vec![1.5, 2.5]
        );
        assert_eq!(
            parse_csv("\u{feff}t,ppg\n0,1\n".as_bytes(), &ColumnSel::Index(1)).unwrap(),
            vec![1.0]
        );
        let e = format!(
            "{:#}",
            parse_csv(b"1.0x\n2\n", &ColumnSel::Index(0)).unwrap_err()
        );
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
        let c: SignalArg = "run/signals.csv@250:ppg".parse().unwrap();
        assert_eq!(
            (c.path, c.rate_hz, c.column),
            (
                "run/signals.csv".into(),
                Some(250),
                Some(ColumnSel::Name("ppg".into()))
            )
        );
        let d: SignalArg = "a@b/x.csv@500:3".parse().unwrap();
        assert_eq!(
            (d.rate_hz, d.column),
            (Some(500), Some(ColumnSel::Index(3)))
        );
        for bad in ["x.csv@250:", "x.csv@250:-1", "x.csv@:ppg", "x.csv@250:1.5"] {
            assert!(bad.parse::<SignalArg>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_column_is_found_by_its_header_name() {
        let csv = b"t_s,apw,ppg\n0,80,1.5\n0.004,81,2.5\n";
        let ppg = parse_csv(csv, &ColumnSel::Name("ppg".into())).unwrap();
        assert_eq!(ppg, vec![1.5, 2.5]);
        let e = format!(
            "{:#}",
            parse_csv(csv, &ColumnSel::Name("bcg".into())).unwrap_err()
        );
        assert!(
            e.contains("no column named 'bcg'") && e.contains("t_s, apw, ppg"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            parse_csv(b"1\n2\n", &ColumnSel::Name("ppg".into())).unwrap_err()
        );
        assert!(e.contains("needs a header line"), "{e}");
        // A first sample NaN is a sample (refused later as not finite), not a header.
        let v = parse_csv(b"NaN\n2\n", &ColumnSel::Index(0)).unwrap();
        assert!(v[0].is_nan() && v.len() == 2);
    }

    #[test]
    fn npy_signals_of_any_integer_type_read_like_csv() {
        let dir = std::env::temp_dir().join(format!("cardiotwin-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let counts: Vec<i16> = vec![-400, 0, 1023];
        let mut buf = npy::header(npy::Dtype::I16, &[3]);
        buf.extend(counts.iter().flat_map(|v| v.to_le_bytes()));
        let path = dir.join("adc.npy");
        std::fs::write(&path, &buf).unwrap();
        assert_eq!(
            read_signal(&path, &ColumnSel::default()).unwrap(),
            vec![-400.0, 0.0, 1023.0]
        );
        let mut bad = npy::header(npy::Dtype::F32, &[2]);
        bad.extend(npy::f32_bytes(&[1.0, f32::NAN]));
        std::fs::write(&path, &bad).unwrap();
        let e = format!(
            "{:#}",
            read_signal(&path, &ColumnSel::default()).unwrap_err()
        );
        assert!(e.contains("sample 1 is not a finite number"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn csv_with_header_and_columns() {
        let v = parse_csv(b"t,p\n0,1.5\n0.1,2.5\n", &ColumnSel::Index(1)).unwrap();
        assert_eq!(v, vec![1.5, 2.5]);
        let err = parse_csv(b"1\nx\n", &ColumnSel::Index(0)).unwrap_err();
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
            let e = format!(
                "{:#}",
                read_signal(&path, &ColumnSel::Index(0)).unwrap_err()
            );
            assert!(e.contains("longer than any recording worth reading"), "{e}");
        }
        let small = dir.join("small.csv");
        std::fs::write(&small, "1\n2\n3\n").unwrap();
        assert_eq!(
            read_signal(&small, &ColumnSel::Index(0)).unwrap(),
            vec![1.0, 2.0, 3.0]
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
