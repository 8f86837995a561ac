//! Closed-loop braking simulator: quarter-car plant (Burckhardt tyre), hydraulic brake
//! actuator with lag and delay, discrete 2-DOF PID slip controller, sensors with noise.
//! It produces sensor samples and ground truth; `commands::simulate` turns the samples into
//! CAN frames through the DBC encoder and the log writers.
//!
//! The model, its discretisation and its departures from the paper are in docs/MODEL.md.
//!
//! Time runs from t = 0 (free rolling at `v0`). The integrator advances from event to event
//! (sensor samples, controller samples, actuator switches, ramp kinks, the end) with equal RK4
//! substeps of at most `dt`, so every event falls exactly on a step boundary.

pub mod actuator;
pub mod bus;
pub mod car;
pub mod faults;
pub mod pid;
pub mod plant;
pub mod rng;
pub mod scenario;
pub mod sensors;

use crate::error::{Error, Result};
use crate::surface::{Burckhardt, Surface};
use crate::vehicle::Vehicle;
use actuator::{DelayLine, Ramp};
use pid::Pid;
use plant::{PlantParams, State};
use sensors::SensorBank;

/// Events closer than this (s) are treated as simultaneous.
const TIME_TOL: f64 = 1e-9;

/// Most RK4 steps a run may need (the defaults need 3e5; `v_stop` 0 about 3e6).
const MAX_STEPS: f64 = 1e8;

/// How the brake is applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BrakeMode {
    /// PID slip controller holding the target slip.
    Pid,
    /// Open-loop pressure ramp at `ramp_bar_per_s` up to `p_max_bar`.
    Ramp,
    /// Deceleration request: `decel_mps2` reached at `decel_jerk` (m/s³), held by
    /// feedforward m·a·r/k_b plus PI on the deceleration (sampled at `pid.ts`).
    Decel,
}

/// Which sensor message a sample belongs to.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum SensorKind {
    /// The four wheel speeds (rad/s): FL (braked), FR, RL, RR.
    WheelSpeeds,
    /// Brake pressure (bar) and brake torque (N·m).
    Brake,
    /// Reference vehicle speed (m/s).
    VehicleSpeed,
    /// Longitudinal specific force (m/s², positive forward).
    Accel,
    /// The four wheel speeds as road speeds ω·r in km/h (as most cars send them).
    WheelSpeedsKph,
    /// Total brake torque of all wheels (N·m).
    BrakeTotal,
}

/// One sensor: its rate and white-noise standard deviation (in the sample's SI unit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSpec {
    pub kind: SensorKind,
    pub rate_hz: f64,
    pub noise_sd: f64,
}

/// Simulation settings (vehicle parameters come from [`Vehicle`]).
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub surface: Surface,
    /// The road's friction curve when it is not the surface's Table 1 curve (another
    /// published coefficient set, a curve between classes: `crate::surface::Road`).
    pub curve: Option<Burckhardt>,
    /// Scale on the surface's friction curve (1.0 = the table's curve).
    pub friction_scale: f64,
    /// True quarter mass (kg).
    pub mass_kg: f64,
    /// Initial speed (m/s).
    pub v0: f64,
    /// Free rolling before the brake command starts (s).
    pub brake_onset_s: f64,
    pub brake: BrakeMode,
    pub target_slip: f64,
    pub ramp_bar_per_s: f64,
    pub p_max_bar: f64,
    /// Requested deceleration (m/s², > 0) and how fast it is reached (m/s³) for
    /// [`BrakeMode::Decel`].
    pub decel_mps2: f64,
    pub decel_jerk: f64,
    /// Actuator first-order lag τ (s) and transport delay T (s).
    pub actuator_tau_s: f64,
    pub actuator_delay_s: f64,
    /// PID gains (bar per m/s of slip velocity, …), setpoint weights, derivative filter N,
    /// sample time.
    pub pid: PidGains,
    /// Integration step (s), ≤ 1e-4.
    pub dt: f64,
    /// Stop when v falls below this (m/s).
    pub v_stop: f64,
    /// Stop at this time at the latest (s).
    pub duration_s: f64,
    pub sensors: Vec<SensorSpec>,
    pub seed: u64,
    /// Floor v_ε of the slip denominator max(v, ωr, v_ε) (m/s).
    pub slip_eps: f64,
    /// A sequence of phases (accelerate, cruise, brake, coast, stand; the two-axle car's
    /// phase types) instead of the single stop above; empty: the single stop
    /// (`brake_onset_s`, `brake`, `v_stop`). See [`car::Phase`].
    pub phases: Vec<car::Phase>,
}

