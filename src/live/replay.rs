//! Replaying records onto CAN interfaces at their recorded times.
//!
//! Each frame's send time is an absolute deadline on the monotonic clock:
//! `start + (t_log − t_log_first) / speed`, computed from the log's own elapsed time and
//! never from the sum of earlier sleeps, so no drift accumulates however long the log is.
//! The wait is one `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` per frame (with the
//! thread's timer slack set to 1 ns) to [`SPIN_NS`] before the deadline, then a spin on the
//! clock, not a fixed polling tick: frames go out one by one,
//! not in bursts. A late frame is sent at once; later deadlines are unaffected.

use super::socket::{CanIface, IdFilter};
use crate::error::{Error, Result};
use crate::frame::{FrameKind, Record};
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};

/// A monotonic clock in nanoseconds that can sleep until an absolute time.
pub trait Clock {
    fn now(&self) -> u64;
    fn sleep_until(&mut self, t: u64);
}

/// How long before a deadline the wait stops sleeping and spins on the clock (ns). Costs at
/// most this much CPU per frame (6% of a core at 200 frames/s), and takes the scheduler's
/// wake-up latency out of the send time.
pub const SPIN_NS: u64 = 300_000;

/// `CLOCK_MONOTONIC` with absolute-deadline sleeps.
pub struct Monotonic;

impl Monotonic {
    /// The clock, with this thread's timer slack lowered to 1 ns so that wake-ups are not
    /// grouped 50 µs late (the kernel's default slack).
    pub fn new() -> Monotonic {
        let _ = nix::sys::prctl::set_timerslack(1);
        Monotonic
    }
}

impl Default for Monotonic {
    fn default() -> Self {
        Monotonic::new()
    }
}

impl Clock for Monotonic {
    fn now(&self) -> u64 {
        clock_gettime(ClockId::CLOCK_MONOTONIC)
            .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
            .unwrap_or(0)
    }
    fn sleep_until(&mut self, t: u64) {
        // Sleep to SPIN_NS before the deadline, then spin on the clock: a wake-up from a
        // sleep is late by the scheduler's latency, a spin is not.
        if t > self.now() + SPIN_NS {
            let s = t - SPIN_NS;
            let ts = nix::sys::time::TimeSpec::new(
                (s / 1_000_000_000) as libc::time_t,
                (s % 1_000_000_000) as libc::c_long,
            );
            // EINTR: the caller re-checks the clock and its stop flag.
            let _ = clock_nanosleep(
                ClockId::CLOCK_MONOTONIC,
                ClockNanosleepFlags::TIMER_ABSTIME,
                &ts,
            );
        }
        while self.now() < t {
            std::hint::spin_loop();
        }
    }
}

/// Maps log timestamps to absolute deadlines on the monotonic clock.
#[derive(Clone, Debug)]
pub struct Schedule {
    speed: f64,
    skip_gap_ns: Option<u64>,
    origin: Option<u64>,
    prev_log: u64,
    elapsed_log: u64,
    /// Times the schedule was re-synchronised (time going back, or a gap skipped).
    pub resyncs: u64,
}

impl Schedule {
    /// `speed` > 0 scales time (2.0 = twice as fast); with `skip_gap_ns`, a pause in the log
    /// longer than that is skipped (the next frame follows at once, like canplayer `-s`).
    pub fn new(speed: f64, skip_gap_ns: Option<u64>) -> Schedule {
        Schedule {
            speed,
            skip_gap_ns,
            origin: None,
            prev_log: 0,
            elapsed_log: 0,
            resyncs: 0,
        }
    }

    /// Start again at the next frame (a new loop over the log).
    pub fn restart(&mut self) {
        self.origin = None;
    }

    /// The deadline of a frame logged at `t_log` ns. `now` (monotonic ns) is used only at
    /// the first frame, whose deadline it is. Time running backwards in the log is a
    /// re-sync: that frame is due with the previous one.
    pub fn deadline(&mut self, t_log: u64, now: u64) -> u64 {
        let Some(origin) = self.origin else {
            self.origin = Some(now);
            self.prev_log = t_log;
            self.elapsed_log = 0;
            return now;
        };
        match t_log.checked_sub(self.prev_log) {
            Some(d) if self.skip_gap_ns.is_none_or(|g| d <= g) => self.elapsed_log += d,
            _ => self.resyncs += 1,
        }
        self.prev_log = t_log;
        origin + (self.elapsed_log as f64 / self.speed).round() as u64
    }
}

