//! Two-axle car plant: four wheels with their own inertia and Burckhardt tyre, normal loads
//! with longitudinal load transfer, front/rear brake split through one master pressure
//! (hydraulic lag and delay as in [`super::actuator`]), aerodynamic drag, rolling resistance,
//! road grade, engine drag on the driven axle. A run is a sequence of [`Phase`]s
//! (accelerate, cruise, brake, coast, stand) on a road whose friction may change by time or
//! distance and differ left/right (split-μ).
//!
//! ```text
//! λ_i  = (v − ω_i r)/max(v, ω_i r, v_ε),   μ_i = s_i·μ_i(λ_i)        (i = FL, FR, RL, RR)
//! a_x  = v̇ + g sinθ = −(Σ μ_i F_z,i + ½ρ C_dA v² + C_rr m g cosθ)/m   (specific force)
//! F_z,f = m g cosθ l_r/L − m a_x h/L,  F_z,r = m g cosθ l_f/L + m a_x h/L  (per axle, ½ per wheel)
//! J ω̇_i = r μ_i F_z,i − k_b,axle·p + T_drive,i − T_engine,i       (ω_i = 0 holds while ≤ 0)
//! τ ṗ  = u(t − T) − p,   ẋ = v
//! ```
//!
//! The normal loads depend on a_x and a_x on the loads; the pair is linear in a_x for given
//! μ_i and is solved exactly at every RK4 stage. The integrator advances from event to event
//! (sensor samples, controller samples, actuator switches, profile knots, phase ends) with
//! equal RK4 substeps of at most `dt` (1 ms) and at most 1/a where a is the local stiffness
//! of the wheel modes. docs/MODEL.md has the derivation.
//!
//! The API mirrors [`super::run`]: [`run`]`(&CarConfig, &CarParams, on_sample, on_truth)`.

use super::actuator::DelayLine;
use super::pid::Pid;
use super::plant::{G, slip};
use super::rng::Rng;
use super::{PidGains, Sample, SensorKind, SensorSpec};
use crate::error::{Error, Result};
use crate::surface::{Burckhardt, Surface};

/// Events closer than this (s) are treated as simultaneous.
const TIME_TOL: f64 = 1e-9;
/// Most RK4 steps a run may take.
const MAX_STEPS: u64 = 200_000_000;
/// Wheel order of every per-wheel array.
pub const WHEELS: [&str; 4] = ["fl", "fr", "rl", "rr"];

/// Which axle the engine drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Axle {
    Front,
    Rear,
    All,
}

impl Axle {
    /// The share of the driveline torque each wheel gets (FL, FR, RL, RR).
    pub fn shares(self) -> [f64; 4] {
        match self {
            Axle::Front => [0.5, 0.5, 0.0, 0.0],
            Axle::Rear => [0.0, 0.0, 0.5, 0.5],
            Axle::All => [0.25; 4],
        }
    }
}

/// The car's parameters (SI units, pressure in bar). A scenario's `[car]` table sets them
/// by these names.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CarParams {
    /// Total mass m (kg).
    pub mass_kg: f64,
    /// Rolling radius r (m), the same on every wheel.
    pub wheel_radius_m: f64,
    /// Inertia J of each wheel with its share of the driveline (kg·m²).
    pub wheel_inertia_kg_m2: f64,
    /// Brake torque per bar of master pressure on each front / rear wheel (N·m/bar); their
    /// ratio is the brake split.
    pub brake_gain_front_nm_per_bar: f64,
    pub brake_gain_rear_nm_per_bar: f64,
    /// CG height h (m), wheelbase L (m), CG to front axle l_f (m).
    pub cg_height_m: f64,
    pub wheelbase_m: f64,
    pub cg_to_front_m: f64,
    /// Drag area C_d·A (m²) and air density ρ (kg/m³).
    pub cd_a_m2: f64,
    pub air_density: f64,
    /// Rolling-resistance coefficient C_rr.
    pub rolling_resistance: f64,
    pub driven: Axle,
    /// Engine drag torque at the driven wheels (total, N·m) while coasting or braking in gear;
    /// it fades out linearly below 2 m/s (clutch open).
    pub engine_drag_nm: f64,
    /// Largest drive torque at the wheels (total, N·m).
    pub max_drive_nm: f64,
    /// Actuator lag τ (s), transport delay T (s), largest pressure (bar).
    pub actuator_tau_s: f64,
    pub actuator_delay_s: f64,
    pub p_max_bar: f64,
    /// Floor v_ε of the slip denominator (m/s).
    pub slip_eps: f64,
}

impl Default for CarParams {
    /// A 1500 kg front-driven saloon: 205/55 R16 tyres (r 0.31 m), 70/30 brake split
    /// (16 and 7 N·m/bar per wheel: 1 g needs ≈ 100 bar), C_d·A 0.65 m², C_rr 0.012.
    fn default() -> Self {
        CarParams {
            mass_kg: 1500.0,
            wheel_radius_m: 0.31,
            wheel_inertia_kg_m2: 1.0,
            brake_gain_front_nm_per_bar: 16.0,
            brake_gain_rear_nm_per_bar: 7.0,
            cg_height_m: 0.55,
            wheelbase_m: 2.7,
            cg_to_front_m: 1.1,
            cd_a_m2: 0.65,
            air_density: 1.2,
            rolling_resistance: 0.012,
            driven: Axle::Front,
            engine_drag_nm: 100.0,
            max_drive_nm: 4000.0,
            actuator_tau_s: 0.010,
            actuator_delay_s: 0.005,
            p_max_bar: 200.0,
            slip_eps: 0.1,
        }
    }
}

impl CarParams {
    /// `base` with the keys of `table` set (a scenario's `[car]` table).
    pub fn from_table(
        table: &toml::Table,
        base: CarParams,
    ) -> std::result::Result<CarParams, String> {
        let mut t = toml::Table::try_from(base).map_err(|e| e.to_string())?;
        for (k, v) in table {
            if !t.contains_key(k) {
                return Err(format!(
                    "unknown car parameter `{k}`, expected one of {}",
                    t.keys().cloned().collect::<Vec<_>>().join(", ")
                ));
            }
            let v = match v {
                toml::Value::Integer(i) if t[k].is_float() => toml::Value::Float(*i as f64),
                v => v.clone(),
            };
            t.insert(k.clone(), v);
        }
        t.try_into()
            .map_err(|e: toml::de::Error| e.message().trim_end().to_string())
    }

    /// Brake gain of each wheel (N·m/bar), FL, FR, RL, RR.
    pub fn brake_gains(&self) -> [f64; 4] {
        let (f, r) = (
            self.brake_gain_front_nm_per_bar,
            self.brake_gain_rear_nm_per_bar,
        );
        [f, f, r, r]
    }

    /// Total brake torque per bar (N·m/bar).
    pub fn total_brake_gain(&self) -> f64 {
        self.brake_gains().iter().sum()
    }