/// Discrete 2-DOF PID: u = Kp(b·r − y) + Ki∫(r − y) + Kd·D[c·r − y] with a filtered
/// derivative (coefficient N), anti-windup, output limits 0..p_max.
///
/// The controlled variable is the slip velocity y = v − ωr (m/s) with setpoint r = λ*·v:
/// the same as a slip controller whose gains are scheduled with v, which keeps the loop gain
/// constant as the car slows (a fixed slip-unit gain grows like 1/v and oscillates at low
/// speed). Gains are in bar per m/s (Kp), bar per m (Ki), bar·s per m/s (Kd).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub b: f64,
    pub c: f64,
    pub n: f64,
    pub ts: f64,
}

impl Default for PidGains {
    /// Gains tuned on the default vehicle and actuator for all four surfaces (see
    /// docs/MODEL.md and `tests/sim_physics.rs::pid_holds_slip_on_every_surface`).
    fn default() -> Self {
        PidGains {
            kp: 20.0,
            ki: 400.0,
            kd: 0.2,
            b: 1.0,
            c: 0.0,
            n: 100.0,
            ts: 0.01,
        }
    }
}

/// A sensible target slip for a surface: below the friction peak of the Burckhardt curve
/// (dry 0.10, wet 0.08, cobblestone 0.20, snow 0.04).
pub fn default_target_slip(surface: Surface) -> f64 {
    match surface {
        Surface::DryAsphalt => 0.10,
        Surface::WetAsphalt => 0.08,
        Surface::Cobblestone => 0.20,
        Surface::Snow => 0.04,
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            surface: Surface::DryAsphalt,
            curve: None,
            friction_scale: 1.0,
            mass_kg: Vehicle::default().mass_kg,
            v0: 25.0,
            brake_onset_s: 0.2,
            brake: BrakeMode::Pid,
            target_slip: default_target_slip(Surface::DryAsphalt),
            ramp_bar_per_s: 100.0,
            p_max_bar: 200.0,
            decel_mps2: 2.0,
            decel_jerk: 5.0,
            actuator_tau_s: 0.010,
            actuator_delay_s: 0.005,
            pid: PidGains::default(),
            dt: 1e-4,
            v_stop: 1.0,
            duration_s: 30.0,
            sensors: SimConfig::default_sensors(),
            seed: 0,
            slip_eps: 0.1,
            phases: Vec::new(),
        }
    }
}

impl SimConfig {
    /// The default scenario on `surface` with that surface's default target slip.
    pub fn for_surface(surface: Surface) -> SimConfig {
        SimConfig {
            surface,
            target_slip: default_target_slip(surface),
            ..SimConfig::default()
        }
    }

    /// Wheel speeds and brake pressure at 100 Hz with their default noise.
    pub fn default_sensors() -> Vec<SensorSpec> {
        vec![
            SensorSpec::default_for(SensorKind::WheelSpeeds),
            SensorSpec::default_for(SensorKind::Brake),
        ]
    }

    /// All four sensors (adds v_ref and a_x) at 100 Hz with their default noise.
    pub fn all_sensors() -> Vec<SensorSpec> {
        vec![
            SensorSpec::default_for(SensorKind::WheelSpeeds),
            SensorSpec::default_for(SensorKind::Brake),
            SensorSpec::default_for(SensorKind::VehicleSpeed),
            SensorSpec::default_for(SensorKind::Accel),
        ]
    }

