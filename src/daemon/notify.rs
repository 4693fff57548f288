//! Telling systemd how the daemon is doing: READY, STATUS and the watchdog (`Type=notify`).
//!
//! Outside systemd (no `NOTIFY_SOCKET`) every call is a no-op. The watchdog is fed only while
//! the capture path shows life (frames arrive, or a lost camera is being retried), so a wedged
//! capture or pipeline thread gets the service restarted, but an unplugged camera does not.

use std::time::{Duration, Instant};

/// The daemon's side of `sd_notify`.
#[derive(Debug)]
pub struct Notifier {
    enabled: bool,
    watchdog: Option<Duration>,
    last_ping: Option<Instant>,
    last_status: String,
}

impl Notifier {
    /// Reads the environment systemd set up.
    pub fn from_env() -> Self {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some();
        let mut usec = 0;
        let watchdog = (enabled && sd_notify::watchdog_enabled(false, &mut usec))
            .then(|| Duration::from_micros(usec));
        Self {
            enabled,
            watchdog,
            last_ping: None,
            last_status: String::new(),
        }
    }

    /// The watchdog interval systemd asked for, if any.
    pub fn watchdog(&self) -> Option<Duration> {
        self.watchdog
    }

    /// Says the socket is bound and the source open.
    pub fn ready(&mut self, status: &str) {
        self.send(&[
            sd_notify::NotifyState::Ready,
            sd_notify::NotifyState::Status(status),
        ]);
        self.last_status = status.to_string();
    }

    /// Updates the status line `systemctl status` shows (only when it changed).
    pub fn status(&mut self, status: &str) {
        if status != self.last_status {
            self.send(&[sd_notify::NotifyState::Status(status)]);
            self.last_status = status.to_string();
        }
    }

    /// Feeds the watchdog if `alive` and half its interval has passed.
    pub fn tick(&mut self, alive: bool) {
        let Some(w) = self.watchdog else { return };
        if alive && self.last_ping.is_none_or(|t| t.elapsed() >= w / 2) {
            self.send(&[sd_notify::NotifyState::Watchdog]);
            self.last_ping = Some(Instant::now());
        }
    }

    /// Says the daemon is shutting down.
    pub fn stopping(&mut self) {
        self.send(&[sd_notify::NotifyState::Stopping]);
    }

    fn send(&self, states: &[sd_notify::NotifyState]) {
        if self.enabled
            && let Err(e) = sd_notify::notify(false, states)
        {
            tracing::warn!("sd_notify: {e}");
        }
    }
}