    /// Static normal loads per wheel on level ground (N).
    pub fn static_loads(&self) -> [f64; 4] {
        let l_r = self.wheelbase_m - self.cg_to_front_m;
        let f = self.mass_kg * G * l_r / self.wheelbase_m / 2.0;
        let r = self.mass_kg * G * self.cg_to_front_m / self.wheelbase_m / 2.0;
        [f, f, r, r]
    }

    /// Check the parameters; the message names the offending field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let positive = [
            ("mass_kg", self.mass_kg),
            ("wheel_radius_m", self.wheel_radius_m),
            ("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2),
            ("wheelbase_m", self.wheelbase_m),
            ("actuator_tau_s", self.actuator_tau_s),
            ("p_max_bar", self.p_max_bar),
            ("slip_eps", self.slip_eps),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{k} must be a positive number, got {v}"));
            }
        }
        let non_negative = [
            (
                "brake_gain_front_nm_per_bar",
                self.brake_gain_front_nm_per_bar,
            ),
            (
                "brake_gain_rear_nm_per_bar",
                self.brake_gain_rear_nm_per_bar,
            ),
            ("cg_height_m", self.cg_height_m),
            ("cd_a_m2", self.cd_a_m2),
            ("air_density", self.air_density),
            ("rolling_resistance", self.rolling_resistance),
            ("engine_drag_nm", self.engine_drag_nm),
            ("max_drive_nm", self.max_drive_nm),
            ("actuator_delay_s", self.actuator_delay_s),
        ];
        for (k, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k} must be a number ≥ 0, got {v}"));
            }
        }
        if !(self.cg_to_front_m > 0.0 && self.cg_to_front_m < self.wheelbase_m) {
            return Err(format!(
                "cg_to_front_m must be between 0 and wheelbase_m ({}), got {}",
                self.wheelbase_m, self.cg_to_front_m
            ));
        }
        if self.total_brake_gain() <= 0.0 {
            return Err("the brake gains must not both be 0".into());
        }
        // Load transfer must leave both axles loaded at 1.5 g.
        if self.cg_height_m * 1.5
            >= self
                .cg_to_front_m
                .min(self.wheelbase_m - self.cg_to_front_m)
        {
            return Err(format!(
                "cg_height_m {} is too high for the wheelbase: an axle would lift at 1.5 g",
                self.cg_height_m
            ));
        }
        Ok(())
    }
}

/// The friction of the road under each wheel: a Burckhardt curve and a scale per side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Road {
    /// The class names (for the truth file) of the left and right wheels' surfaces.
    pub surface_left: Surface,
    pub surface_right: Surface,
    /// The curves under the left and right wheels (a class's Table 1 curve, or any other
    /// published set for it).
    pub curve_left: Burckhardt,
    pub curve_right: Burckhardt,
    /// Friction scale: the true μ is scale·curve (values between the classes).
    pub scale: f64,
}

impl Road {
    /// The same class's Table 1 curve under every wheel.
    pub fn uniform(surface: Surface, scale: f64) -> Road {
        Road {
            surface_left: surface,
            surface_right: surface,
            curve_left: surface.burckhardt(),
            curve_right: surface.burckhardt(),
            scale,
        }
    }

    fn curve(&self, wheel: usize) -> &Burckhardt {
        if wheel.is_multiple_of(2) {
            &self.curve_left
        } else {
            &self.curve_right
        }
    }
}

/// Where a road change, a grade point or a profile point sits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum At {
    /// Seconds from the start of the run.
    Time(f64),
    /// Metres travelled from the start.
    Distance(f64),
}

/// A road change: from `at` on, the road is `road`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RoadChange {
    pub at: At,
    pub road: Road,
}

/// Piecewise-linear grade profile (grade in percent, rise/run × 100) over time or distance,
/// constant beyond its ends; empty is level.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct GradeProfile {
    pub by_distance: bool,
    pub points: Vec<(f64, f64)>,
}

impl GradeProfile {
    /// A constant grade in percent.
    pub fn constant(percent: f64) -> GradeProfile {
        GradeProfile {
            by_distance: false,
            points: vec![(0.0, percent)],
        }
    }

    /// The road angle θ (rad, positive uphill) at time `t` and distance `x`.
    pub fn theta(&self, t: f64, x: f64) -> f64 {
        let s = if self.by_distance { x } else { t };
        (interp(&self.points, s) / 100.0).atan()
    }
}

/// Linear interpolation in sorted (s, y) points, constant beyond the ends; 0 when empty.
pub fn interp(points: &[(f64, f64)], s: f64) -> f64 {
    match points {
        [] => 0.0,
        [(_, y)] => *y,
        _ => {
            let i = points.partition_point(|p| p.0 <= s);
            if i == 0 {
                points[0].1
            } else if i == points.len() {
                points[i - 1].1
            } else {
                let (s0, y0) = points[i - 1];
                let (s1, y1) = points[i];
                y0 + (y1 - y0) * (s - s0) / (s1 - s0)
            }
        }
    }
}

/// How a brake phase applies the brake.
#[derive(Clone, Debug, PartialEq)]
pub enum BrakeCmd {
    /// PID slip controller on the most-slipping wheel (the quarter car's controller).
    Slip { target: f64 },
    /// Deceleration request: piecewise-linear (s from phase start, m/s²) profile, followed
    /// by feedforward plus PI on the deceleration to the master pressure.
    Decel { profile: Vec<(f64, f64)> },
    /// Open-loop master pressure: piecewise-linear (s from phase start, bar) profile
    /// (a ramp then hold, a ramp to lock, any pressure trace).
    Pressure { profile: Vec<(f64, f64)> },
}

impl BrakeCmd {
    /// A driver-like request: the deceleration `a` reached in 0.4 s, then held.
    pub fn driver(a: f64) -> BrakeCmd {
        BrakeCmd::Decel {
            profile: vec![(0.0, 0.0), (0.4, a)],
        }
    }

    /// An ACC-like request: the deceleration `a` reached at a jerk of 2 m/s³, then held.
    pub fn acc(a: f64) -> BrakeCmd {
        BrakeCmd::Decel {
            profile: vec![(0.0, 0.0), (a / 2.0, a)],
        }
    }

    /// A pressure ramp at `rate` bar/s held at `hold` bar (also a ramp to lock with a
    /// `hold` above the locking pressure).
    pub fn ramp_hold(rate: f64, hold: f64) -> BrakeCmd {
        BrakeCmd::Pressure {
            profile: vec![(0.0, 0.0), (hold / rate, hold)],
        }
    }
}

/// How a drive phase makes torque.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// A constant total drive torque at the wheels (N·m).
    Torque(f64),
    /// A target acceleration (m/s²): feedforward plus PI on the acceleration.
    Accel(f64),
}

/// What the car does in a phase.
#[derive(Clone, Debug, PartialEq)]
pub enum PhaseKind {
    Accelerate(Drive),
    /// Hold a speed (m/s; `None`: the speed at the start of the phase) with the drive.
    Cruise(Option<f64>),
    Brake(BrakeCmd),
    /// No drive, no brake: engine drag, aerodynamic drag, rolling resistance, grade.
    Coast,
    /// Standing still with the brake held.
    Stand,
}