    /// Check the settings; the message names the offending field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("friction_scale", self.friction_scale),
            ("mass_kg", self.mass_kg),
            // A phase sequence may start at standstill.
            (
                "v0",
                if self.phases.is_empty() {
                    self.v0
                } else {
                    self.v0 + 1.0
                },
            ),
            ("p_max_bar", self.p_max_bar),
            ("actuator_tau_s", self.actuator_tau_s),
            ("dt", self.dt),
            ("duration_s", self.duration_s),
            ("slip_eps", self.slip_eps),
            ("pid.ts", self.pid.ts),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{k} must be a positive number, got {v}"));
            }
        }
        let non_negative = [
            ("brake_onset_s", self.brake_onset_s),
            ("actuator_delay_s", self.actuator_delay_s),
            ("v_stop", self.v_stop),
            ("pid.kp", self.pid.kp),
            ("pid.ki", self.pid.ki),
            ("pid.kd", self.pid.kd),
            ("pid.b", self.pid.b),
            ("pid.c", self.pid.c),
        ];
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k} must be a number ≥ 0, got {v}"));
            }
        }
        if self.dt > 1e-4 * (1.0 + 1e-12) {
            return Err(format!(
                "dt must be ≤ 1e-4 s (RK4 on the stiff wheel mode), got {}",
                self.dt
            ));
        }
        if !(self.target_slip > 0.0 && self.target_slip < 1.0) {
            return Err(format!(
                "target_slip must be in (0, 1), got {}",
                self.target_slip
            ));
        }
        if self.pid.kd > 0.0 && !(self.pid.n.is_finite() && self.pid.n > 0.0) {
            return Err(format!(
                "pid.n must be a positive number when pid.kd > 0, got {}",
                self.pid.n
            ));
        }
        if self.brake == BrakeMode::Decel
            && !(self.decel_mps2.is_finite()
                && self.decel_mps2 > 0.0
                && self.decel_jerk.is_finite()
                && self.decel_jerk > 0.0)
        {
            return Err(format!(
                "decel_mps2 and decel_jerk must be positive numbers, got {} and {}",
                self.decel_mps2, self.decel_jerk
            ));
        }
        if self.brake == BrakeMode::Ramp
            && !(self.ramp_bar_per_s.is_finite() && self.ramp_bar_per_s > 0.0)
        {
            return Err(format!(
                "ramp_bar_per_s must be a positive number, got {}",
                self.ramp_bar_per_s
            ));
        }
        for (i, s) in self.sensors.iter().enumerate() {
            if !(s.rate_hz.is_finite() && s.rate_hz > 0.0) {
                return Err(format!(
                    "sensor {}: rate_hz must be a positive number, got {}",
                    s.kind.name(),
                    s.rate_hz
                ));
            }
            if !(s.noise_sd.is_finite() && s.noise_sd >= 0.0) {
                return Err(format!(
                    "sensor {}: noise_sd must be a number ≥ 0, got {}",
                    s.kind.name(),
                    s.noise_sd
                ));
            }
            if self.sensors[..i].iter().any(|o| o.kind == s.kind) {
                return Err(format!("sensor {} is listed twice", s.kind.name()));
            }
            if s.kind == SensorKind::WheelSpeedsKph {
                return Err(
                    "sensor wheel-speeds-kph is the two-axle car's: the quarter car writes wheel-speeds (rad/s)"
                        .into(),
                );
            }
        }
        Ok(())
    }

    /// The plant parameters of this run on `vehicle`.
    pub fn plant(&self, vehicle: &Vehicle) -> PlantParams {
        PlantParams {
            r: vehicle.wheel_radius_m,
            j: vehicle.wheel_inertia_kg_m2,
            m: self.mass_kg,
            kb: vehicle.brake_gain_nm_per_bar,
            tau: self.actuator_tau_s,
            curve: self.curve.unwrap_or_else(|| self.surface.burckhardt()),
            scale: self.friction_scale,
            v_eps: self.slip_eps,
        }
    }
}

