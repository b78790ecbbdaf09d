//! Stream time: pacing a source and stamping its poses.
//!
//! Stream time 0 is the moment the first pose is due (after waiting for clients), so a
//! header timestamp is the wall clock time the pose was due. A paced source sends each
//! pose when due; one that falls behind (a slow machine, a stalled live input) catches
//! up, its late poses stamped no earlier than one period before they are sent, and
//! after more than a second behind it is re-timed from the present. Timestamps stay
//! within one period of the wall clock and strictly increase, across replays too.
//! Unpaced, a capture's poses carry their frame times and other poses the time they
//! were produced. A replayed recording ([`Pace::Recorded`]) is stamped with its recorded
//! times (shifted only after a stall of more than a second), however late it is sent.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Longest a wait goes without looking at the stop flag.
pub(crate) const STOP_POLL: Duration = Duration::from_millis(50);

/// A paced source that falls behind sends its late poses at once to catch up, stamped
/// no more than one period before the present; beyond this lag it is re-timed from the
/// present instead (a stalled machine or input does not end in a burst that would
/// overflow the clients' queues).
const MAX_CATCH_UP_S: f64 = 1.0;

/// How a source is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// As fast as it comes: stamped with its own frame time (captures) or the clock.
    Unpaced,
    /// Item `k` at `k / rate` (re-timed when late).
    RateHz(f64),
    /// At the items' own frame times (captures).
    FrameTime,
    /// At the items' own times, and stamped with exactly those times even when sent
    /// late (a replayed recording: its relative timing is the data, not the moment a
    /// loaded machine got round to sending it).
    Recorded,
}

impl Pace {
    /// The pace for `--rate-hz` (`None`: `default`; 0: unpaced).
    pub fn from_rate(rate_hz: Option<f64>, default: Pace) -> Self {
        match rate_hz {
            None => default,
            Some(r) if r > 0.0 => Self::RateHz(r),
            Some(_) => Self::Unpaced,
        }
    }
}

/// Stream time of each item, and the wait until it is due.
pub(crate) struct Clock {
    pace: Pace,
    /// The instant of stream time 0 and its Unix time.
    start: Option<(Instant, f64)>,
    /// Frame time of the first item (stream time 0).
    first_own_s: f64,
    /// Source time of the previous item.
    last_source_s: f64,
    /// Lateness absorbed so far (paced sources).
    shift_s: f64,
    k: u64,
}

impl Clock {
    pub(crate) fn new(pace: Pace) -> Self {
        Self {
            pace,
            start: None,
            first_own_s: 0.0,
            last_source_s: 0.0,
            shift_s: 0.0,
            k: 0,
        }
    }

    /// Waits until the next item is due and returns its stream time; `own_s` is its own
    /// frame time, if it has one. `None` if stopped.
    pub(crate) fn next(&mut self, own_s: Option<f64>, stop: &AtomicBool) -> Option<f64> {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        let (start, _) = *self.start.get_or_insert_with(|| {
            self.first_own_s = own_s.unwrap_or(0.0);
            let unix_s = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            (Instant::now(), unix_s)
        });
        let k = self.k;
        self.k += 1;
        let (source_s, period_s) = match (self.pace, own_s) {
            (Pace::RateHz(r), _) => (k as f64 / r, 1.0 / r),
            (_, Some(t)) => {
                let s = t - self.first_own_s;
                (s, s - self.last_source_s)
            }
            // No time of its own and no pace: the clock.
            (_, None) => return Some(start.elapsed().as_secs_f64()),
        };
        self.last_source_s = source_s;
        if self.pace == Pace::Unpaced {
            return Some(source_s);
        }
        let mut due_s = source_s + self.shift_s;
        let late_s = start.elapsed().as_secs_f64() - due_s;
        if late_s > MAX_CATCH_UP_S {
            self.shift_s += late_s;
            due_s += late_s;
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now_s = start.elapsed().as_secs_f64();
            if now_s >= due_s {
                if self.pace == Pace::Recorded {
                    return Some(due_s);
                }
                // Catching up, the pose is stamped no earlier than one period before now.
                return Some(due_s.max(now_s - period_s));
            }
            std::thread::sleep(Duration::from_secs_f64(due_s - now_s).min(STOP_POLL));
        }
    }

    pub(crate) fn epoch_unix_s(&self) -> Option<f64> {
        self.start.map(|(_, unix_s)| unix_s)
    }
}

#[cfg(test)]
mod recorded_tests {
    use super::*;

    /// Regression (CI under load): a replayed frame sent 30 ms late kept its recorded
    /// stamp only to within one period; a recording's stamps are its own times.
    #[test]
    fn issue16_a_late_replayed_frame_keeps_its_recorded_stamp() {
        let stop = AtomicBool::new(false);
        let mut recorded = Clock::new(Pace::Recorded);
        let mut frame_time = Clock::new(Pace::FrameTime);
        assert_eq!(recorded.next(Some(10.0), &stop), Some(0.0));
        assert!(frame_time.next(Some(10.0), &stop).is_some());
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(recorded.next(Some(10.001), &stop), Some(10.001 - 10.0));
        let live = frame_time.next(Some(10.001), &stop).unwrap();
        assert!(
            live > 0.02,
            "FrameTime stamps a late frame near the clock: {live}"
        );
    }
}