impl PhaseKind {
    pub fn name(&self) -> &'static str {
        match self {
            PhaseKind::Accelerate(_) => "accelerate",
            PhaseKind::Cruise(_) => "cruise",
            PhaseKind::Brake(_) => "brake",
            PhaseKind::Coast => "coast",
            PhaseKind::Stand => "stand",
        }
    }
}

/// One phase and when it ends: the first of its duration, its distance and its speed
/// (reached from below when accelerating, from above otherwise). A brake phase with no end
/// given ends at standstill.
#[derive(Clone, Debug, PartialEq)]
pub struct Phase {
    pub kind: PhaseKind,
    pub duration_s: Option<f64>,
    pub distance_m: Option<f64>,
    pub until_speed: Option<f64>,
    /// The car's mass from this phase on (load changes), kg.
    pub mass_kg: Option<f64>,
}

impl Phase {
    pub fn new(kind: PhaseKind) -> Phase {
        Phase {
            kind,
            duration_s: None,
            distance_m: None,
            until_speed: None,
            mass_kg: None,
        }
    }

    pub fn for_s(mut self, s: f64) -> Phase {
        self.duration_s = Some(s);
        self
    }

    pub fn until(mut self, v: f64) -> Phase {
        self.until_speed = Some(v);
        self
    }
}

/// Random and burst frame drops of one sensor.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Drops {
    /// Probability that a single frame is dropped.
    pub probability: f64,
    /// Bursts started per second, and their mean length in frames (geometric).
    pub burst_rate_hz: f64,
    pub burst_len: f64,
}

/// One sensor of the car: rate and noise ([`SensorSpec`]), quantisation step (in the
/// sample's unit, 0 = none), latency (the value of instant t is stamped t + latency), a
/// constant bias (a_x) and frame drops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarSensor {
    pub spec: SensorSpec,
    pub quantum: f64,
    pub latency_s: f64,
    pub bias: f64,
    pub drops: Drops,
}

impl CarSensor {
    pub fn new(spec: SensorSpec) -> CarSensor {
        CarSensor {
            spec,
            quantum: 0.0,
            latency_s: 0.0,
            bias: 0.0,
            drops: Drops::default(),
        }
    }

    /// The default sensor of a kind (100 Hz, the kind's noise, no quantisation).
    pub fn of(kind: SensorKind) -> CarSensor {
        CarSensor::new(SensorSpec::default_for(kind))
    }
}

/// Controller gains of the car's brake and drive loops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarGains {
    /// Slip PID (bar per m/s of slip velocity, as the quarter car's).
    pub slip: PidGains,
    /// Deceleration PI: bar per m/s² and bar per m/s (on top of the feedforward).
    pub decel_kp: f64,
    pub decel_ki: f64,
    /// Speed hold: target acceleration per m/s of speed error (1/s).
    pub cruise_k: f64,
    /// Acceleration PI: N·m per m/s² and N·m per m/s (on top of the feedforward).
    pub accel_kp: f64,
    pub accel_ki: f64,
    /// Controller sample time (s).
    pub ts: f64,
}

impl Default for CarGains {
    fn default() -> Self {
        CarGains {
            slip: PidGains::default(),
            decel_kp: 3.0,
            decel_ki: 20.0,
            cruise_k: 0.5,
            accel_kp: 100.0,
            accel_ki: 1000.0,
            ts: 0.01,
        }
    }
}

/// One run of the car.
#[derive(Clone, Debug, PartialEq)]
pub struct CarConfig {
    /// Initial speed (m/s); every wheel starts free rolling.
    pub v0: f64,
    pub phases: Vec<Phase>,
    /// The road at the start and its changes (sorted by nothing: each applies once reached).
    pub road: Road,
    pub road_changes: Vec<RoadChange>,
    pub grade: GradeProfile,
    pub sensors: Vec<CarSensor>,
    pub gains: CarGains,
    pub seed: u64,
    /// Largest integration step (s), ≤ 1e-3.
    pub dt: f64,
    /// A brake phase without an end stops the car when v falls below this (m/s); v and the
    /// wheel speeds are then set to 0.
    pub v_stop: f64,
    /// End the run here at the latest (s), even with phases left.
    pub duration_s: Option<f64>,
    /// A truth row at every n-th wheel-speed instant (1: every one).
    pub truth_every: u32,
}

impl Default for CarConfig {
    /// 25 m/s, 0.2 s cruise, a 2 m/s² driver-like brake to standstill on dry asphalt, with
    /// the four wheel speeds, the brake and a_x at 100 Hz.
    fn default() -> Self {
        CarConfig {
            v0: 25.0,
            phases: vec![
                Phase::new(PhaseKind::Cruise(None)).for_s(0.2),
                Phase::new(PhaseKind::Brake(BrakeCmd::driver(2.0))),
            ],
            road: Road::uniform(Surface::DryAsphalt, 1.0),
            road_changes: Vec::new(),
            grade: GradeProfile::default(),
            sensors: vec![
                CarSensor::of(SensorKind::WheelSpeeds),
                CarSensor::of(SensorKind::Brake),
                CarSensor::of(SensorKind::Accel),
            ],
            gains: CarGains::default(),
            seed: 0,
            dt: 1e-3,
            v_stop: 0.05,
            duration_s: None,
            truth_every: 1,
        }
    }
}

impl CarConfig {
    /// One braking event: `onset_s` of cruise at `v0`, then `cmd` until standstill (or
    /// `duration_s` of braking at most).
    pub fn braking(v0: f64, onset_s: f64, cmd: BrakeCmd, duration_s: Option<f64>) -> CarConfig {
        let mut brake = Phase::new(PhaseKind::Brake(cmd));
        brake.duration_s = duration_s;
        CarConfig {
            v0,
            phases: vec![Phase::new(PhaseKind::Cruise(None)).for_s(onset_s), brake],
            ..CarConfig::default()
        }
    }

