//! A pseudo-terminal for the MCU emulator: the emulator holds the master side,
//! the host opens the slave (through a symlink at a stable path) exactly as it
//! opens `/dev/ttyACM0`.

use std::fs::File;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};

/// The two ends of a pty in raw mode.
pub struct Pty {
    pub master: File,
    /// Kept open so the master never sees EIO while no host is connected.
    _slave: OwnedFd,
    pub slave_path: PathBuf,
}

fn os_err(what: &str) -> std::io::Error {
    let e = std::io::Error::last_os_error();
    std::io::Error::new(e.kind(), format!("{what}: {e}"))
}

impl Pty {
    /// Another handle on the slave end, for a caller that moves the master elsewhere and must
    /// keep the slave open (a bridge in a test).
    pub fn slave_handle(&self) -> std::io::Result<OwnedFd> {
        self._slave.try_clone()
    }

    /// Open a pty, put it in raw mode, make the master non-blocking and
    /// point `link` at the slave.
    pub fn open(link: &Path) -> std::io::Result<Pty> {
        let (mut master, mut slave) = (-1, -1);
        // SAFETY: openpty writes two fds into the provided ints; null name/termios/winsize are allowed.
        let rc = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        if rc != 0 {
            return Err(os_err("openpty"));
        }
        // SAFETY: both fds were just returned by openpty and are owned by nobody else.
        let (master_file, slave_fd) =
            unsafe { (File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
        // SAFETY: termios calls on a valid tty fd with a zeroed, then filled, struct.
        unsafe {
            let mut t: libc::termios = std::mem::zeroed();
            if libc::tcgetattr(slave, &mut t) != 0 {
                return Err(os_err("tcgetattr"));
            }
            libc::cfmakeraw(&mut t);
            if libc::tcsetattr(slave, libc::TCSANOW, &t) != 0 {
                return Err(os_err("tcsetattr"));
            }
            let flags = libc::fcntl(master, libc::F_GETFL);
            if flags < 0 || libc::fcntl(master, libc::F_SETFL, flags | libc::O_NONBLOCK) < 0 {
                return Err(os_err("fcntl O_NONBLOCK"));
            }
        }
        let slave_path = std::fs::read_link(format!("/proc/self/fd/{slave}"))
            .map_err(|e| std::io::Error::new(e.kind(), format!("slave name: {e}")))?;
        if link.symlink_metadata().is_ok() {
            std::fs::remove_file(link)?;
        }
        if let Some(dir) = link.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        std::os::unix::fs::symlink(&slave_path, link)?;
        Ok(Pty {
            master: master_file,
            _slave: slave_fd,
            slave_path,
        })
    }
}
