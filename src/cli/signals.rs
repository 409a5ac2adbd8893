//! The stop signals of a command that runs until it is told to stop
//! (`serve`, `run`): SIGTERM (systemd, podman, Kubernetes) and SIGINT
//! (Ctrl-C, a script's `kill -INT`), caught from before the command's slow
//! set-up, so a stop asked for while it starts is acted on, not lost.

/// SIGTERM and SIGINT, caught from the moment this is made. Until a handler
/// is installed a signal takes its inherited disposition, and a script's
/// background job starts with SIGINT *ignored*: a `kill -INT` during start-up
/// was lost and the command ran on. (A signal before even this is lost still:
/// CI's shipped-configuration step hung on one, sent within milliseconds of
/// the daemon's start, until each daemon had a log of its own.)
pub(super) struct StopSignals {
    #[cfg(unix)]
    streams: Option<(tokio::signal::unix::Signal, tokio::signal::unix::Signal)>,
}

impl StopSignals {
    pub(super) fn listen() -> StopSignals {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            let streams = match (
                signal(SignalKind::terminate()),
                signal(SignalKind::interrupt()),
            ) {
                (Ok(term), Ok(int)) => Some((term, int)),
                _ => None,
            };
            StopSignals { streams }
        }
        #[cfg(not(unix))]
        StopSignals {}
    }

    /// The first stop signal since [`StopSignals::listen`].
    pub(super) async fn recv(self) {
        #[cfg(unix)]
        if let Some((mut term, mut int)) = self.streams {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
            return;
        }
        let _ = tokio::signal::ctrl_c().await;
    }
}