    /// Check the settings; the message names the offending field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if !(self.v0.is_finite() && self.v0 >= 0.0) {
            return Err(format!("v0 must be a number ≥ 0, got {}", self.v0));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 1e-3 * (1.0 + 1e-12)) {
            return Err(format!("dt must be in (0, 1e-3] s, got {}", self.dt));
        }
        if !(self.gains.ts.is_finite() && self.gains.ts > 0.0) {
            return Err(format!(
                "controller ts must be positive, got {}",
                self.gains.ts
            ));
        }
        if !(self.v_stop.is_finite() && self.v_stop > 0.0) {
            return Err(format!("v_stop must be positive, got {}", self.v_stop));
        }
        if let Some(d) = self.duration_s
            && !(d.is_finite() && d > 0.0 && d < 1e7)
        {
            return Err(format!("duration_s must be in (0, 1e7) s, got {d}"));
        }
        if self.phases.is_empty() {
            return Err("a run needs at least one phase".into());
        }
        for (i, p) in self.phases.iter().enumerate() {
            let n = i + 1;
            let name = p.kind.name();
            for (k, v) in [
                ("duration_s", p.duration_s),
                ("distance_m", p.distance_m),
                ("mass_kg", p.mass_kg),
            ] {
                if let Some(v) = v
                    && !(v.is_finite() && v > 0.0)
                {
                    return Err(format!("phase {n} ({name}): {k} must be positive, got {v}"));
                }
            }
            if let Some(v) = p.until_speed
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(format!(
                    "phase {n} ({name}): until_speed must be ≥ 0, got {v}"
                ));
            }
            let has_end =
                p.duration_s.is_some() || p.distance_m.is_some() || p.until_speed.is_some();
            match &p.kind {
                PhaseKind::Brake(_) => {}
                PhaseKind::Stand if p.duration_s.is_none() => {
                    return Err(format!("phase {n} (stand) needs a duration_s"));
                }
                PhaseKind::Accelerate(_) | PhaseKind::Cruise(_) | PhaseKind::Coast if !has_end => {
                    return Err(format!(
                        "phase {n} ({name}) needs an end: duration_s, distance_m or until_speed"
                    ));
                }
                _ => {}
            }
            match &p.kind {
                PhaseKind::Brake(BrakeCmd::Slip { target })
                    if !(*target > 0.0 && *target < 1.0) =>
                {
                    return Err(format!(
                        "phase {n} (brake): target_slip must be in (0, 1), got {target}"
                    ));
                }
                PhaseKind::Brake(BrakeCmd::Decel { profile } | BrakeCmd::Pressure { profile }) => {
                    check_profile(profile).map_err(|m| format!("phase {n} (brake): {m}"))?;
                }
                PhaseKind::Accelerate(Drive::Torque(x) | Drive::Accel(x)) if !x.is_finite() => {
                    return Err(format!("phase {n} (accelerate): not a number: {x}"));
                }
                PhaseKind::Cruise(Some(v)) if !(v.is_finite() && *v >= 0.0) => {
                    return Err(format!("phase {n} (cruise): speed must be ≥ 0, got {v}"));
                }
                _ => {}
            }
        }
        let roads = std::iter::once(&self.road).chain(self.road_changes.iter().map(|c| &c.road));
        for r in roads {
            if !(r.scale.is_finite() && r.scale > 0.0) {
                return Err(format!("friction_scale must be positive, got {}", r.scale));
            }
        }
        check_profile(&self.grade.points).map_err(|m| format!("grade: {m}"))?;
        if self.grade.points.iter().any(|p| p.1.abs() > 30.0) {
            return Err("grade must stay within ±30 %".into());
        }
        for (i, s) in self.sensors.iter().enumerate() {
            let k = s.spec.kind.name();
            let checks = [
                (
                    "rate_hz",
                    s.spec.rate_hz,
                    s.spec.rate_hz > 0.0 && s.spec.rate_hz <= 10_000.0,
                ),
                ("noise_sd", s.spec.noise_sd, s.spec.noise_sd >= 0.0),
                ("quantum", s.quantum, s.quantum >= 0.0),
                (
                    "latency_s",
                    s.latency_s,
                    s.latency_s >= 0.0 && s.latency_s < 10.0,
                ),
                ("bias", s.bias, true),
                (
                    "drop",
                    s.drops.probability,
                    (0.0..1.0).contains(&s.drops.probability),
                ),
                (
                    "burst_rate_hz",
                    s.drops.burst_rate_hz,
                    s.drops.burst_rate_hz >= 0.0,
                ),
                ("burst_len", s.drops.burst_len, s.drops.burst_len >= 0.0),
            ];
            for (name, v, ok) in checks {
                if !(v.is_finite() && ok) {
                    return Err(format!("sensor {k}: {name} out of range: {v}"));
                }
            }
            if self.sensors[..i].iter().any(|o| o.spec.kind == s.spec.kind) {
                return Err(format!("sensor {k} is listed twice"));
            }
        }
        Ok(())
    }
}

fn check_profile(points: &[(f64, f64)]) -> std::result::Result<(), String> {
    for w in points.windows(2) {
        if w[1].0.partial_cmp(&w[0].0) != Some(std::cmp::Ordering::Greater) {
            return Err(format!(
                "profile points must be in increasing order, got {} after {}",
                w[1].0, w[0].0
            ));
        }
    }
    if points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite())) {
        return Err("profile points must be numbers".into());
    }
    Ok(())
}

/// Plant state.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CarState {
    /// Vehicle speed v (m/s), ≥ 0.
    pub v: f64,
    /// Distance travelled (m).
    pub x: f64,
    /// Wheel speeds (rad/s), FL, FR, RL, RR, ≥ 0.
    pub omega: [f64; 4],
    /// Master brake pressure p (bar).
    pub p: f64,
}

impl CarState {
    fn add(&self, k: &CarState, a: f64) -> CarState {
        CarState {
            v: self.v + a * k.v,
            x: self.x + a * k.x,
            omega: std::array::from_fn(|i| self.omega[i] + a * k.omega[i]),
            p: self.p + a * k.p,
        }
    }
}

/// The quantities of one evaluation of the right-hand side.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Forces {
    pub theta: f64,
    /// Specific force a_x = v̇ + g sinθ (m/s²).
    pub a_x: f64,
    pub v_dot: f64,
    pub slip: [f64; 4],
    /// Utilised friction F_x/F_z of each wheel (braking positive).
    pub mu: [f64; 4],
    pub fz: [f64; 4],
    pub brake_torque: [f64; 4],
    pub aero: f64,
    pub roll: f64,
}

/// The inputs held over one integration segment.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Inputs {
    /// Delayed pressure command u(t) = u0 + slope·t (bar).
    u0: f64,
    slope: f64,
    /// Total drive torque at the wheels (N·m).
    drive: f64,
    /// Engine drag engaged.
    drag: bool,
    /// Hold everything still (stand).
    frozen: bool,
}

/// The plant on one road with one mass.
#[derive(Clone, Debug)]
pub struct CarPlant<'a> {
    pub params: CarParams,
    pub road: Road,
    pub grade: &'a GradeProfile,
}

