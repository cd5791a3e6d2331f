//! Limits on the counts and durations a user passes on the command line, as clap value
//! parsers: a value outside its range is refused (exit 2, naming the flag and the
//! range) before anything is planned or allocated. Found by the fuzz-style test
//! `tests/cli_counts.rs`: before these, `--jobs 4294967295` spawned threads without
//! end, `--seeds 4294967296` and `--samples 4294967296` aborted out of memory, and
//! `--log-every inf` panicked.

use clap::builder::RangedU64ValueParser;

/// Most worker threads or concurrent jobs (more on one machine is a typo).
pub const MAX_JOBS: u64 = 1024;
/// Most training seeds per combination (each one a model).
pub const MAX_SEEDS: u64 = 1000;
/// Most posterior draws per case, as on the device ([`cardiotwin_firmware::limits::MAX_SAMPLES`]).
pub const MAX_DRAWS: u64 = cardiotwin_firmware::limits::MAX_SAMPLES as u64;
/// Most sampling seeds averaged by the export's fidelity check (each one a full pass).
pub const MAX_FIDELITY_SEEDS: u64 = 1000;
/// Most simulations one benchmark runs (the datasets' own limit is
/// [`crate::dataset::generate::MAX_SIMULATIONS`]).
pub const MAX_BENCH_SIMULATIONS: u64 = 1_000_000;
/// Longest interval between progress log lines, seconds (one day).
pub const MAX_LOG_SECONDS: f64 = 86_400.0;

/// `--jobs`: 1 ..= [`MAX_JOBS`].
pub fn jobs() -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::new().range(1..=MAX_JOBS)
}

/// `--seeds`: 1 ..= [`MAX_SEEDS`].
pub fn seeds() -> RangedU64ValueParser<u64> {
    RangedU64ValueParser::new().range(1..=MAX_SEEDS)
}

/// Posterior draws per case of `evaluate` and `export-model`: 2 ..= [`MAX_DRAWS`]
/// (quantiles need two).
pub fn draws() -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::new().range(2..=MAX_DRAWS)
}

/// `--fidelity-seeds`: 1 ..= [`MAX_FIDELITY_SEEDS`].
pub fn fidelity_seeds() -> RangedU64ValueParser<usize> {
    RangedU64ValueParser::new().range(1..=MAX_FIDELITY_SEEDS)
}

/// Simulations of a benchmark: 0 ..= [`MAX_BENCH_SIMULATIONS`].
pub fn bench_simulations() -> RangedU64ValueParser<u64> {
    RangedU64ValueParser::new().range(0..=MAX_BENCH_SIMULATIONS)
}

/// `--log-every`: a finite number of seconds in 0.1 ..= [`MAX_LOG_SECONDS`].
pub fn log_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number of seconds"))?;
    if !(0.1..=MAX_LOG_SECONDS).contains(&v) {
        return Err(format!(
            "{s} s is not in 0.1..={MAX_LOG_SECONDS} s (one day)"
        ));
    }
    Ok(v)
}

/// `--shard K/M` (0-based K < M): this task's part of a job array, for `dataset
/// generate` and `train` alike.
pub fn job_part(s: &str) -> Result<crate::dataset::manifest::Job, String> {
    let (k, m) = s
        .split_once('/')
        .ok_or_else(|| format!("'{s}' is not K/M"))?;
    let index = k
        .parse::<u64>()
        .map_err(|_| format!("'{k}' in --shard is not a number"))?;
    let count = m
        .parse::<u64>()
        .map_err(|_| format!("'{m}' in --shard is not a number"))?;
    if count == 0 || index >= count {
        return Err(format!("--shard {s}: need 0 <= K < M"));
    }
    Ok(crate::dataset::manifest::Job { index, count })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parse_refuses_bad_parts() {
        use crate::dataset::manifest::Job;
        assert_eq!(job_part("2/7"), Ok(Job { index: 2, count: 7 }));
        for bad in ["7/7", "0/0", "1", "a/2", "1/b"] {
            assert!(job_part(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn log_seconds_takes_only_finite_durations_in_range() {
        assert_eq!(log_seconds("30"), Ok(30.0));
        for bad in ["inf", "NaN", "-1", "0", "1e308", "86401", "x"] {
            assert!(log_seconds(bad).is_err(), "{bad}");
        }
    }
}