/// One sensor reading. `values` holds the wheel speeds FL, FR, RL, RR for
/// [`SensorKind::WheelSpeeds`]; [pressure_bar, torque_nm] for [`SensorKind::Brake`];
/// the single value in `values[0]` otherwise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub kind: SensorKind,
    pub values: [f64; 4],
}

/// Ground truth at one instant (SI units).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TruthRow {
    pub t: f64,
    pub omega: f64,
    pub v: f64,
    pub slip: f64,
    pub mu: f64,
    pub mass: f64,
    pub brake_torque: f64,
    pub brake_pressure: f64,
    pub surface: Surface,
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// v fell below `v_stop`.
    Stopped,
    /// `duration_s` was reached.
    Duration,
}

/// What happened in a run, for checks and reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Summary {
    pub stop: StopReason,
    /// Time of the last integrated instant (s).
    pub t_end: f64,
    /// Plant state at `t_end` (its `impulse` is ∫T_b dt from t = 0, N·m·s).
    pub end: State,
    /// Initial wheel speed ω0 = v0/r (rad/s).
    pub omega0: f64,
    /// Time with the wheel locked and sliding (ω = 0 while v > v_ε), s.
    pub locked_s: f64,
    /// Number of samples emitted.
    pub samples: u64,
    /// Number of RK4 steps taken.
    pub steps: u64,
}

/// Run the simulation, calling `on_sample` for every sensor reading (in time order) and
/// `on_truth` at every wheel-speed sample instant. Returns an input error naming the field
/// when the settings are invalid.
pub fn run(
    cfg: &SimConfig,
    vehicle: &Vehicle,
    on_sample: &mut dyn FnMut(&Sample),
    on_truth: &mut dyn FnMut(&TruthRow),
) -> Result<Summary> {
    cfg.validate()
        .map_err(|m| Error::input(format!("simulation settings: {m}")))?;
    let plant = cfg.plant(vehicle);
    // The RK4 step is cut to 1/a where the plant is stiff (`integrate_to`); a is largest at
    // free rolling at the lowest speed the run reaches. Refuse vehicles for which that would
    // take forever (or a = ∞, which would never advance) instead of hanging.
    let v_low = cfg.v_stop.max(plant.v_eps);
    let a_max = plant.stiffness(&State {
        v: v_low,
        omega: v_low / plant.r,
        p: 0.0,
        impulse: 0.0,
    });
    let steps = cfg.duration_s * a_max.max(1.0 / cfg.dt);
    if steps.is_nan() || steps > MAX_STEPS {
        let why = if a_max.is_nan() || a_max > 1.0 / cfg.dt {
            format!(
                "the wheel mode is too stiff to integrate (rate {a_max:e} 1/s at {v_low} m/s); check wheel_radius_m, wheel_inertia_kg_m2 and the mass"
            )
        } else {
            format!(
                "duration_s {} s is too long for steps of {} s",
                cfg.duration_s, cfg.dt
            )
        };
        return Err(Error::input(format!(
            "simulation settings: {why}: up to {steps:e} RK4 steps, at most {MAX_STEPS:e}"
        )));
    }
    if !cfg.phases.is_empty() {
        return Ok(PhaseRun::new(cfg, plant).run(on_sample, on_truth));
    }
    let mut sim = Simulator::new(cfg, plant);
    Ok(sim.run(on_sample, on_truth))
}

/// The brake command source.
enum Command {
    Pid {
        pid: Pid,
        next_k: u64,
        line: DelayLine,
    },
    Ramp(Ramp),
    /// Deceleration request: feedforward plus PI, held between samples, delayed.
    Decel {
        integ: f64,
        next_k: u64,
        line: DelayLine,
    },
}

/// PI gains of the quarter car's deceleration loop: bar per m/s² (on top of the
/// feedforward m·a·r/k_b) and bar per m/s.
const DECEL_KP: f64 = 1.0;
const DECEL_KI: f64 = 10.0;