impl CarPlant<'_> {
    /// The forces at a state (time `t`, drive torque and engine drag as given).
    pub fn forces(&self, s: &CarState, t: f64, held: bool) -> Forces {
        let p = &self.params;
        let m = p.mass_kg;
        let theta = self.grade.theta(t, s.x);
        let (l, h) = (p.wheelbase_m, p.cg_height_m);
        let l_r = l - p.cg_to_front_m;
        let v = s.v.max(0.0);
        let slip: [f64; 4] =
            std::array::from_fn(|i| slip(v, s.omega[i].max(0.0), p.wheel_radius_m, p.slip_eps));
        let coef: [f64; 4] =
            std::array::from_fn(|i| self.road.scale * self.road.curve(i).mu(slip[i]));
        let (mf, mr) = (0.5 * (coef[0] + coef[1]), 0.5 * (coef[2] + coef[3]));
        let cos = theta.cos();
        let a_f = m * G * cos * l_r / l;
        let a_r = m * G * cos * p.cg_to_front_m / l;
        let moving = v > 0.0;
        let aero = 0.5 * p.air_density * p.cd_a_m2 * v * v;
        let roll = if moving {
            p.rolling_resistance * m * G * cos
        } else {
            0.0
        };
        let a_x = (-mf * a_f - mr * a_r - aero - roll) / (m * (1.0 + (mr - mf) * h / l));
        let fz = |a_x: f64| {
            let ff = (a_f - m * a_x * h / l).max(0.0) * 0.5;
            let fr = (a_r + m * a_x * h / l).max(0.0) * 0.5;
            [ff, ff, fr, fr]
        };
        let mut v_dot = a_x - G * theta.sin();
        let mut a_x = a_x;
        if held || (!moving && v_dot < 0.0) {
            // Standing: the brakes (or static friction) hold the car; the ground force
            // balances gravity along the road.
            v_dot = 0.0;
            a_x = G * theta.sin();
        }
        let gains = p.brake_gains();
        Forces {
            theta,
            a_x,
            v_dot,
            slip,
            mu: coef,
            fz: fz(a_x),
            brake_torque: std::array::from_fn(|i| gains[i] * s.p.max(0.0)),
            aero,
            roll,
        }
    }

    fn engine_drag(&self, s: &CarState) -> f64 {
        let shares = self.params.driven.shares();
        let w: f64 = (0..4).map(|i| shares[i] * s.omega[i]).sum();
        self.params.engine_drag_nm * (w * self.params.wheel_radius_m / 2.0).clamp(0.0, 1.0)
    }

    fn deriv(&self, s: &CarState, t: f64, inp: &Inputs) -> CarState {
        if inp.frozen {
            return CarState {
                p: 0.0,
                ..CarState::default()
            };
        }
        let p = &self.params;
        let f = self.forces(s, t, false);
        let shares = p.driven.shares();
        let drag = if inp.drag { self.engine_drag(s) } else { 0.0 };
        let omega = std::array::from_fn(|i| {
            let net = p.wheel_radius_m * f.mu[i] * f.fz[i] - f.brake_torque[i]
                + shares[i] * (inp.drive - drag);
            if s.omega[i] > 0.0 {
                net / p.wheel_inertia_kg_m2
            } else {
                net.max(0.0) / p.wheel_inertia_kg_m2
            }
        });
        CarState {
            v: f.v_dot,
            x: s.v.max(0.0),
            omega,
            p: (inp.u0 + inp.slope * t - s.p) / p.actuator_tau_s,
        }
    }

    fn rk4(&self, s: &CarState, t: f64, h: f64, inp: &Inputs) -> CarState {
        let k1 = self.deriv(s, t, inp);
        let k2 = self.deriv(&s.add(&k1, 0.5 * h), t + 0.5 * h, inp);
        let k3 = self.deriv(&s.add(&k2, 0.5 * h), t + 0.5 * h, inp);
        let k4 = self.deriv(&s.add(&k3, h), t + h, inp);
        let mut n = CarState {
            v: s.v + h / 6.0 * (k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v),
            x: s.x + h / 6.0 * (k1.x + 2.0 * k2.x + 2.0 * k3.x + k4.x),
            omega: std::array::from_fn(|i| {
                s.omega[i]
                    + h / 6.0 * (k1.omega[i] + 2.0 * k2.omega[i] + 2.0 * k3.omega[i] + k4.omega[i])
            }),
            p: s.p + h / 6.0 * (k1.p + 2.0 * k2.p + 2.0 * k3.p + k4.p),
        };
        n.v = n.v.max(0.0);
        for w in &mut n.omega {
            *w = w.max(0.0);
        }
        n
    }

    /// The largest local stiffness of the wheel modes and the lag (1/s).
    fn stiffness(&self, s: &CarState, t: f64) -> f64 {
        let p = &self.params;
        let f = self.forces(s, t, false);
        let mut a: f64 = 0.0;
        for i in 0..4 {
            let d = self.road.scale * self.road.curve(i).dmu(f.slip[i]).abs();
            let vbar = s.v.max(s.omega[i] * p.wheel_radius_m).max(p.slip_eps);
            let wheel = p.wheel_radius_m * p.wheel_radius_m * f.fz[i] * d / p.wheel_inertia_kg_m2;
            a = a.max((wheel + f.fz[i] * d / p.mass_kg) / vbar);
        }
        a + 1.0 / p.actuator_tau_s
    }
}

/// Ground truth of the car at one instant (SI units; angles in rad).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CarTruthRow {
    pub t: f64,
    pub phase: &'static str,
    pub v: f64,
    pub distance: f64,
    /// v̇ and the specific force a_x = v̇ + g sinθ (no sensor bias).
    pub accel: f64,
    pub a_x: f64,
    pub grade: f64,
    pub mass: f64,
    /// Utilised friction of the car, −(sum of tyre forces)/(m g cosθ), braking positive.
    pub mu: f64,
    pub omega_fl: f64,
    pub omega_fr: f64,
    pub omega_rl: f64,
    pub omega_rr: f64,
    pub slip_fl: f64,
    pub slip_fr: f64,
    pub slip_rl: f64,
    pub slip_rr: f64,
    pub mu_fl: f64,
    pub mu_fr: f64,
    pub mu_rl: f64,
    pub mu_rr: f64,
    pub fz_fl: f64,
    pub fz_fr: f64,
    pub fz_rl: f64,
    pub fz_rr: f64,
    pub brake_pressure: f64,
    pub brake_torque: f64,
    pub drive_torque: f64,
    pub surface: Surface,
    pub surface_right: Surface,
    pub friction_scale: f64,
}

/// What happened in a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CarSummary {
    pub t_end: f64,
    pub end: CarState,
    /// Samples emitted and dropped.
    pub samples: u64,
    pub dropped: u64,
    pub steps: u64,
    /// Time with at least one wheel locked while moving (s).
    pub locked_s: f64,
    /// Phases completed.
    pub phases: usize,
}

/// Run the car, calling `on_sample` for every sensor reading in time-stamp order (stamps
/// include the latency) and `on_truth` at every wheel-speed sample instant (dropped or not).
pub fn run(
    cfg: &CarConfig,
    params: &CarParams,
    on_sample: &mut dyn FnMut(&Sample),
    on_truth: &mut dyn FnMut(&CarTruthRow),
) -> Result<CarSummary> {
    params
        .validate()
        .map_err(|m| Error::input(format!("car parameters: {m}")))?;
    cfg.validate()
        .map_err(|m| Error::input(format!("car simulation settings: {m}")))?;
    for p in &cfg.phases {
        if let Some(m) = p.mass_kg {
            CarParams {
                mass_kg: m,
                ..*params
            }
            .validate()
            .map_err(|e| Error::input(format!("car parameters: {e}")))?;
        }
    }
    let mut sim = CarSim::new(cfg, params);
    sim.run(on_sample, on_truth)
}

/// The brake or drive command source of the current phase.
enum Ctl {
    None,
    Slip(Pid),
    Decel { integ: f64 },
    Pressure,
    Drive { integ: f64 },
}

struct SensorState {
    next_n: u64,
    rng: Rng,
    burst_left: u64,
}

