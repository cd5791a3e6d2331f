//! A reusable runner for firmware test binaries under `qemu-system-arm -machine
//! mps2-an386` (Cortex-M4F): builds the board binaries, runs one with semihosting and
//! `-icount shift=0`, no stdin, a timeout, the exit code and the captured output.

use anyhow::{Context, Result, bail};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The firmware's bare-metal target.
pub const TARGET: &str = "thumbv7em-none-eabihf";

/// Repository root (the workspace).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// Finds `qemu-system-arm`, or says which package provides it.
pub fn qemu_binary() -> Result<PathBuf> {
    let name = "qemu-system-arm";
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        let candidate = dir.join(name);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    bail!(
        "{name} not found on PATH: install the Debian package with \
         `apt-get install -y --no-install-recommends qemu-system-arm`"
    )
}

/// What one QEMU run did.
#[derive(Debug, Clone)]
pub struct QemuOutput {
    /// Exit code (`None` if killed).
    pub code: Option<i32>,
    /// Semihosting output.
    pub stdout: String,
    /// QEMU's own messages.
    pub stderr: String,
    /// The run hit the timeout and was killed.
    pub timed_out: bool,
    /// Wall time.
    pub wall: Duration,
}

impl QemuOutput {
    /// True on exit code 0 within the timeout.
    pub fn success(&self) -> bool {
        !self.timed_out && self.code == Some(0)
    }

    /// The first stdout line that parses as a JSON object.
    pub fn json_line(&self) -> Result<serde_json::Value> {
        self.stdout
            .lines()
            .filter(|l| l.trim_start().starts_with('{'))
            .find_map(|l| serde_json::from_str(l).ok())
            .with_context(|| format!("no JSON line in QEMU output:\n{}", self.stdout))
    }
}

/// Runs ELF files on the emulated board.
#[derive(Debug, Clone)]
pub struct QemuRunner {
    /// Kill the guest after this long.
    pub timeout: Duration,
    /// Working directory for QEMU (semihosting paths are relative to it).
    pub cwd: PathBuf,
}

impl Default for QemuRunner {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(120),
            cwd: workspace_root(),
        }
    }
}

impl QemuRunner {
    /// Runs `elf` with semihosting arguments `args` (passed as `arg=` items; commas
    /// are not allowed in them).
    pub fn run(&self, elf: &Path, args: &[&str]) -> Result<QemuOutput> {
        let qemu = qemu_binary()?;
        let mut semi = String::from("enable=on,target=native");
        let name = elf
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("firmware");
        for a in std::iter::once(name).chain(args.iter().copied()) {
            if a.contains(',') {
                bail!("semihosting argument '{a}' contains a comma, which QEMU cannot pass");
            }
            semi.push_str(",arg=");
            semi.push_str(a);
        }
        let start = Instant::now();
        let mut child = Command::new(&qemu)
            .args(["-machine", "mps2-an386", "-cpu", "cortex-m4"])
            .args(["-nographic", "-monitor", "none", "-serial", "null"])
            .args([
                "-semihosting-config",
                &semi,
                "-icount",
                "shift=0",
                "-kernel",
            ])
            .arg(elf)
            .current_dir(&self.cwd)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start {}", qemu.display()))?;
        let mut out_pipe = child.stdout.take().context("QEMU stdout")?;
        let mut err_pipe = child.stderr.take().context("QEMU stderr")?;
        let out_thread = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out_pipe.read_to_string(&mut s);
            s
        });
        let err_thread = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err_pipe.read_to_string(&mut s);
            s
        });
        let mut timed_out = false;
        let status = loop {
            if let Some(st) = child.try_wait().context("waiting for QEMU")? {
                break Some(st);
            }
            if start.elapsed() > self.timeout {
                timed_out = true;
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        Ok(QemuOutput {
            code: status.and_then(|s| s.code()),
            stdout: out_thread.join().unwrap_or_default(),
            stderr: err_thread.join().unwrap_or_default(),
            timed_out,
            wall: start.elapsed(),
        })
    }
}

/// Builds the firmware's QEMU board binaries once per test process (profile `firmware`, in
/// `target/qemu` so the outer `cargo test` keeps its own build directory) and returns
/// the directory holding the ELF files.
pub fn board_binaries() -> Result<&'static Path> {
    static DIR: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    DIR.get_or_init(|| build_board_binaries().map_err(|e| format!("{e:#}")))
        .as_ref()
        .map(PathBuf::as_path)
        .map_err(|e| anyhow::anyhow!("{e}"))
}

/// Builds the nRF52840 board binary once per test process (profile `firmware`, in
/// `target/nrf52840`) and returns the path of its ELF file (for the flash budget:
/// it is the wearable's image).
pub fn nrf52840_binary() -> Result<&'static Path> {
    static ELF: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    ELF.get_or_init(|| {
        build_firmware("nrf52840", "board-nrf52840", &["--bin", "nrf52840-infer"])
            .map(|d| d.join("nrf52840-infer"))
            .map_err(|e| format!("{e:#}"))
    })
    .as_ref()
    .map(PathBuf::as_path)
    .map_err(|e| anyhow::anyhow!("{e}"))
}

fn build_board_binaries() -> Result<PathBuf> {
    build_firmware("qemu", "board-qemu", &["--bins"])
}

fn build_firmware(dir: &str, feature: &str, which: &[&str]) -> Result<PathBuf> {
    let root = workspace_root();
    let target_dir = root.join("target").join(dir);
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(&root)
        .args([
            "build",
            "--profile",
            "firmware",
            "-p",
            "cardiotwin-firmware",
            "--features",
            feature,
        ])
        .args(which)
        .args(["--target", TARGET])
        .arg("--target-dir")
        .arg(&target_dir)
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .env_remove("CARGO_BUILD_TARGET")
        .stdin(Stdio::null())
        .output()
        .context("cannot run cargo to build the firmware")?;
    if !out.status.success() {
        bail!(
            "building the QEMU board binaries failed (is the {TARGET} target installed? \
             rust-toolchain.toml lists it):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(target_dir.join(TARGET).join("firmware"))
}

/// Flash and RAM use of an ELF from `arm-none-eabi-size` (Berkeley format):
/// `(text, data, bss)`.
pub fn elf_size(elf: &Path) -> Result<(u64, u64, u64)> {
    let out = Command::new("arm-none-eabi-size")
        .arg(elf)
        .stdin(Stdio::null())
        .output()
        .context(
            "arm-none-eabi-size not found: install the Debian package with \
             `apt-get install -y --no-install-recommends binutils-arm-none-eabi`",
        )?;
    if !out.status.success() {
        bail!(
            "arm-none-eabi-size failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .nth(1)
        .context("arm-none-eabi-size printed no sizes")?;
    let v: Vec<u64> = line
        .split_whitespace()
        .take(3)
        .map(|f| f.parse::<u64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("unexpected arm-none-eabi-size line '{line}'"))?;
    match v[..] {
        [t, d, b] => Ok((t, d, b)),
        _ => bail!("unexpected arm-none-eabi-size line '{line}'"),
    }
}
