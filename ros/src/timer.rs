//! The clocks a node shell runs its machines on, and a deadline timer on either, precise to tens
//! of microseconds, that waits inside the async event loop (a `timerfd` watched by tokio): a
//! lockstep node's machines run on CLOCK_MONOTONIC (no step of the system clock moves their
//! timeouts), a real-time node's on CLOCK_REALTIME (the clock the messages' stamps are on, which
//! every process of a host shares). Tokio's own timer rounds every sleep up to its 1 ms wheel and epoll's
//! millisecond timeout: measured on this machine, a node asking for a 1 ms period got one of
//! about 3.7 ms (the plant sent 270 of its 1,000 measurements per second). A thread sleep for
//! the last stretch is precise but deaf: messages arriving meanwhile wait for the tick after.
//! rclcpp's timers are precise in the same way (a waitset with a nanosecond timeout).

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

use tokio::io::unix::AsyncFd;

/// A clock, read as seconds (`f64`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// CLOCK_MONOTONIC: seconds since boot; never steps.
    Monotonic,
    /// CLOCK_REALTIME: seconds since the UNIX epoch.
    Realtime,
}

impl Clock {
    fn id(self) -> libc::clockid_t {
        match self {
            Clock::Monotonic => libc::CLOCK_MONOTONIC,
            Clock::Realtime => libc::CLOCK_REALTIME,
        }
    }

    /// The time now [s].
    pub fn now(self) -> f64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: the pointer is valid for the call; both clocks exist on every Linux.
        unsafe { libc::clock_gettime(self.id(), &mut ts) };
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    }
}

/// One deadline at a time, on a [`Clock`] (CLOCK_REALTIME unless made with [`WallTimer::on`]).
pub struct WallTimer {
    fd: AsyncFd<OwnedFd>,
    armed: Option<f64>,
}

impl WallTimer {
    /// A timer on CLOCK_REALTIME. Needs a tokio runtime with I/O enabled.
    pub fn new() -> io::Result<WallTimer> {
        WallTimer::on(Clock::Realtime)
    }

    /// A timer on `clock`. Needs a tokio runtime with I/O enabled.
    pub fn on(clock: Clock) -> io::Result<WallTimer> {
        // SAFETY: timerfd_create takes no pointers; a non-negative result is a new descriptor we own.
        let raw = unsafe { libc::timerfd_create(clock.id(), libc::TFD_NONBLOCK | libc::TFD_CLOEXEC) };
        if raw < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `raw` is a valid descriptor nobody else owns.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        if tokio::runtime::Handle::try_current().is_err() {
            return Err(io::Error::other("a WallTimer needs a tokio runtime with I/O enabled"));
        }
        // SAFETY: the OwnedFd keeps the descriptor open, and its as_raw_fd returns the same one,
        // for as long as the AsyncFd owns it.
        let fd = unsafe { AsyncFd::register_with_interest(fd, tokio::io::Interest::READABLE) }
            .map_err(|e| e.into_parts().1)?;
        Ok(WallTimer { fd, armed: None })
    }

    /// Arms the timer for `deadline`; a deadline already past expires at once. Setting the
    /// deadline already armed does nothing.
    pub fn set(&mut self, deadline: f64) -> io::Result<()> {
        if self.armed == Some(deadline) {
            return Ok(());
        }
        // it_value zero would disarm the timer: the earliest deadline is 1 ns after the epoch.
        let d = deadline.clamp(1e-9, 1e12);
        let secs = d.floor();
        let value = libc::timespec {
            tv_sec: secs as libc::time_t,
            tv_nsec: (((d - secs) * 1e9) as libc::c_long).clamp(0, 999_999_999),
        };
        let spec = libc::itimerspec { it_interval: libc::timespec { tv_sec: 0, tv_nsec: 0 }, it_value: value };
        // SAFETY: both pointers are valid for the call; the descriptor is ours.
        let r =
            unsafe { libc::timerfd_settime(self.fd.as_raw_fd(), libc::TFD_TIMER_ABSTIME, &spec, std::ptr::null_mut()) };
        if r < 0 {
            return Err(io::Error::last_os_error());
        }
        self.armed = Some(deadline);
        Ok(())
    }

    /// The deadline armed, if it has not expired yet (as far as `expired` has seen).
    pub fn armed(&self) -> Option<f64> {
        self.armed
    }