struct CarSim<'a> {
    cfg: &'a CarConfig,
    params: CarParams,
    road: Road,
    s: CarState,
    t: f64,
    phase: usize,
    phase_t0: f64,
    phase_x0: f64,
    cruise_v: f64,
    ctl: Ctl,
    next_k: u64,
    line: DelayLine,
    drive: f64,
    sensors: Vec<SensorState>,
    pending: Vec<(f64, u64, Sample)>,
    seq: u64,
    road_applied: Vec<bool>,
    wheel_instants: u64,
    summary: CarSummary,
}

impl<'a> CarSim<'a> {
    fn new(cfg: &'a CarConfig, params: &CarParams) -> CarSim<'a> {
        let r = params.wheel_radius_m;
        CarSim {
            cfg,
            params: *params,
            road: cfg.road,
            s: CarState {
                v: cfg.v0,
                x: 0.0,
                omega: [cfg.v0 / r; 4],
                p: 0.0,
            },
            t: 0.0,
            phase: 0,
            phase_t0: 0.0,
            phase_x0: 0.0,
            cruise_v: cfg.v0,
            ctl: Ctl::None,
            next_k: 0,
            line: DelayLine::new(params.actuator_delay_s, 0.0),
            drive: 0.0,
            sensors: cfg
                .sensors
                .iter()
                .map(|s| SensorState {
                    next_n: 0,
                    rng: Rng::with_stream(cfg.seed, s.spec.kind.stream()),
                    burst_left: 0,
                })
                .collect(),
            pending: Vec::new(),
            seq: 0,
            road_applied: vec![false; cfg.road_changes.len()],
            wheel_instants: 0,
            summary: CarSummary {
                t_end: 0.0,
                end: CarState::default(),
                samples: 0,
                dropped: 0,
                steps: 0,
                locked_s: 0.0,
                phases: 0,
            },
        }
    }

    fn plant(&self) -> CarPlant<'a> {
        CarPlant {
            params: self.params,
            road: self.road,
            grade: &self.cfg.grade,
        }
    }

