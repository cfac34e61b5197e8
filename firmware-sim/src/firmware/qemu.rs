//! Hardware in the loop: the Cortex-M firmware (`firmware-sim/mcu`) on QEMU's `mps2-an500`
//! (Cortex-M7), its UART0 on QEMU's stdin/stdout.
//!
//! [`QemuFirmware`] is a link [`Transport`] to the emulated board: a
//! [`crate::firmware::link::LinkPlanner`] over it sends the same frames as to the in-process
//! firmware and runs every inference on the emulated microcontroller. The model goes into the
//! board's PSRAM (external flash) through QEMU's
//! loader, after a 16-byte header: length, planning flag, seed low and high words.

use crate::firmware::link::{LinkError, Transport};
use crate::firmware::FirmwareError;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::Duration;
use structformer_runtime::{Planning, Sampling};

pub const QEMU: &str = "qemu-system-arm";
/// The board's PSRAM and where the firmware expects the model (see
/// `firmware-sim/mcu/src/board.rs`).
pub const PSRAM: u32 = 0x6000_0000;
pub const PSRAM_LEN: usize = 16 << 20;
pub const MODEL_HEADER: usize = 16;
/// Where the firmware looks for a golden-case blob, and its room.
pub const CASES: u32 = 0x0010_0000;
pub const CASES_LEN: usize = 3 << 20;

const BUILD: &str =
    "rustup target add thumbv7em-none-eabihf && (cd firmware-sim/mcu && cargo build --release)";

/// The firmware ELF: `$SF_MCU_ELF`, else the release build inside the source tree.
pub fn firmware_elf() -> PathBuf {
    match std::env::var_os("SF_MCU_ELF") {
        Some(p) => PathBuf::from(p),
        None => Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("mcu/target/thumbv7em-none-eabihf/release/sf-mcu"),
    }
}

/// Checks that QEMU and the firmware are there; the error says which command to run.
pub fn check_ready(elf: &Path) -> Result<(), FirmwareError> {
    check_ready_with(std::env::var_os("PATH").as_deref(), elf)
}

/// [`check_ready`] with `path` as the `PATH` to search.
pub fn check_ready_with(path: Option<&std::ffi::OsStr>, elf: &Path) -> Result<(), FirmwareError> {
    let found = path.is_some_and(|p| std::env::split_paths(p).any(|d| d.join(QEMU).is_file()));
    if !found {
        return Err(FirmwareError::Qemu(format!(
            "{QEMU} not found on PATH: install it \
            (Debian/Ubuntu: `sudo apt-get install qemu-system-arm`)"
        )));
    }
    if !elf.is_file() {
        return Err(FirmwareError::Qemu(format!(
            "firmware not built ({} is missing): run `{BUILD}` \
            in the repository root (or set SF_MCU_ELF)",
            elf.display()
        )));
    }
    Ok(())
}

/// A scratch directory for the loader images, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new() -> Result<Self, FirmwareError> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let d = std::env::temp_dir().join(format!(
            "sf-qemu-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&d)
            .map_err(|e| FirmwareError::io(format!("cannot create {}", d.display()), e))?;
        Ok(Scratch(d))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The PSRAM image: header then the model file. The header's flag word is 0
/// (deterministic), 1 (one sample from the seed) or `2 | B << 16` (the best of B samples by
/// the critic, B < 65536).
pub fn psram_image(model: &[u8], planning: Planning) -> Result<Vec<u8>, FirmwareError> {
    if model.len() > PSRAM_LEN - MODEL_HEADER {
        return Err(FirmwareError::Qemu(format!(
            "the model file is {} bytes; the board's 16 MiB \
            PSRAM holds at most {} after the header",
            model.len(),
            PSRAM_LEN - MODEL_HEADER
        )));
    }
    let (flag, seed) = match planning {
        Planning::One(Sampling::Deterministic) => (0, 0),
        Planning::One(Sampling::Sampled { seed }) => (1, seed),
        Planning::Best { seed, samples } if samples < 1 << 16 => (2 | samples << 16, seed),
        Planning::Best { samples, .. } => {
            return Err(FirmwareError::Qemu(format!(
                "{samples} samples: the firmware header holds at most 65535"
            )))
        }
    };
    let mut img = Vec::with_capacity(MODEL_HEADER + model.len());
    for w in [model.len() as u32, flag, seed as u32, (seed >> 32) as u32] {
        img.extend_from_slice(&w.to_le_bytes());
    }
    img.extend_from_slice(model);
    Ok(img)
}