/// What the single stop and a phase run share: the plant and its state, the clock, the
/// sensors and the run's counters.
struct Core<'a> {
    cfg: &'a SimConfig,
    plant: PlantParams,
    x: State,
    t: f64,
    sensors: SensorBank,
    locked_s: f64,
    samples: u64,
    steps: u64,
}

impl<'a> Core<'a> {
    /// Free rolling at `v0` at t = 0.
    fn new(cfg: &'a SimConfig, plant: PlantParams) -> Core<'a> {
        Core {
            cfg,
            plant,
            x: State {
                v: cfg.v0,
                omega: cfg.v0 / plant.r,
                p: 0.0,
                impulse: 0.0,
            },
            t: 0.0,
            sensors: SensorBank::new(&cfg.sensors, cfg.seed),
            locked_s: 0.0,
            samples: 0,
            steps: 0,
        }
    }

    fn truth(&self) -> TruthRow {
        let x = &self.x;
        TruthRow {
            t: self.t,
            omega: x.omega,
            v: x.v,
            slip: self.plant.slip(x),
            mu: self.plant.mu(x),
            mass: self.plant.m,
            brake_torque: self.plant.brake_torque(x),
            brake_pressure: x.p,
            surface: self.cfg.surface,
        }
    }

    /// The sensor samples due at the current instant, each with its truth row.
    fn sample(&mut self, on_sample: &mut dyn FnMut(&Sample), on_truth: &mut dyn FnMut(&TruthRow)) {
        let truth = self.truth();
        self.samples += self.sensors.sample_due(
            self.t,
            TIME_TOL,
            &self.plant,
            &self.x,
            on_sample,
            &mut || on_truth(&truth),
        ) as u64;
    }

    /// The earliest of the next sensor sample, the end of the run and `others`, strictly
    /// after the current instant.
    fn next_event(&self, others: impl IntoIterator<Item = f64>) -> f64 {
        let t = self.t;
        let mut te = self.cfg.duration_s;
        let sensor = self.sensors.next_event_after(t, TIME_TOL);
        for c in sensor.into_iter().chain(others) {
            if c > t + TIME_TOL && c < te {
                te = c;
            }
        }
        te
    }

    /// Equal RK4 substeps to `te`: at most `dt`, and at most 1/a where the plant is stiff.
    fn substeps(&self, te: f64) -> (u64, f64) {
        let span = te - self.t;
        let h_max = self.cfg.dt.min(1.0 / self.plant.stiffness(&self.x));
        let n = ((span / h_max) - 1e-9).ceil().max(1.0) as u64;
        (n, span / n as f64)
    }

    /// Count one substep of length `h` just taken (and the time a wheel was locked).
    fn stepped(&mut self, h: f64) {
        self.steps += 1;
        if self.x.omega == 0.0 && self.x.v > self.plant.v_eps {
            self.locked_s += h;
        }
    }

    fn summary(&self, stop: StopReason) -> Summary {
        Summary {
            stop,
            t_end: self.t,
            end: self.x,
            omega0: self.cfg.v0 / self.plant.r,
            locked_s: self.locked_s,
            samples: self.samples,
            steps: self.steps,
        }
    }
}

struct Simulator<'a> {
    core: Core<'a>,
    cmd: Command,
}

