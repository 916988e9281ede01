//! The liveliness lease's rules that every process keeps, pure so that the
//! in-process test bed keeps them too: the default lease, and the
//! [`PauseDetector`] by which a process notices that it was stopped for so long
//! that the others have declared it dead.

use std::time::Duration;

/// The default liveliness lease of every process (`--lease-ms`): a hung peer is
/// declared dead this long after it stopped answering.
pub const DEFAULT_LEASE: Duration = Duration::from_millis(1000);

/// Notices that this process was stopped (SIGSTOP, a frozen machine) for longer
/// than twice the liveliness lease: by then the others have declared it dead
/// and gone on without it, so it must not carry on as if nothing happened.
/// (Twice, because a busy machine can hold a process's runtime for about one
/// lease without anyone declaring it dead.) Pure: give it the time of each of a
/// regular timer's ticks (`bus::PauseGuard` is that timer).
#[derive(Debug, Clone)]
pub struct PauseDetector {
    last: Option<Duration>,
    limit: Duration,
}

impl PauseDetector {
    /// A detector for a process announcing `lease_ms`.
    pub fn new(lease_ms: u64) -> PauseDetector {
        PauseDetector {
            last: None,
            limit: Duration::from_millis(2 * lease_ms.max(100)),
        }
    }

    /// The longest gap between ticks that is no pause: twice the lease.
    pub fn limit(&self) -> Duration {
        self.limit
    }

    /// One tick at `now`: `Err(gap)` if the last tick was longer than the limit
    /// ago. The first tick only starts the clock.
    pub fn tick(&mut self, now: Duration) -> Result<(), Duration> {
        let gap = self.last.map(|l| now.saturating_sub(l));
        self.last = Some(now);
        match gap {
            Some(g) if g > self.limit => Err(g),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pause_longer_than_twice_the_lease_is_noticed_once() {
        let mut p = PauseDetector::new(1000);
        let ms = Duration::from_millis;
        assert_eq!(p.tick(ms(0)), Ok(()));
        assert_eq!(p.tick(ms(100)), Ok(()));
        // A busy machine holding the runtime for a lease is no pause.
        assert_eq!(p.tick(ms(1100)), Ok(()));
        assert_eq!(p.tick(ms(3200)), Err(ms(2100)));
        assert_eq!(p.tick(ms(3300)), Ok(()));
    }
}
