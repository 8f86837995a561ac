//! Brake actuator k/(τs + 1)·e^(−sT) (paper Eq. 6): the commanded pressure passes through a
//! transport delay T and then a first-order lag τ; the brake torque is T_b = k_b·p.
//!
//! The lag is a state of the plant ([`super::plant::State::p`]), integrated with RK4 together
//! with the wheel; this module holds the exact delay line for a piecewise-constant command
//! (the PID output, held between controller samples) and the delayed ramp command.

use std::collections::VecDeque;

/// Transport delay of a piecewise-constant signal: a value commanded at t is seen at t + T.
#[derive(Clone, Debug, PartialEq)]
pub struct DelayLine {
    delay: f64,
    pending: VecDeque<(f64, f64)>,
    current: f64,
}

impl DelayLine {
    /// A delay line of `delay` seconds whose output starts at `initial`.
    pub fn new(delay: f64, initial: f64) -> DelayLine {
        DelayLine {
            delay,
            pending: VecDeque::new(),
            current: initial,
        }
    }

    /// Command `u` at time `t`; it reaches the output at `t + delay`.
    pub fn push(&mut self, t: f64, u: f64) {
        self.pending.push_back((t + self.delay, u));
    }

    /// Move the output to time `t`: every command due at or before `t + tol` takes effect.
    pub fn advance_to(&mut self, t: f64, tol: f64) {
        while let Some(&(ta, u)) = self.pending.front() {
            if ta <= t + tol {
                self.current = u;
                self.pending.pop_front();
            } else {
                break;
            }
        }
    }

    /// The output between switches.
    pub fn output(&self) -> f64 {
        self.current
    }

    /// When the output next changes, if a command is pending.
    pub fn next_switch(&self) -> Option<f64> {
        self.pending.front().map(|&(t, _)| t)
    }
}

/// Open-loop pressure ramp: 0 before `onset`, then `rate`·(t − onset) up to `p_max` (bar).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ramp {
    pub onset: f64,
    pub rate: f64,
    pub p_max: f64,
}

impl Ramp {
    /// The commanded pressure at time `t`.
    pub fn command(&self, t: f64) -> f64 {
        if t <= self.onset {
            0.0
        } else {
            (self.rate * (t - self.onset)).min(self.p_max)
        }
    }

    /// When the command reaches `p_max`.
    pub fn saturation_time(&self) -> f64 {
        self.onset + self.p_max / self.rate
    }
}

/// Closed-form step response of k/(τs + 1)·e^(−sT) to a unit step at t = 0 (with k = 1):
/// 0 for t < T, 1 − e^(−(t − T)/τ) after.
pub fn step_response(t: f64, tau: f64, delay: f64) -> f64 {
    if t <= delay {
        0.0
    } else {
        1.0 - (-(t - delay) / tau).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_line_shifts_by_t() {
        let mut d = DelayLine::new(0.005, 0.0);
        d.push(0.0, 10.0);
        d.push(0.01, 20.0);
        d.advance_to(0.004, 1e-9);
        assert_eq!(d.output(), 0.0);
        assert_eq!(d.next_switch(), Some(0.005));
        d.advance_to(0.005, 1e-9);
        assert_eq!(d.output(), 10.0);
        d.advance_to(0.0149, 1e-9);
        assert_eq!(d.output(), 10.0);
        d.advance_to(0.015, 1e-9);
        assert_eq!(d.output(), 20.0);
        assert_eq!(d.next_switch(), None);
    }

    #[test]
    fn zero_delay_applies_at_once() {
        let mut d = DelayLine::new(0.0, 0.0);
        d.push(0.3, 5.0);
        d.advance_to(0.3, 0.0);
        assert_eq!(d.output(), 5.0);
    }

    #[test]
    fn ramp_command() {
        let r = Ramp {
            onset: 0.2,
            rate: 100.0,
            p_max: 50.0,
        };
        assert_eq!(r.command(0.1), 0.0);
        assert!((r.command(0.3) - 10.0).abs() < 1e-9);
        assert_eq!(r.command(2.0), 50.0);
        assert!((r.saturation_time() - 0.7).abs() < 1e-12);
    }
}