impl<'a> Simulator<'a> {
    fn new(cfg: &'a SimConfig, plant: PlantParams) -> Simulator<'a> {
        let cmd = match cfg.brake {
            BrakeMode::Pid => Command::Pid {
                pid: Pid::new(cfg.pid, 0.0, cfg.p_max_bar),
                next_k: 0,
                line: DelayLine::new(cfg.actuator_delay_s, 0.0),
            },
            BrakeMode::Ramp => Command::Ramp(Ramp {
                onset: cfg.brake_onset_s,
                rate: cfg.ramp_bar_per_s,
                p_max: cfg.p_max_bar,
            }),
            BrakeMode::Decel => Command::Decel {
                integ: 0.0,
                next_k: 0,
                line: DelayLine::new(cfg.actuator_delay_s, 0.0),
            },
        };
        Simulator {
            core: Core::new(cfg, plant),
            cmd,
        }
    }

    fn pid_time(&self, k: u64) -> f64 {
        self.core.cfg.brake_onset_s + k as f64 * self.core.cfg.pid.ts
    }

    /// Controller sample and actuator switch at the current instant.
    fn control(&mut self) {
        let Core {
            cfg, plant, x, t, ..
        } = &self.core;
        let (t, x) = (*t, *x);
        let (lam_target, r) = (cfg.target_slip, plant.r);
        let onset = cfg.brake_onset_s;
        let ts = cfg.pid.ts;
        let (d_max, jerk) = (cfg.decel_mps2, cfg.decel_jerk);
        let (m, kb, p_max) = (plant.m, plant.kb, cfg.p_max_bar);
        let decel = -plant.accel(&x);
        if let Command::Pid { pid, next_k, line } = &mut self.cmd {
            if onset + *next_k as f64 * ts <= t + TIME_TOL {
                let setpoint = lam_target * x.v;
                let y = x.v - x.omega * r;
                let u = pid.update(setpoint, y);
                line.push(t, u);
                *next_k += 1;
            }
            line.advance_to(t, TIME_TOL);
        }
        if let Command::Decel {
            integ,
            next_k,
            line,
        } = &mut self.cmd
        {
            if onset + *next_k as f64 * ts <= t + TIME_TOL {
                let d = (jerk * (t - onset)).clamp(0.0, d_max);
                let e = d - decel;
                let ff = m * d * r / kb;
                let u = ff + DECEL_KP * e + *integ;
                let uc = u.clamp(0.0, p_max);
                // Conditional integration (no wind-up at the limits).
                if u == uc || (u > uc) == (e < 0.0) {
                    *integ += DECEL_KI * ts * e;
                }
                line.push(t, uc);
                *next_k += 1;
            }
            line.advance_to(t, TIME_TOL);
        }
    }

    /// The next event strictly after the current instant.
    fn next_event(&self) -> f64 {
        let mut others = [f64::NAN; 2];
        match &self.cmd {
            Command::Pid { next_k, line, .. } | Command::Decel { next_k, line, .. } => {
                others[0] = self.pid_time(*next_k);
                others[1] = line.next_switch().unwrap_or(f64::NAN);
            }
            Command::Ramp(ramp) => {
                let d = self.core.cfg.actuator_delay_s;
                others = [ramp.onset + d, ramp.saturation_time() + d];
            }
        }
        self.core.next_event(others)
    }

    /// Integrate to `te`; returns false if v fell below `v_stop` on the way.
    fn integrate_to(&mut self, te: f64) -> bool {
        let c = &mut self.core;
        let span = te - c.t;
        let (n, h) = c.substeps(te);
        // The delayed command on this segment. Every switch and kink is an event, so inside
        // the segment it is affine: a constant (PID output held by the delay line) or the
        // ramp. Taking the affine piece from the segment's midpoint gives the right-hand limit
        // at the segment start, so a jump at an event is seen by all four RK4 stages.
        let (u0, slope) = match &self.cmd {
            Command::Pid { line, .. } | Command::Decel { line, .. } => (line.output(), 0.0),
            Command::Ramp(r) => {
                let mid = c.t + 0.5 * span - c.cfg.actuator_delay_s;
                let slope = if mid > r.onset && mid < r.saturation_time() {
                    r.rate
                } else {
                    0.0
                };
                (r.command(mid) - slope * mid, slope)
            }
        };
        let delay = c.cfg.actuator_delay_s;
        let u = |t: f64| u0 + slope * (t - delay);
        let t0 = c.t;
        for i in 0..n {
            let ti = t0 + i as f64 * h;
            c.x = c.plant.rk4_step(&c.x, ti, h, &u);
            c.stepped(h);
            if c.x.v < c.cfg.v_stop {
                c.t = t0 + (i + 1) as f64 * h;
                return false;
            }
        }
        c.t = te;
        true
    }

    fn run(
        &mut self,
        on_sample: &mut dyn FnMut(&Sample),
        on_truth: &mut dyn FnMut(&TruthRow),
    ) -> Summary {
        let stop = loop {
            self.control();
            self.core.sample(on_sample, on_truth);
            let c = &self.core;
            if c.x.v < c.cfg.v_stop {
                break StopReason::Stopped;
            }
            if c.t >= c.cfg.duration_s - TIME_TOL {
                break StopReason::Duration;
            }
            let te = self.next_event();
            if !self.integrate_to(te) {
                break StopReason::Stopped;
            }
        };
        self.core.summary(stop)
    }
}

/// Gains of the quarter car's drive loops: acceleration (1, 1/s, on top of the feedforward
/// m·a·r) and cruise speed (1/s, 1/s²), both as m·r·(…) N·m.
const ACCEL_KP: f64 = 1.0;
const ACCEL_KI: f64 = 10.0;
const CRUISE_KP: f64 = 2.0;
const CRUISE_KI: f64 = 1.0;

/// A run through [`SimConfig::phases`]: the same plant, actuator, PID and sensors as the
/// single stop, with a drive torque on the wheel. Every controller samples on the global grid
/// k·`pid.ts`; the brake command passes the actuator's delay line (phases without a brake
/// release it, stand holds it); a pressure profile is sampled at `pid.ts`. Entering a stand
/// phase sets v = ω = 0 (as the two-axle car does). A phase ends at its duration_s,
/// distance_m or until_speed; a brake phase also when v < `v_stop`. The run ends after the
/// last phase or at `duration_s`.
struct PhaseRun<'a> {
    core: Core<'a>,
    /// Distance travelled (m).
    pos: f64,
    phase: usize,
    t0: f64,
    pos0: f64,
    v_cruise: f64,
    line: DelayLine,
    pid: Pid,
    integ: f64,
    next_k: u64,
    drive: f64,
}