    /// Completes when the armed deadline has passed. Cancel-safe: dropped before it completes,
    /// it loses nothing (the expiry stays readable).
    pub async fn expired(&mut self) -> io::Result<()> {
        loop {
            let mut ready = self.fd.readable().await?;
            let r = ready.try_io(|fd| {
                let mut ticks = [0u8; 8];
                // SAFETY: reads at most 8 bytes into an 8-byte buffer from our descriptor.
                let n = unsafe { libc::read(fd.as_raw_fd(), ticks.as_mut_ptr().cast(), ticks.len()) };
                if n < 0 {
                    Err(io::Error::last_os_error())
                } else {
                    Ok(())
                }
            });
            if let Ok(r) = r {
                r?;
                self.armed = None;
                return Ok(());
            }
        }
    }
}

/// The timer a node shell waits on, by the clock of its machines: a lockstep machine on tokio's
/// timer (a millisecond wheel, deadlines rounded up: the adaptive retransmission's 1 ms floor was
/// tuned on it, and with a precise timer a loaded machine resent rounds that were on their way:
/// 39-93 rounds resent per 4,001 against 3-38, `nash_bench distributed` in one window), a real-time
/// machine on a precise [`WallTimer`] (a millisecond late is most of a 500 Hz period).
pub enum Timer {
    Tokio { sleep: std::pin::Pin<Box<tokio::time::Sleep>>, armed: Option<f64> },
    Precise(WallTimer),
}

impl Timer {
    /// The timer for machines on `clock` (CLOCK_MONOTONIC is the clock of tokio's `Instant`).
    pub fn for_clock(clock: Clock) -> io::Result<Timer> {
        Ok(match clock {
            Clock::Monotonic => {
                Timer::Tokio { sleep: Box::pin(tokio::time::sleep(std::time::Duration::ZERO)), armed: None }
            }
            Clock::Realtime => Timer::Precise(WallTimer::on(Clock::Realtime)?),
        })
    }

    /// Arms the timer for `deadline` on its clock; a deadline already past expires at once.
    pub fn set(&mut self, deadline: f64) -> io::Result<()> {
        match self {
            Timer::Tokio { sleep, armed } => {
                if *armed != Some(deadline) {
                    let wait = (deadline - Clock::Monotonic.now()).clamp(0.0, 3.2e7);
                    let at = tokio::time::Instant::now() + std::time::Duration::from_secs_f64(wait);
                    sleep.as_mut().reset(at);
                    *armed = Some(deadline);
                }
                Ok(())
            }
            Timer::Precise(t) => t.set(deadline),
        }
    }

    /// Completes when the armed deadline has passed. Cancel-safe.
    pub async fn expired(&mut self) -> io::Result<()> {
        match self {
            Timer::Tokio { sleep, armed } => {
                sleep.as_mut().await;
                *armed = None;
                Ok(())
            }
            Timer::Precise(t) => t.expired().await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall() -> f64 {
        Clock::Realtime.now()
    }

    #[tokio::test]
    async fn never_expires_before_its_deadline() {
        let mut t = WallTimer::new().unwrap();
        let mut late = Vec::new();
        for _ in 0..200 {
            let d = wall() + 3e-4;
            t.set(d).unwrap();
            t.expired().await.unwrap();
            let now = wall();
            assert!(now >= d, "woke {} µs early", (d - now) * 1e6);
            late.push(now - d);
        }
        late.sort_by(f64::total_cmp);
        // Printed, not asserted (a shared machine: its lateness is a measurement, not a property).
        println!("lateness: median {:.0} µs, max {:.0} µs", late[100] * 1e6, late[199] * 1e6);
    }

    #[tokio::test]
    async fn a_monotonic_timer_waits_on_the_monotonic_clock() {
        let mut t = WallTimer::on(Clock::Monotonic).unwrap();
        let d = Clock::Monotonic.now() + 2e-3;
        t.set(d).unwrap();
        tokio::time::timeout(std::time::Duration::from_secs(1), t.expired()).await.unwrap().unwrap();
        assert!(Clock::Monotonic.now() >= d);
        // Far below the epoch's seconds: a deadline on the wrong clock would have fired at once
        // or never.
        assert!(Clock::Monotonic.now() < Clock::Realtime.now() - 1e6);
    }

    #[tokio::test]
    async fn a_past_deadline_expires_at_once_and_rearming_replaces_the_deadline() {
        let mut t = WallTimer::new().unwrap();
        t.set(wall() - 1.0).unwrap();
        tokio::time::timeout(std::time::Duration::from_secs(1), t.expired()).await.unwrap().unwrap();
        assert_eq!(t.armed(), None);
        t.set(wall() + 3600.0).unwrap();
        let d = wall() + 1e-3;
        t.set(d).unwrap();
        tokio::time::timeout(std::time::Duration::from_secs(1), t.expired()).await.unwrap().unwrap();
        assert!(wall() >= d);
    }
}