/// A histogram of timing errors with 1 µs bins up to 100 ms.
#[derive(Clone, Debug)]
pub struct LagStats {
    bins: Vec<u32>,
    over: u64,
    pub count: u64,
    pub max_ns: u64,
    sum_ns: u128,
}

impl Default for LagStats {
    fn default() -> Self {
        LagStats {
            bins: vec![0; 100_000],
            over: 0,
            count: 0,
            max_ns: 0,
            sum_ns: 0,
        }
    }
}

impl LagStats {
    pub fn add(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += ns as u128;
        match self.bins.get_mut((ns / 1000) as usize) {
            Some(b) => *b += 1,
            None => self.over += 1,
        }
    }

    /// The `q`-quantile (0..=1) in µs, to the bin (an upper bound within 1 µs).
    pub fn quantile_us(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut acc = 0u64;
        for (i, &b) in self.bins.iter().enumerate() {
            acc += b as u64;
            if acc >= rank {
                return Some(i as u64 + 1);
            }
        }
        Some(self.max_ns.div_ceil(1000))
    }

    pub fn mean_us(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64 / 1000.0
        }
    }
}

/// Counts of one replay.
#[derive(Clone, Debug, Default)]
pub struct ReplayStats {
    pub sent: u64,
    /// Frames of log interfaces with no destination, per interface.
    pub unmapped: BTreeMap<String, u64>,
    /// Frames left out by `--ids`.
    pub filtered: u64,
    /// Error frames in the log (not sent).
    pub error_frames: u64,
    /// How late each frame was sent after its deadline.
    pub lag: LagStats,
}

/// One destination interface.
pub struct Target {
    pub iface: CanIface,
    /// The interface takes CAN FD frames (MTU 72).
    pub fd_capable: bool,
}

/// Sends records to their interfaces at their times.
pub struct Replayer<C: Clock> {
    pub targets: Vec<Target>,
    /// Log interface → target index.
    pub map: HashMap<String, usize>,
    /// Target for log interfaces not in `map` (`None`: skip and count them).
    pub default: Option<usize>,
    /// Send only frames passing one of these (empty: all).
    pub ids: Vec<IdFilter>,
    /// Keep the recorded timing (false: as fast as the interface takes them).
    pub timing: bool,
    pub schedule: Schedule,
    pub clock: C,
    pub stats: ReplayStats,
    /// Name of the log, for messages.
    pub log_name: String,
}

/// Longest single sleep, so that a stop request is seen within this time.
const MAX_NAP_NS: u64 = 100_000_000;

impl<C: Clock> Replayer<C> {
    /// The target index for a log interface.
    pub fn route(&self, channel: &str) -> Option<usize> {
        self.map.get(channel).copied().or(self.default)
    }

    /// Send `rec` at its time. `Ok(false)` when `stop` was raised while waiting.
    pub fn play(&mut self, rec: &Record, stop: &AtomicBool) -> Result<bool> {
        let Some(idx) = self.route(&rec.channel) else {
            *self
                .stats
                .unmapped
                .entry(rec.channel.to_string())
                .or_default() += 1;
            return Ok(true);
        };
        if rec.frame.kind == FrameKind::Error {
            self.stats.error_frames += 1;
            return Ok(true);
        }
        if !self.ids.is_empty() && !self.ids.iter().any(|f| f.matches(&rec.frame)) {
            self.stats.filtered += 1;
            return Ok(true);
        }
        let target = &self.targets[idx];
        if rec.frame.fd && !target.fd_capable {
            return Err(fd_to_classic(&self.log_name, rec, target.iface.name()));
        }
        if self.timing {
            let deadline = self.schedule.deadline(rec.t_ns, self.clock.now());
            loop {
                let now = self.clock.now();
                if now >= deadline {
                    self.stats.lag.add(now - deadline);
                    break;
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(false);
                }
                self.clock.sleep_until(deadline.min(now + MAX_NAP_NS));
            }
        } else if stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        let target = &mut self.targets[idx];
        target.iface.send(&rec.frame).map_err(|e| {
            Error::io(
                format!(
                    "sending to {} (frame {} of {})",
                    target.iface.name(),
                    self.stats.sent + 1,
                    self.log_name
                ),
                e,
            )
        })?;
        self.stats.sent += 1;
        Ok(true)
    }
}