impl<'a> PhaseRun<'a> {
    fn new(cfg: &'a SimConfig, plant: PlantParams) -> PhaseRun<'a> {
        let mut r = PhaseRun {
            core: Core::new(cfg, plant),
            pos: 0.0,
            phase: 0,
            t0: 0.0,
            pos0: 0.0,
            v_cruise: cfg.v0,
            line: DelayLine::new(cfg.actuator_delay_s, 0.0),
            pid: Pid::new(cfg.pid, 0.0, cfg.p_max_bar),
            integ: 0.0,
            next_k: 0,
            drive: 0.0,
        };
        r.enter();
        r
    }

    fn cur(&self) -> &'a car::Phase {
        &self.core.cfg.phases[self.phase]
    }

    fn enter(&mut self) {
        use car::PhaseKind as K;
        let ph = self.cur();
        self.t0 = self.core.t;
        self.pos0 = self.pos;
        if let Some(m) = ph.mass_kg {
            self.core.plant.m = m;
        }
        self.v_cruise = match ph.kind {
            K::Cruise(Some(v)) => v,
            _ => self.core.x.v,
        };
        self.pid = Pid::new(self.core.cfg.pid, 0.0, self.core.cfg.p_max_bar);
        self.integ = 0.0;
        self.drive = 0.0;
        match ph.kind {
            K::Accelerate(_) | K::Cruise(_) | K::Coast => self.line.push(self.core.t, 0.0),
            K::Stand => {
                self.core.x.v = 0.0;
                self.core.x.omega = 0.0;
            }
            K::Brake(_) => {}
        }
        self.next_k = (self.core.t / self.core.cfg.pid.ts - 1e-9).ceil().max(0.0) as u64;
    }

