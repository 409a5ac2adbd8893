//! A plant that lives in another process: a lab's own simulator (a Python
//! model, an FMU wrapper, a recorded replay) driven in lockstep over its
//! stdin/stdout with the paper's minimal serial protocol.
//!
//! The command is run through `sh -c` with the control period in
//! `SMAGRIP_PERIOD_S` and the test's seed in `SMAGRIP_SEED`. It prints one
//! line right after start — the first measured temperature in °C — and then,
//! for every action index (0–11) the host writes, advances one period under
//! that action and prints the next measurement. Its stderr goes to the log.
//! EOF, a line that is not a finite number, or no answer within
//! [`ANSWER_TIMEOUT`] ends the run with an error naming the line
//! ([`Backend::failure`]); the process is killed when the backend is dropped.
//!
//! Lockstep fits the [`Backend`] contract this way: `actuate` writes the
//! action, the next `poll` waits for the answer. Only offline runs (eval)
//! use it; the daemon's real-time loop never does.

use super::backend::{Backend, BackendError, BackendKind, Sample};
use crate::actions::{Action, Actuation};
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// How long the host waits for each answer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// Why an external plant could not start.
#[derive(Debug, thiserror::Error)]
pub enum ExternalPlantError {
    #[error("cannot start external plant `{command}`: {source}")]
    Spawn {
        command: String,
        source: std::io::Error,
    },
}

/// What the stdout reader thread hands over: one line, or how the stream ended.
enum Line {
    Text(usize, String),
    Eof(usize),
    Error(usize, String),
}

/// The external plant as a backend.
pub struct ExternalBackend {
    command: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<Line>,
    /// An answer is owed: after start, and after every action written.
    awaiting: bool,
    latest: Option<Sample>,
    /// Set once; the run cannot go on.
    failure: Option<String>,
    timeout: Duration,
}

impl ExternalBackend {
    /// Start `command` for a test with this control period and seed.
    pub fn spawn(
        command: &str,
        period_s: f64,
        seed: u64,
    ) -> Result<ExternalBackend, ExternalPlantError> {
        let mut cmd = Command::new("sh");
        cmd.arg("-c").arg(command);
        // Its own process group, so that ending the run ends whatever `sh`
        // started (a pipeline, a Python process) too.
        #[cfg(unix)]
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let mut child = cmd
            .env("SMAGRIP_PERIOD_S", format!("{period_s}"))
            .env("SMAGRIP_SEED", seed.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| ExternalPlantError::Spawn {
                command: command.to_owned(),
                source,
            })?;
        let (tx, lines) = mpsc::sync_channel(64);
        if let Some(stdout) = child.stdout.take() {
            std::thread::spawn(move || {
                let mut number = 0;
                for line in BufReader::new(stdout).lines() {
                    number += 1;
                    let msg = match line {
                        Ok(text) => Line::Text(number, text),
                        Err(e) => Line::Error(number, e.to_string()),
                    };
                    let stop = matches!(msg, Line::Error(..));
                    if tx.send(msg).is_err() || stop {
                        return;
                    }
                }
                let _ = tx.send(Line::Eof(number));
            });
        }
        if let Some(stderr) = child.stderr.take() {
            let name = command.to_owned();
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    tracing::info!(target: "smagrip::external_plant", plant = %name, "{line}");
                }
            });
        }
        Ok(ExternalBackend {
            command: command.to_owned(),
            stdin: child.stdin.take(),
            child,
            lines,
            awaiting: true,
            latest: None,
            failure: None,
            timeout: ANSWER_TIMEOUT,
        })
    }

    /// Wait for answers this long instead of [`ANSWER_TIMEOUT`] (tests).
    pub fn with_timeout(mut self, timeout: Duration) -> ExternalBackend {
        self.timeout = timeout;
        self
    }

    fn fail(&mut self, why: String) -> BackendError {
        let msg = format!("external plant `{}`: {why}", self.command);
        tracing::error!("{msg}");
        self.failure.get_or_insert(msg.clone());
        self.stdin = None;
        BackendError::Disconnected(msg)
    }

    fn read_answer(&mut self) -> Result<f64, BackendError> {
        match self.lines.recv_timeout(self.timeout) {
            Ok(Line::Text(n, text)) => match text.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(v) => Err(self.fail(format!("line {n} is not a finite temperature: {v}"))),
                Err(_) => Err(self.fail(format!(
                    "line {n} is not a temperature in °C: {:?}",
                    truncate(&text)
                ))),
            },
            Ok(Line::Eof(n)) => {
                let note = self.exit_note();
                Err(self.fail(format!(
                    "its output ended after line {n} while an answer was due{note}"
                )))
            }
            Ok(Line::Error(n, e)) => Err(self.fail(format!("reading line {n}: {e}"))),
            Err(mpsc::RecvTimeoutError::Timeout) => {
                Err(self.fail(format!("no answer within {} s", self.timeout.as_secs_f64())))
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let note = self.exit_note();
                Err(self.fail(format!("its output closed{note}")))
            }
        }
    }

    fn exit_note(&mut self) -> String {
        // Give a process that closed its output a moment to be reaped.
        for _ in 0..20 {
            if let Ok(Some(status)) = self.child.try_wait() {
                return format!(" (it exited: {status})");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        String::new()
    }
}

fn truncate(s: &str) -> String {
    s.chars().take(80).collect()
}

impl Backend for ExternalBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::External
    }

    fn poll(&mut self, _t_s: f64) -> Result<Option<Sample>, BackendError> {
        if let Some(f) = &self.failure {
            return Err(BackendError::Disconnected(f.clone()));
        }
        if self.awaiting {
            let temp_c = self.read_answer()?;
            self.awaiting = false;
            self.latest = Some(Sample {
                temp_c,
                adc_counts: None,
                age_s: 0.0,
                applied: None,
            });
        }
        Ok(self.latest)
    }

    fn actuate(&mut self, actuation: Actuation) -> Result<(), BackendError> {
        if let Some(f) = &self.failure {
            return Err(BackendError::Disconnected(f.clone()));
        }
        let Some(action) = Action::from_actuation(actuation) else {
            return Err(BackendError::Unsupported(format!(
                "{} % duty with the fan {} (not one of the 12 actions)",
                actuation.duty_pct,
                if actuation.fan { "on" } else { "off" }
            )));
        };
        let written = match self.stdin.as_mut() {
            Some(stdin) => writeln!(stdin, "{}", action.index()).and_then(|_| stdin.flush()),
            None => Err(std::io::Error::other("its input is closed")),
        };
        if let Err(e) = written {
            return Err(self.fail(format!("cannot send action {}: {e}", action.index())));
        }
        self.awaiting = true;
        Ok(())
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }
}

