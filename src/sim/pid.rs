//! Discrete two-degree-of-freedom PID controller (parallel form, as Simulink's "Discrete PID
//! Controller (2DOF)"):
//!
//! ```text
//! u_k = Kp·(b·r_k − y_k) + I_k + D_k,          clamped to [u_min, u_max]
//! I_{k+1} = I_k + Ki·Ts·(r_k − y_k)            forward Euler, frozen while saturating
//! D_k = (D_{k−1} + Kd·N·(e_d,k − e_d,k−1)) / (1 + N·Ts),   e_d = c·r − y
//! ```
//!
//! The derivative is the filtered derivative Kd·N·s/(s + N) discretised with backward Euler
//! (s ← (1 − z⁻¹)/Ts), which is stable for every N·Ts > 0. Anti-windup is conditional
//! integration (clamping): the integrator does not move while the unclamped output is beyond a
//! limit and the error would push it further out.

use super::PidGains;

/// Controller state.
#[derive(Clone, Debug, PartialEq)]
pub struct Pid {
    gains: PidGains,
    u_min: f64,
    u_max: f64,
    integ: f64,
    deriv: f64,
    prev_ed: Option<f64>,
}

impl Pid {
    pub fn new(gains: PidGains, u_min: f64, u_max: f64) -> Pid {
        Pid {
            gains,
            u_min,
            u_max,
            integ: 0.0,
            deriv: 0.0,
            prev_ed: None,
        }
    }

    /// The integrator state I_k.
    pub fn integrator(&self) -> f64 {
        self.integ
    }

    /// One controller sample: setpoint `r`, measurement `y`; returns the clamped output.
    pub fn update(&mut self, r: f64, y: f64) -> f64 {
        let g = &self.gains;
        let e = r - y;
        let ep = g.b * r - y;
        let ed = g.c * r - y;
        self.deriv = match self.prev_ed {
            // No derivative kick on the first sample.
            None => 0.0,
            Some(prev) if g.kd != 0.0 => {
                (self.deriv + g.kd * g.n * (ed - prev)) / (1.0 + g.n * g.ts)
            }
            Some(_) => 0.0,
        };
        self.prev_ed = Some(ed);
        let v = g.kp * ep + self.integ + self.deriv;
        let u = v.clamp(self.u_min, self.u_max);
        let winding_up = (v > self.u_max && e > 0.0) || (v < self.u_min && e < 0.0);
        if !winding_up {
            self.integ += g.ki * g.ts * e;
        }
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PidGains {
        PidGains {
            kp: 2.0,
            ki: 10.0,
            kd: 0.5,
            b: 0.5,
            c: 0.0,
            n: 50.0,
            ts: 0.01,
        }
    }

    #[test]
    fn proportional_and_integral_by_hand() {
        let g = PidGains { kd: 0.0, ..gains() };
        let mut p = Pid::new(g, -100.0, 100.0);
        // k = 0: u = Kp(b r − y) + 0 = 2(0.5·1 − 0) = 1; then I = 10·0.01·1 = 0.1.
        assert!((p.update(1.0, 0.0) - 1.0).abs() < 1e-12);
        assert!((p.integrator() - 0.1).abs() < 1e-12);
        // k = 1: u = 1 + 0.1.
        assert!((p.update(1.0, 0.0) - 1.1).abs() < 1e-12);
    }

    #[test]
    fn filtered_derivative_of_a_ramp_converges_to_kd_slope() {
        // y = −t (a ramp), c = 0: e_d = t, so D → Kd·1 with the first-order filter.
        let g = PidGains {
            kp: 0.0,
            ki: 0.0,
            ..gains()
        };
        let mut p = Pid::new(g, -100.0, 100.0);
        let mut u = 0.0;
        for k in 0..200 {
            u = p.update(0.0, -(k as f64) * g.ts);
        }
        assert!((u - g.kd).abs() < 1e-9, "{u}");
        // Backward Euler pole 1/(1 + N Ts): after the first step D = Kd·N·Ts/(1+N·Ts)·slope.
        let mut p = Pid::new(g, -100.0, 100.0);
        p.update(0.0, 0.0);
        let d1 = p.update(0.0, -g.ts);
        let expect = g.kd * g.n * g.ts / (1.0 + g.n * g.ts);
        assert!((d1 - expect).abs() < 1e-12);
    }

    #[test]
    fn anti_windup_stops_integrating_at_the_limit() {
        let g = PidGains {
            kp: 0.0,
            kd: 0.0,
            ..gains()
        };
        let mut p = Pid::new(g, 0.0, 1.0);
        for _ in 0..1000 {
            p.update(1.0, 0.0);
        }
        // Without anti-windup I would be 100; with clamping it stops just past the limit.
        assert!(p.integrator() <= 1.0 + g.ki * g.ts, "{}", p.integrator());
        // Reversing the error brings the output off the limit within two samples (without
        // anti-windup it would take ~100).
        let mut n = 0;
        while p.update(0.0, 1.0) >= 1.0 {
            n += 1;
            assert!(n <= 2, "still saturated after {n} samples");
        }
    }

    #[test]
    fn output_is_clamped() {
        let mut p = Pid::new(gains(), 0.0, 3.0);
        assert_eq!(p.update(100.0, 0.0), 3.0);
        assert_eq!(p.update(-100.0, 0.0), 0.0);
    }
}