    fn phase_done(&self) -> bool {
        use car::PhaseKind as K;
        let ph = self.cur();
        if ph
            .duration_s
            .is_some_and(|d| self.core.t >= self.t0 + d - TIME_TOL)
            || ph.distance_m.is_some_and(|d| self.pos - self.pos0 >= d)
        {
            return true;
        }
        if let Some(v) = ph.until_speed {
            let reached = match ph.kind {
                K::Accelerate(_) => self.core.x.v >= v,
                _ => self.core.x.v <= v,
            };
            if reached {
                return true;
            }
        }
        matches!(ph.kind, K::Brake(_)) && self.core.x.v < self.core.cfg.v_stop
    }

    fn control(&mut self) {
        use car::{BrakeCmd as B, Drive, PhaseKind as K};
        let (t, ts) = (self.core.t, self.core.cfg.pid.ts);
        if self.next_k as f64 * ts <= t + TIME_TOL {
            let x = self.core.x;
            let (m, r, kb) = (self.core.plant.m, self.core.plant.r, self.core.plant.kb);
            let p_max = self.core.cfg.p_max_bar;
            let a = self.core.plant.accel(&x);
            let s = t - self.t0;
            match &self.cur().kind {
                K::Brake(B::Slip { target }) => {
                    let u = self.pid.update(target * x.v, x.v - x.omega * r);
                    self.line.push(t, u);
                }
                K::Brake(B::Decel { profile }) => {
                    let d = car::interp(profile, s);
                    let e = d + a;
                    let u = m * d * r / kb + DECEL_KP * e + self.integ;
                    let uc = u.clamp(0.0, p_max);
                    if u == uc || (u > uc) == (e < 0.0) {
                        self.integ += DECEL_KI * ts * e;
                    }
                    self.line.push(t, uc);
                }
                K::Brake(B::Pressure { profile }) => {
                    self.line.push(t, car::interp(profile, s).clamp(0.0, p_max));
                }
                K::Accelerate(Drive::Torque(tq)) => self.drive = *tq,
                K::Accelerate(Drive::Accel(target)) => {
                    let e = target - a;
                    self.drive = m * r * (target + ACCEL_KP * e + self.integ);
                    self.integ += ACCEL_KI * ts * e;
                }
                K::Cruise(_) => {
                    let e = self.v_cruise - x.v;
                    self.drive = m * r * (CRUISE_KP * e + self.integ);
                    self.integ += CRUISE_KI * ts * e;
                }
                K::Coast | K::Stand => {}
            }
            self.next_k += 1;
        }
        self.line.advance_to(t, TIME_TOL);
    }

    fn next_event(&self) -> f64 {
        let c = &self.core;
        let end = self.cur().duration_s.map(|d| self.t0 + d);
        let others = [
            Some(self.next_k as f64 * c.cfg.pid.ts),
            self.line.next_switch(),
            end,
        ];
        c.next_event(others.into_iter().flatten())
    }

    fn integrate_to(&mut self, te: f64) {
        let (n, h) = self.core.substeps(te);
        let u0 = self.line.output();
        let u = |_: f64| u0;
        let c = &mut self.core;
        let t0 = c.t;
        for i in 0..n {
            let v0 = c.x.v;
            c.x = c
                .plant
                .rk4_step_driven(&c.x, t0 + i as f64 * h, h, &u, self.drive);
            self.pos += 0.5 * h * (v0 + c.x.v);
            c.stepped(h);
        }
        c.t = te;
    }

    fn run(
        mut self,
        on_sample: &mut dyn FnMut(&Sample),
        on_truth: &mut dyn FnMut(&TruthRow),
    ) -> Summary {
        let stop = loop {
            while self.phase_done() {
                self.phase += 1;
                if self.phase == self.core.cfg.phases.len() {
                    break;
                }
                self.enter();
            }
            if self.phase == self.core.cfg.phases.len() {
                break StopReason::Stopped;
            }
            self.control();
            self.core.sample(on_sample, on_truth);
            if self.core.t >= self.core.cfg.duration_s - TIME_TOL {
                break StopReason::Duration;
            }
            let te = self.next_event();
            self.integrate_to(te);
        };
        self.core.summary(stop)
    }
}