/// A running emulated board: its UART as a byte stream, and QEMU's monitor.
pub struct Board {
    child: Child,
    monitor: PathBuf,
    stdin: Option<ChildStdin>,
    rx: Receiver<Vec<u8>>,
    _scratch: Scratch,
}

impl Board {
    /// Boots `elf` with `psram` in the PSRAM and, if given, a golden-case blob.
    pub fn boot(elf: &Path, psram: &[u8], cases: Option<&[u8]>) -> Result<Self, FirmwareError> {
        check_ready(elf)?;
        let scratch = Scratch::new()?;
        let write = |name: &str, bytes: &[u8]| {
            let p = scratch.0.join(name);
            std::fs::write(&p, bytes)
                .map(|_| p.clone())
                .map_err(|e| FirmwareError::io(format!("cannot write {}", p.display()), e))
        };
        let monitor = scratch.0.join("monitor.sock");
        let mut cmd = Command::new(QEMU);
        cmd.args(["-M", "mps2-an500", "-display", "none", "-serial", "stdio"]);
        cmd.arg("-monitor")
            .arg(format!("unix:{},server=on,wait=off", monitor.display()));
        cmd.args([
            "-semihosting-config",
            "enable=on,target=native",
            "-icount",
            "shift=0",
            "-kernel",
        ])
        .arg(elf);
        let p = write("psram.bin", psram)?;
        cmd.arg("-device").arg(format!(
            "loader,file={},addr={PSRAM:#x},force-raw=on",
            p.display()
        ));
        if let Some(c) = cases {
            if c.len() > CASES_LEN {
                return Err(FirmwareError::Qemu(format!(
                    "the case blob is {} bytes, the board holds {CASES_LEN}",
                    c.len()
                )));
            }
            let p = write("cases.bin", c)?;
            cmd.arg("-device").arg(format!(
                "loader,file={},addr={CASES:#x},force-raw=on",
                p.display()
            ));
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| FirmwareError::io(format!("cannot start {QEMU}"), e))?;
        let mut stdout = child
            .stdout
            .take()
            .ok_or_else(|| FirmwareError::Qemu("no stdout".into()))?;
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 1 << 16];
            while let Ok(n) = stdout.read(&mut buf) {
                if n == 0 || tx.send(buf[..n].to_vec()).is_err() {
                    break;
                }
            }
        });
        Ok(Board {
            stdin: child.stdin.take(),
            child,
            monitor,
            rx,
            _scratch: scratch,
        })
    }

    /// Resets the board (QEMU's `system_reset`): the firmware boots again from its flash,
    /// its RAM state lost.
    pub fn reset(&mut self) -> Result<(), FirmwareError> {
        use std::os::unix::net::UnixStream;
        let mut m = UnixStream::connect(&self.monitor).map_err(|e| {
            FirmwareError::io(format!("QEMU monitor {}", self.monitor.display()), e)
        })?;
        m.write_all(b"system_reset\n")
            .map_err(|e| FirmwareError::io("QEMU monitor".into(), e))?;
        // the monitor echoes the command, then prompts again once it has run it
        m.set_read_timeout(Some(Duration::from_secs(5)))
            .map_err(|e| FirmwareError::io("QEMU monitor".into(), e))?;
        let mut seen = Vec::new();
        let mut buf = [0u8; 256];
        let done = |s: &[u8]| {
            String::from_utf8_lossy(s)
                .split_once("system_reset")
                .is_some_and(|(_, after)| after.contains("(qemu)"))
        };
        while !done(&seen) {
            match m.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => seen.extend_from_slice(&buf[..n]),
            }
        }
        Ok(())
    }

    pub fn write(&mut self, bytes: &[u8]) -> Result<(), FirmwareError> {
        let stdin = self
            .stdin
            .as_mut()
            .ok_or_else(|| FirmwareError::Qemu("board input closed".into()))?;
        stdin
            .write_all(bytes)
            .and_then(|_| stdin.flush())
            .map_err(|e| {
                FirmwareError::Qemu(format!(
                    "writing to the board: {e} ({})",
                    self.exit_status()
                ))
            })
    }

    /// The next bytes from the board; `None` once it has exited (or after the timeout).
    pub fn read(&mut self, timeout: Duration) -> Option<Vec<u8>> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Everything the board prints until it exits (golden mode).
    pub fn read_to_end(mut self, timeout: Duration) -> Result<(Vec<u8>, bool), FirmwareError> {
        drop(self.stdin.take());
        let mut out = Vec::new();
        let deadline = std::time::Instant::now() + timeout;
        while let Some(chunk) =
            self.read(deadline.saturating_duration_since(std::time::Instant::now()))
        {
            out.extend_from_slice(&chunk);
        }
        let ok = self.child.wait().map(|s| s.success()).unwrap_or(false);
        Ok((out, ok))
    }

    fn exit_status(&mut self) -> String {
        match self.child.try_wait() {
            Ok(Some(s)) => format!("QEMU exited: {s}"),
            _ => "QEMU still running".into(),
        }
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The firmware on the emulated board as the link's [`Transport`]: its UART's bytes.
pub struct QemuFirmware {
    board: Board,
    pub bytes_sent: usize,
}

impl QemuFirmware {
    /// Boots the firmware with `model` in its external flash, planning as `planning`.
    pub fn boot(elf: &Path, model: &[u8], planning: Planning) -> Result<Self, FirmwareError> {
        let board = Board::boot(elf, &psram_image(model, planning)?, None)?;
        Ok(QemuFirmware {
            board,
            bytes_sent: 0,
        })
    }
}

impl Transport for QemuFirmware {
    fn reset_firmware(&mut self) -> bool {
        self.board.reset().is_ok()
    }

    fn send(&mut self, bytes: &[u8]) -> Result<(), LinkError> {
        self.bytes_sent += bytes.len();
        self.board
            .write(bytes)
            .map_err(|e| LinkError::Transport(e.to_string()))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, LinkError> {
        match self.board.rx.recv_timeout(timeout) {
            Ok(b) => Ok(Some(b)),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => Ok(None),
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                Err(LinkError::Transport(format!(
                    "the emulated firmware's output closed ({})",
                    self.board.exit_status()
                )))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_qemu_or_firmware_names_the_command_to_run() {
        let e = check_ready_with(
            Some(std::ffi::OsStr::new("/nonexistent")),
            Path::new("/nonexistent/sf-mcu"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("qemu-system-arm not found")
                && e.contains("apt-get install qemu-system-arm"),
            "{e}"
        );
        let e = check_ready_with(None, Path::new("/nonexistent/sf-mcu"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("apt-get install qemu-system-arm"), "{e}");
        // a directory holding a file named qemu-system-arm passes the first check
        let dir = Scratch::new().unwrap();
        std::fs::write(dir.0.join(QEMU), b"").unwrap();
        let e = check_ready_with(Some(dir.0.as_os_str()), Path::new("/nonexistent/sf-mcu"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("firmware not built")
                && e.contains("(cd firmware-sim/mcu && cargo build --release)")
                && e.contains("rustup target add thumbv7em-none-eabihf"),
            "{e}"
        );
        let elf = dir.0.join("sf-mcu");
        std::fs::write(&elf, b"").unwrap();
        assert!(check_ready_with(Some(dir.0.as_os_str()), &elf).is_ok());
    }

    #[test]
    fn the_psram_image_is_header_then_model_and_refuses_what_does_not_fit() {
        let det = Planning::One(Sampling::Deterministic);
        let img = psram_image(
            &[1, 2, 3],
            Planning::One(Sampling::Sampled {
                seed: 0x1_0000_0002,
            }),
        )
        .unwrap();
        assert_eq!(
            img,
            [3, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 1, 2, 3]
        );
        assert_eq!(
            &psram_image(&[9], det).unwrap()[..8],
            &[1, 0, 0, 0, 0, 0, 0, 0]
        );
        let best = psram_image(
            &[9],
            Planning::Best {
                seed: 7,
                samples: 32,
            },
        )
        .unwrap();
        assert_eq!(&best[4..12], &[2, 0, 32, 0, 7, 0, 0, 0]);
        assert!(psram_image(
            &[9],
            Planning::Best {
                seed: 7,
                samples: 1 << 16
            }
        )
        .is_err());
        let e = psram_image(&vec![0; PSRAM_LEN - MODEL_HEADER + 1], det)
            .unwrap_err()
            .to_string();
        assert!(e.contains("16 MiB PSRAM"), "{e}");
        assert!(psram_image(&vec![0; PSRAM_LEN - MODEL_HEADER], det).is_ok());
    }
}