    fn cur(&self) -> &'a Phase {
        &self.cfg.phases[self.phase]
    }

    /// Enter phase `self.phase` at the current instant.
    fn enter_phase(&mut self) {
        let ph = self.cur();
        self.phase_t0 = self.t;
        self.phase_x0 = self.s.x;
        if let Some(m) = ph.mass_kg {
            self.params.mass_kg = m;
        }
        self.cruise_v = match ph.kind {
            PhaseKind::Cruise(Some(v)) => v,
            _ => self.s.v,
        };
        self.ctl = match &ph.kind {
            PhaseKind::Brake(BrakeCmd::Slip { .. }) => {
                Ctl::Slip(Pid::new(self.cfg.gains.slip, 0.0, self.params.p_max_bar))
            }
            PhaseKind::Brake(BrakeCmd::Decel { .. }) => Ctl::Decel { integ: 0.0 },
            PhaseKind::Brake(BrakeCmd::Pressure { .. }) => Ctl::Pressure,
            PhaseKind::Accelerate(_) | PhaseKind::Cruise(_) => Ctl::Drive { integ: 0.0 },
            PhaseKind::Coast => Ctl::None,
            PhaseKind::Stand => {
                self.s.v = 0.0;
                self.s.omega = [0.0; 4];
                Ctl::None
            }
        };
        // Phases without a brake release it (through the actuator); stand holds it.
        match ph.kind {
            PhaseKind::Accelerate(_) | PhaseKind::Cruise(_) | PhaseKind::Coast => {
                self.line.push(self.t, 0.0)
            }
            PhaseKind::Stand => {}
            PhaseKind::Brake(_) => {}
        }
        if !matches!(ph.kind, PhaseKind::Accelerate(_) | PhaseKind::Cruise(_)) {
            self.drive = 0.0;
        }
        // Controllers sample on the global grid k·ts from their first instant at or after now.
        self.next_k = (self.t / self.cfg.gains.ts - 1e-9).ceil().max(0.0) as u64;
    }

    fn standing(&self) -> bool {
        matches!(self.cur().kind, PhaseKind::Stand)
    }

    fn ctl_time(&self) -> f64 {
        self.next_k as f64 * self.cfg.gains.ts
    }

    fn pressure_profile(&self) -> Option<&'a [(f64, f64)]> {
        match &self.cur().kind {
            PhaseKind::Brake(BrakeCmd::Pressure { profile }) => Some(profile),
            _ => None,
        }
    }

    /// Controller samples at the current instant.
    fn control(&mut self) {
        if self.ctl_time() <= self.t + TIME_TOL {
            let plant = self.plant();
            let f = plant.forces(&self.s, self.t, false);
            let p = self.params;
            let ts = self.cfg.gains.ts;
            let g = self.cfg.gains;
            let te = self.t - self.phase_t0;
            // Resistances the feedforward cancels: aero, rolling, grade (N).
            let resist = f.aero + f.roll + p.mass_kg * G * f.theta.sin();
            let kind = &self.cfg.phases[self.phase].kind;
            let engine = plant.engine_drag(&self.s) / p.wheel_radius_m;
            match (&mut self.ctl, kind) {
                (Ctl::Slip(pid), PhaseKind::Brake(BrakeCmd::Slip { target })) => {
                    let y = (0..4)
                        .map(|i| self.s.v - self.s.omega[i] * p.wheel_radius_m)
                        .fold(f64::MIN, f64::max);
                    let u = pid.update(target * self.s.v, y);
                    self.line.push(self.t, u);
                }
                (Ctl::Decel { integ }, PhaseKind::Brake(BrakeCmd::Decel { profile })) => {
                    let d = interp(profile, te).max(0.0);
                    let force = p.mass_kg * d - resist - engine;
                    let ff = force * p.wheel_radius_m / p.total_brake_gain();
                    let e = d + f.v_dot;
                    let u = ff + g.decel_kp * e + *integ;
                    let uc = u.clamp(0.0, p.p_max_bar);
                    if u == uc || (u > uc) == (e < 0.0) {
                        *integ += g.decel_ki * ts * e;
                    }
                    self.line.push(self.t, uc);
                }
                (Ctl::Drive { integ }, PhaseKind::Accelerate(_) | PhaseKind::Cruise(_)) => {
                    let target = match kind {
                        PhaseKind::Accelerate(Drive::Torque(tq)) => {
                            self.drive = tq.clamp(0.0, p.max_drive_nm);
                            None
                        }
                        PhaseKind::Accelerate(Drive::Accel(a)) => Some(*a),
                        _ => Some(g.cruise_k * (self.cruise_v - self.s.v)),
                    };
                    if let Some(a) = target {
                        let ff = (p.mass_kg * a + resist) * p.wheel_radius_m;
                        let e = a - f.v_dot;
                        let u = ff + g.accel_kp * e + *integ;
                        let uc = u.clamp(0.0, p.max_drive_nm);
                        if u == uc || (u > uc) == (e < 0.0) {
                            *integ += g.accel_ki * ts * e;
                        }
                        self.drive = uc;
                    }
                }
                _ => {}
            }
            self.next_k += 1;
        }
        self.line.advance_to(self.t, TIME_TOL);
    }

    /// The next event strictly after now (or `None` when only the phase's speed/distance
    /// ends it, then the caller uses a horizon).
    fn next_event(&self) -> f64 {
        let t = self.t;
        let mut te = t + 1.0;
        let mut consider = |c: f64| {
            if c > t + TIME_TOL && c < te {
                te = c;
            }
        };
        for (i, s) in self.cfg.sensors.iter().enumerate() {
            consider(self.sensors[i].next_n as f64 / s.spec.rate_hz);
        }
        if !matches!(self.ctl, Ctl::None | Ctl::Pressure) {
            consider(self.ctl_time());
        }
        if let Some(s) = self.line.next_switch() {
            consider(s);
        }
        if let Some(prof) = self.pressure_profile() {
            for &(tk, _) in prof {
                consider(self.phase_t0 + tk + self.params.actuator_delay_s);
            }
        }
        if let Some(d) = self.cur().duration_s {
            consider(self.phase_t0 + d);
        }
        if let Some(d) = self.cfg.duration_s {
            consider(d);
        }
        for (c, done) in self.cfg.road_changes.iter().zip(&self.road_applied) {
            if let (At::Time(tc), false) = (c.at, done) {
                consider(tc);
            }
        }
        te
    }

    /// The delayed pressure command on the segment [t, te] as u0 + slope·t.
    fn command(&self, te: f64) -> (f64, f64) {
        match self.pressure_profile() {
            Some(prof) => {
                let d = self.params.actuator_delay_s;
                let mid = 0.5 * (self.t + te) - d - self.phase_t0;
                if mid < 0.0 {
                    // Before the profile reaches the actuator: the previous phase's command.
                    return (self.line.output(), 0.0);
                }
                let i = prof.partition_point(|p| p.0 <= mid);
                let mut slope = if i > 0 && i < prof.len() {
                    (prof[i].1 - prof[i - 1].1) / (prof[i].0 - prof[i - 1].0)
                } else {
                    0.0
                };
                // The command is limited to [0, p_max]: at the segment's midpoint (a held
                // limit has no slope). Not the intercept u0, which is the affine piece's value
                // at t = 0, long before a phase that starts later.
                let raw = interp(prof, mid);
                let at_mid = raw.clamp(0.0, self.params.p_max_bar);
                if at_mid != raw {
                    slope = 0.0;
                }
                // u(t) = at_mid + slope·(t − d − t0 − mid)
                (at_mid - slope * (mid + d + self.phase_t0), slope)
            }
            None => (self.line.output(), 0.0),
        }
    }

    /// True when the current phase has ended at the current state.
    fn phase_done(&self) -> bool {
        let ph = self.cur();
        if ph
            .duration_s
            .is_some_and(|d| self.t >= self.phase_t0 + d - TIME_TOL)
            || ph.distance_m.is_some_and(|d| self.s.x - self.phase_x0 >= d)
        {
            return true;
        }
        let braking = matches!(ph.kind, PhaseKind::Brake(_) | PhaseKind::Coast);
        if let Some(v) = ph.until_speed {
            let reached = match ph.kind {
                PhaseKind::Accelerate(_) => self.s.v >= v,
                _ => self.s.v <= v,
            };
            if reached {
                return true;
            }
        }
        if braking && self.s.v < self.cfg.v_stop {
            return true;
        }
        false
    }

    fn apply_distance_roads(&mut self) {
        for (i, c) in self.cfg.road_changes.iter().enumerate() {
            let due = match c.at {
                At::Time(tc) => tc <= self.t + TIME_TOL,
                At::Distance(xc) => xc <= self.s.x,
            };
            if due && !self.road_applied[i] {
                self.road_applied[i] = true;
                self.road = c.road;
            }
        }
    }

    fn integrate_to(&mut self, te: f64) -> Result<()> {
        let plant = self.plant();
        let frozen = matches!(self.cur().kind, PhaseKind::Stand);
        let (u0, slope) = self.command(te);
        let inp = Inputs {
            u0,
            slope,
            drive: self.drive,
            drag: matches!(self.cur().kind, PhaseKind::Coast | PhaseKind::Brake(_)),
            frozen,
        };
        let t0 = self.t;
        let span = te - t0;
        if frozen {
            // Standing: nothing moves; the held pressure stays.
            self.t = te;
            return Ok(());
        }
        let h_max = self.cfg.dt.min(1.0 / plant.stiffness(&self.s, t0));
        let n = ((span / h_max) - 1e-9).ceil().max(1.0) as u64;
        let h = span / n as f64;
        for i in 0..n {
            let ti = t0 + i as f64 * h;
            self.s = plant.rk4(&self.s, ti, h, &inp);
            self.summary.steps += 1;
            if self.summary.steps > MAX_STEPS {
                return Err(Error::input(format!(
                    "car simulation: more than {MAX_STEPS} RK4 steps by t = {ti:.3} s (the wheel mode is too stiff: check wheel_inertia_kg_m2 and the radius)"
                )));
            }
            if self.s.v > self.params.slip_eps && self.s.omega.contains(&0.0) {
                self.summary.locked_s += h;
            }
            self.t = t0 + (i + 1) as f64 * h;
            let road_due = self
                .cfg
                .road_changes
                .iter()
                .zip(&self.road_applied)
                .any(|(c, done)| matches!(c.at, At::Distance(xc) if !done && xc <= self.s.x));
            if i + 1 < n && (self.phase_done() || road_due) {
                return Ok(());
            }
        }
        self.t = te;
        Ok(())
    }

    fn truth(&self) -> CarTruthRow {
        let f = self.plant().forces(&self.s, self.t, self.standing());
        let s = &self.s;
        let m = self.params.mass_kg;
        let tyre: f64 = (0..4).map(|i| f.mu[i] * f.fz[i]).sum();
        CarTruthRow {
            t: self.t,
            phase: self.cur().kind.name(),
            v: s.v,
            distance: s.x,
            accel: f.v_dot,
            a_x: f.a_x,
            grade: f.theta,
            mass: m,
            mu: tyre / (m * G * f.theta.cos()),
            omega_fl: s.omega[0],
            omega_fr: s.omega[1],
            omega_rl: s.omega[2],
            omega_rr: s.omega[3],
            slip_fl: f.slip[0],
            slip_fr: f.slip[1],
            slip_rl: f.slip[2],
            slip_rr: f.slip[3],
            mu_fl: f.mu[0],
            mu_fr: f.mu[1],
            mu_rl: f.mu[2],
            mu_rr: f.mu[3],
            fz_fl: f.fz[0],
            fz_fr: f.fz[1],
            fz_rl: f.fz[2],
            fz_rr: f.fz[3],
            brake_pressure: s.p,
            brake_torque: f.brake_torque.iter().sum(),
            drive_torque: self.drive,
            surface: self.road.surface_left,
            surface_right: self.road.surface_right,
            friction_scale: self.road.scale,
        }
    }

    /// Sample every sensor due now; queue the samples by stamp.
    fn sample(&mut self, on_truth: &mut dyn FnMut(&CarTruthRow)) {
        let mut forces = None;
        for i in 0..self.cfg.sensors.len() {
            let spec = self.cfg.sensors[i];
            let rate = spec.spec.rate_hz;
            if self.sensors[i].next_n as f64 / rate > self.t + TIME_TOL {
                continue;
            }
            while self.sensors[i].next_n as f64 / rate <= self.t + TIME_TOL {
                self.sensors[i].next_n += 1;
            }
            let f = *forces
                .get_or_insert_with(|| self.plant().forces(&self.s, self.t, self.standing()));
            let s = self.s;
            let p = self.params;
            let st = &mut self.sensors[i];
            let sd = spec.spec.noise_sd;
            let q = spec.quantum;
            let mut meas = |x: f64| {
                let y = x + sd * st.rng.normal();
                if q > 0.0 { (y / q).round() * q } else { y }
            };
            let values = match spec.spec.kind {
                SensorKind::WheelSpeeds => std::array::from_fn(|k| meas(s.omega[k])),
                SensorKind::WheelSpeedsKph => {
                    std::array::from_fn(|k| meas(s.omega[k] * p.wheel_radius_m * 3.6))
                }
                SensorKind::Brake => {
                    let pm = meas(s.p);
                    [pm, p.total_brake_gain() * pm, 0.0, 0.0]
                }
                SensorKind::BrakeTotal => [meas(f.brake_torque.iter().sum::<f64>()), 0.0, 0.0, 0.0],
                SensorKind::VehicleSpeed => [meas(s.v), 0.0, 0.0, 0.0],
                SensorKind::Accel => [meas(f.a_x + spec.bias), 0.0, 0.0, 0.0],
            };
            // Drops: a burst in progress, a new burst, a single drop.
            let d = spec.drops;
            let dropped = if st.burst_left > 0 {
                st.burst_left -= 1;
                true
            } else if d.burst_rate_hz > 0.0 && st.rng.uniform() < d.burst_rate_hz / rate {
                // Geometric length with mean burst_len (≥ 1 frame).
                let pq = 1.0 / d.burst_len.max(1.0);
                let mut len = 1u64;
                while st.rng.uniform() >= pq && len < 1_000_000 {
                    len += 1;
                }
                st.burst_left = len - 1;
                true
            } else {
                d.probability > 0.0 && st.rng.uniform() < d.probability
            };
            if matches!(
                spec.spec.kind,
                SensorKind::WheelSpeeds | SensorKind::WheelSpeedsKph
            ) && !self.cfg.sensors[..i].iter().any(|o| {
                matches!(
                    o.spec.kind,
                    SensorKind::WheelSpeeds | SensorKind::WheelSpeedsKph
                )
            }) {
                if self
                    .wheel_instants
                    .is_multiple_of(u64::from(self.cfg.truth_every.max(1)))
                {
                    on_truth(&self.truth());
                }
                self.wheel_instants += 1;
            }
            if dropped {
                self.summary.dropped += 1;
                continue;
            }
            let stamp = self.t + spec.latency_s;
            self.pending.push((
                stamp,
                self.seq,
                Sample {
                    t: stamp,
                    kind: spec.spec.kind,
                    values,
                },
            ));
            self.seq += 1;
        }
    }

    /// Emit the queued samples stamped at or before `t` (all when `t` is ∞), in stamp order.
    fn flush(&mut self, t: f64, on_sample: &mut dyn FnMut(&Sample)) {
        if self.pending.is_empty() {
            return;
        }
        self.pending
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let n = self.pending.partition_point(|p| p.0 <= t + TIME_TOL);
        for (_, _, s) in self.pending.drain(..n) {
            on_sample(&s);
            self.summary.samples += 1;
        }
    }

    fn run(
        &mut self,
        on_sample: &mut dyn FnMut(&Sample),
        on_truth: &mut dyn FnMut(&CarTruthRow),
    ) -> Result<CarSummary> {
        self.apply_distance_roads();
        self.enter_phase();
        loop {
            self.apply_distance_roads();
            while self.phase_done() {
                let stop = matches!(self.cur().kind, PhaseKind::Brake(_))
                    && self.s.v < self.cfg.v_stop
                    && self.cur().until_speed.is_none_or(|v| v < self.cfg.v_stop);
                if stop {
                    self.s.v = 0.0;
                    self.s.omega = [0.0; 4];
                }
                self.summary.phases += 1;
                self.phase += 1;
                if self.phase == self.cfg.phases.len() {
                    break;
                }
                self.enter_phase();
            }
            if self.phase == self.cfg.phases.len() {
                break;
            }
            let out_of_time = self.cfg.duration_s.is_some_and(|d| self.t >= d - TIME_TOL);
            self.control();
            self.sample(on_truth);
            self.flush(self.t, on_sample);
            if out_of_time {
                break;
            }
            let te = self.next_event();
            self.integrate_to(te)?;
        }
        self.phase = self.cfg.phases.len() - 1;
        self.flush(f64::INFINITY, on_sample);
        self.summary.t_end = self.t;
        self.summary.end = self.s;
        Ok(self.summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interp_is_piecewise_linear_and_constant_outside() {
        let p = [(0.0, 0.0), (1.0, 2.0), (3.0, 2.0)];
        assert_eq!(interp(&p, -1.0), 0.0);
        assert!((interp(&p, 0.25) - 0.5).abs() < 1e-12);
        assert_eq!(interp(&p, 2.0), 2.0);
        assert_eq!(interp(&p, 9.0), 2.0);
        assert_eq!(interp(&[], 9.0), 0.0);
    }

    /// A pressure ramp that starts after a cruise reaches the actuator `actuator_delay_s`
    /// after the phase starts and rises at its rate from there: the first-order actuator's
    /// pressure is the closed form k·(s − τ·(1 − e^(−s/τ))), s the time since the ramp
    /// reached it (the brake phase's start is a controller/sensor instant of the run).
    #[test]
    fn a_pressure_ramp_runs_on_the_phase_clock() {
        let rate = 100.0;
        let cfg = CarConfig {
            phases: vec![
                Phase::new(PhaseKind::Cruise(None)).for_s(0.5),
                Phase::new(PhaseKind::Brake(BrakeCmd::ramp_hold(rate, 100.0))).for_s(0.5),
            ],
            ..CarConfig::default()
        };
        let params = CarParams::default();
        let (d, tau) = (params.actuator_delay_s, params.actuator_tau_s);
        let mut rows = Vec::new();
        run(&cfg, &params, &mut |_| {}, &mut |t| {
            rows.push((t.t, t.brake_pressure))
        })
        .unwrap();
        let mut checked = 0;
        for (t, p) in rows {
            let s = t - 0.5 - d;
            let want = if s <= 0.0 {
                0.0
            } else {
                rate * (s - tau * (1.0 - (-s / tau).exp()))
            };
            assert!(
                (p - want).abs() < 0.05,
                "t {t}: pressure {p} bar, expected {want}"
            );
            checked += usize::from(s > 0.1);
        }
        assert!(checked > 10, "{checked} samples into the ramp");
    }

    #[test]
    fn static_loads_sum_to_weight() {
        let p = CarParams::default();
        let sum: f64 = p.static_loads().iter().sum();
        assert!((sum - p.mass_kg * G).abs() < 1e-9);
    }
}
