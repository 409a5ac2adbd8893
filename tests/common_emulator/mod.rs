//! `smagrip mcu-emulator` as a child process on a real pseudo-terminal, with
//! its fault-injection control socket (tests/serial.rs, tests/dashboard.rs).

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

pub struct Emulator {
    child: Child,
    pub link: PathBuf,
    pub control: PathBuf,
}

impl Emulator {
    pub fn start(dir: &Path, extra: &[&str]) -> Emulator {
        let link = dir.join("ttyMCU");
        let control = dir.join("mcu.ctl");
        let _ = std::fs::remove_file(&link);
        let child = Command::new(env!("CARGO_BIN_EXE_smagrip"))
            .args([
                "mcu-emulator",
                "--link",
                link.to_str().unwrap(),
                "--control",
                control.to_str().unwrap(),
            ])
            .args(extra)
            .env("SMAGRIP_LOG", "warn")
            .spawn()
            .expect("start the emulator");
        let deadline = Instant::now() + Duration::from_secs(10);
        while !(link.exists() && control.exists()) {
            assert!(Instant::now() < deadline, "emulator did not create its pty");
            std::thread::sleep(Duration::from_millis(20));
        }
        Emulator {
            child,
            link,
            control,
        }
    }

    #[allow(dead_code)]
    pub fn control(&self, line: &str) {
        use std::io::Write;
        let mut s = std::os::unix::net::UnixStream::connect(&self.control).unwrap();
        writeln!(s, "{line}").unwrap();
    }

    /// Unplug: the process dies and, as udev removes /dev/ttyACM0, its device
    /// link goes too (otherwise the freed /dev/pts number could be handed to
    /// another test's emulator and the host would reconnect to the wrong MCU).
    #[allow(dead_code)]
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = std::fs::remove_file(&self.link);
        let _ = self.child.wait();
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.kill();
    }
}