impl Drop for ExternalBackend {
    fn drop(&mut self) {
        self.stdin = None;
        #[cfg(unix)]
        if let Ok(pgid) = i32::try_from(self.child.id()) {
            // SAFETY: signalling the process group this backend created
            // (process_group(0) made the child its leader).
            unsafe {
                libc::kill(-pgid, libc::SIGKILL);
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shell_plant_answers_in_lockstep_and_its_mistakes_are_named() {
        // Prints 20, then 20 + the action index for each action.
        let plant = "echo 20.0; while read a; do echo \"$((20 + a))\"; done";
        let mut b = ExternalBackend::spawn(plant, 0.5, 3).unwrap();
        assert_eq!(b.poll(0.0).unwrap().unwrap().temp_c, 20.0);
        b.actuate(Action::heat_level(4).actuation()).unwrap();
        assert_eq!(b.poll(0.5).unwrap().unwrap().temp_c, 24.0);
        // No action written: poll returns the same sample without waiting.
        assert_eq!(b.poll(0.5).unwrap().unwrap().temp_c, 24.0);
        assert!(b.failure().is_none());

        let mut bad = ExternalBackend::spawn("echo 21; read a; echo hot", 0.5, 3).unwrap();
        bad.poll(0.0).unwrap();
        bad.actuate(Action::OFF.actuation()).unwrap();
        let err = bad.poll(0.5).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("hot"), "{err}");
        assert!(bad.failure().is_some());

        let mut gone = ExternalBackend::spawn("echo 21; exit 3", 0.5, 3).unwrap();
        gone.poll(0.0).unwrap();
        let _ = gone.actuate(Action::OFF.actuation());
        let err = gone.poll(0.5).unwrap_err().to_string();
        assert!(
            err.contains("ended after line 1") || err.contains("cannot send"),
            "{err}"
        );

        let mut mute = ExternalBackend::spawn("sleep 5", 0.5, 3)
            .unwrap()
            .with_timeout(Duration::from_millis(200));
        let err = mute.poll(0.0).unwrap_err().to_string();
        assert!(err.contains("no answer within"), "{err}");

        let mut nan = ExternalBackend::spawn("echo NaN", 0.5, 3).unwrap();
        let err = nan.poll(0.0).unwrap_err().to_string();
        assert!(err.contains("not a finite temperature"), "{err}");
    }

    #[test]
    fn the_environment_carries_period_and_seed() {
        let mut b = ExternalBackend::spawn(
            "awk -v p=\"$SMAGRIP_PERIOD_S\" -v s=\"$SMAGRIP_SEED\" 'BEGIN { print p * 100 + s }'",
            0.25,
            7,
        )
        .unwrap();
        assert_eq!(b.poll(0.0).unwrap().unwrap().temp_c, 32.0);
    }
}