/// The error for an FD frame meant for a classic-MTU interface.
pub fn fd_to_classic(log: &str, rec: &Record, iface: &str) -> Error {
    Error::input(format!(
        "{log}: CAN FD frame (id {:X}, t {:.6} s, interface {}) for {iface}, whose MTU is that of \
         classic CAN; for a vcan: sudo ip link set {iface} mtu 72",
        rec.frame.id,
        rec.t(),
        rec.channel
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::Frame;
    use std::os::fd::OwnedFd;
    use std::os::unix::net::UnixDatagram;
    use std::sync::Arc;
    use std::time::Duration;

    /// A clock that jumps to whatever it is asked to sleep until, recording each wake-up;
    /// `cost` ns pass on every reading (the time a send takes).
    struct FakeClock {
        t: std::cell::Cell<u64>,
        cost: u64,
        wakeups: Vec<u64>,
    }

    impl Clock for FakeClock {
        fn now(&self) -> u64 {
            let t = self.t.get();
            self.t.set(t + self.cost);
            t
        }
        fn sleep_until(&mut self, t: u64) {
            if t > self.t.get() {
                self.t.set(t);
            }
            self.wakeups.push(t);
        }
    }

    #[test]
    fn deadlines_are_absolute_and_do_not_drift() {
        // One hour of frames every 1 ms with 0.7 µs of log jitter: the deadline of the
        // last frame is exactly start + its log time, whatever the lag on the way.
        let mut s = Schedule::new(1.0, None);
        let start = 5_000_000_000;
        assert_eq!(s.deadline(1_700_000_000_000_000_000, start), start);
        let mut last = 0;
        for i in 1..=3_600_000u64 {
            let t = 1_700_000_000_000_000_000 + i * 1_000_000 + (i % 3) * 700;
            // `now` is ignored after the first frame; pass garbage to prove it.
            last = s.deadline(t, 1);
        }
        assert_eq!(last, start + 3_600_000 * 1_000_000);
        assert_eq!(s.resyncs, 0);
    }

    #[test]
    fn speed_scales_time() {
        let mut s = Schedule::new(2.0, None);
        assert_eq!(s.deadline(1_000, 100), 100);
        assert_eq!(s.deadline(1_000 + 10_000_000, 0), 100 + 5_000_000);
        let mut s = Schedule::new(0.5, None);
        s.deadline(0, 0);
        assert_eq!(s.deadline(3_000, 0), 6_000);
    }

    #[test]
    fn gaps_are_skipped_and_backward_time_resyncs() {
        let mut s = Schedule::new(1.0, Some(1_000_000_000));
        assert_eq!(s.deadline(0, 0), 0);
        assert_eq!(s.deadline(500_000_000, 0), 500_000_000);
        // A 10 s pause: skipped, the frame is due with the previous one.
        assert_eq!(s.deadline(10_500_000_000, 0), 500_000_000);
        assert_eq!(s.deadline(10_600_000_000, 0), 600_000_000);
        // Time going back (a multi-bus log's order): due at once, then onwards from there.
        assert_eq!(s.deadline(10_000_000_000, 0), 600_000_000);
        assert_eq!(s.deadline(10_001_000_000, 0), 601_000_000);
        assert_eq!(s.resyncs, 2);
        s.restart();
        assert_eq!(s.deadline(0, 42), 42);
    }

    #[test]
    fn lag_quantiles() {
        let mut l = LagStats::default();
        for us in 1..=100u64 {
            l.add(us * 1000 - 500);
        }
        assert_eq!(l.quantile_us(0.5), Some(50));
        assert_eq!(l.quantile_us(0.99), Some(99));
        assert_eq!(l.quantile_us(1.0), Some(100));
        l.add(1_000_000_000);
        assert_eq!(l.max_ns, 1_000_000_000);
        assert!(LagStats::default().quantile_us(0.5).is_none());
    }

    fn rec(t_ns: u64, ch: &str, f: Frame) -> Record {
        Record {
            t_ns,
            channel: Arc::from(ch),
            frame: f,
            dir: None,
        }
    }

    #[test]
    fn send_loop_over_a_socket_pair() {
        let (a, b) = UnixDatagram::pair().unwrap();
        let (c, d) = UnixDatagram::pair().unwrap();
        let mut rx0 = CanIface::from_fd(OwnedFd::from(b), "vcan0");
        let mut rx1 = CanIface::from_fd(OwnedFd::from(d), "vcan1");
        let mut r = Replayer {
            targets: vec![
                Target {
                    iface: CanIface::from_fd(OwnedFd::from(a), "vcan0"),
                    fd_capable: true,
                },
                Target {
                    iface: CanIface::from_fd(OwnedFd::from(c), "vcan1"),
                    fd_capable: false,
                },
            ],
            map: HashMap::from([("can0".to_string(), 0), ("can1".to_string(), 1)]),
            default: None,
            ids: IdFilter::parse_list("0AA,224,12345").unwrap(),
            timing: true,
            schedule: Schedule::new(1.0, None),
            clock: FakeClock {
                t: std::cell::Cell::new(1_000),
                cost: 10,
                wakeups: Vec::new(),
            },
            stats: ReplayStats::default(),
            log_name: "test.log".into(),
        };
        let stop = AtomicBool::new(false);
        let t0 = 1_700_000_000_000_000_000u64;
        let mut err = Frame::classic(0x4, true, &[0; 8]);
        err.kind = FrameKind::Error;
        let log = [
            rec(t0, "can0", Frame::classic(0x0AA, false, &[1])),
            rec(t0 + 2_000_000, "can1", Frame::classic(0x224, false, &[2])),
            rec(t0 + 2_500_000, "can2", Frame::classic(0x0AA, false, &[3])),
            rec(t0 + 3_000_000, "can0", Frame::classic(0x0BB, false, &[4])),
            rec(t0 + 3_000_000, "can0", err),
            rec(
                t0 + 250_000_000,
                "can0",
                Frame::fd(0x12345, true, &[5; 12], true),
            ),
        ];
        for l in &log {
            assert!(r.play(l, &stop).unwrap());
        }
        assert_eq!(r.stats.sent, 3);
        assert_eq!(r.stats.unmapped.get("can2"), Some(&1));
        assert_eq!(r.stats.filtered, 1);
        assert_eq!(r.stats.error_frames, 1);
        let got0: Vec<Frame> = (0..2)
            .map(|_| {
                rx0.recv(Some(Duration::from_secs(1)))
                    .unwrap()
                    .unwrap()
                    .record
                    .frame
            })
            .collect();
        assert_eq!(got0, vec![log[0].frame, log[5].frame]);
        let got1 = rx1.recv(Some(Duration::from_secs(1))).unwrap().unwrap();
        assert_eq!(got1.record.frame, log[1].frame);
        // Wake-ups at the absolute deadlines (a 250 ms wait in naps of at most 100 ms).
        let start = 1_000;
        assert_eq!(r.clock.wakeups.len(), 4, "{:?}", r.clock.wakeups);
        assert_eq!(r.clock.wakeups[0], start + 2_000_000);
        assert_eq!(*r.clock.wakeups.last().unwrap(), start + 250_000_000);
        assert!(
            r.stats.lag.max_ns <= 10,
            "sent when due: {}",
            r.stats.lag.max_ns
        );
        assert!(
            r.clock.wakeups[1..]
                .windows(2)
                .all(|w| w[1] - w[0] <= MAX_NAP_NS)
        );

        // An FD frame for the classic interface is refused with a clear message.
        let e = r
            .play(
                &rec(
                    t0 + 251_000_000,
                    "can1",
                    Frame::fd(0x12345, true, &[1; 16], false),
                ),
                &stop,
            )
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("CAN FD frame") && e.contains("vcan1") && e.contains("mtu 72"),
            "{e}"
        );

        // A stop request ends a wait.
        stop.store(true, Ordering::Relaxed);
        assert!(
            !r.play(
                &rec(t0 + 900_000_000, "can0", Frame::classic(0x0AA, false, &[])),
                &stop
            )
            .unwrap()
        );
        assert_eq!(r.stats.sent, 3);
    }
}
