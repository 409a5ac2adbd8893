//! The state observer: an extended Kalman filter on the plant file's model.
//!
//! With a lagging thermistor and a late heater the reading alone does not
//! say where the spring is: it is already hotter than the reading when a
//! controller decides, and the heat commanded a moment ago has not arrived.
//! The observer runs the shared plant model ([`crate::plant::Plant`], with
//! every effect the plant file enables, actuation delay included) alongside
//! the real plant, and corrects its state with each measurement. Besides the
//! model's own states it estimates one more: a constant **unmodelled heat
//! flow** into the spring (W), the disturbance that absorbs whatever the model
//! gets wrong (h, heater power, ambient, a sensor's static error), so a
//! controller that drives the model's prediction to the setpoint holds the
//! *measurement* there without offset. On request (`room_noise_c`) it also
//! estimates a **room offset** (°C): a room error is a heat flow that the fan
//! scales (h·A·ΔT), which one constant heat flow cannot follow across a fan
//! switch. `sysid`'s prediction scores use it; the MPC's defaults leave it off.
//!
//! Jacobians are finite differences of the model's own step, so every effect
//! is linearised the same way and no hand-written derivative can drift from
//! the physics. Cost: up to ten model steps per control period (µs).

use crate::actions::{Action, Actuation};
use crate::plant::{Plant, PlantParams, PlantState};
use serde::{Deserialize, Serialize};

/// Tuning of the filter. Noise figures are standard deviations per √s (the
/// random walk a state may take that the model does not explain).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// Spring temperature, °C/√s.
    pub spring_noise_c: f64,
    /// Chamber air temperature (enclosure effect), °C/√s.
    pub enclosure_noise_c: f64,
    /// Unmodelled heat flow, W/√s: how fast the disturbance estimate may move.
    pub disturbance_noise_w: f64,
    /// Initial uncertainty of the unmodelled heat flow, W.
    pub initial_disturbance_w: f64,
    /// Unmodelled room error, °C/√s: how fast a room offset may move. With
    /// `initial_room_c` 0 too (the default) the room offset is not estimated.
    /// A room error is a heat flow that changes with the fan (h·A·ΔT), which
    /// the constant unmodelled heat cannot follow across a fan switch.
    pub room_noise_c: f64,
    /// Initial uncertainty of the room offset, °C.
    pub initial_room_c: f64,
    /// Multiplies the random walk of the model's own states (spring, sensor,
    /// chamber air and walls, fan speed, phase fraction); 0 trusts the model's
    /// dynamics entirely and leaves the corrections to the disturbances.
    pub state_noise_scale: f64,
    /// Measurement noise, °C; `None` derives it from the plant file's sensor
    /// noise plus the ADC's quantisation.
    pub measurement_noise_c: Option<f64>,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        ObserverConfig {
            spring_noise_c: 0.01,
            enclosure_noise_c: 0.01,
            disturbance_noise_w: 0.003,
            initial_disturbance_w: 0.1,
            room_noise_c: 0.0,
            initial_room_c: 0.0,
            state_noise_scale: 1.0,
            measurement_noise_c: None,
        }
    }
}

/// Number of estimated quantities: spring, sensor, enclosure, fan speed,
/// austenite fraction, unmodelled heat, the enclosure's walls, the room's offset.
const N: usize = 8;
const SPRING: usize = 0;
const SENSOR: usize = 1;
const ENCLOSURE: usize = 2;
const FAN: usize = 3;
const PHASE: usize = 4;
const HEAT: usize = 5;
const WALL: usize = 6;
const ROOM: usize = 7;
// Small dense matrices; the filter's algebra reads best with explicit
// indices (hence `needless_range_loop` allowed on its three functions).
type Mat = [[f64; N]; N];

/// What the observer believes now.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub spring_c: f64,
    /// What the thermistor element reads (before noise).
    pub sensed_c: f64,
    pub unmodelled_heat_w: f64,
}

/// Extended Kalman filter over the shared plant model.
#[derive(Debug, Clone)]
pub struct PlantObserver {
    cfg: ObserverConfig,
    params: PlantParams,
    /// The model at the current estimate, its disturbances and commands in
    /// flight included.
    plant: Plant,
    p: Mat,
    active: [bool; N],
    /// Index measured by the thermistor.
    measured: usize,
    r_c2: f64,
    primed: bool,
}

/// The estimate as a vector: the model's state and its two disturbances,
/// all held by the plant itself.
fn to_vec(plant: &Plant) -> [f64; N] {
    let x = plant.state();
    [
        x.spring_c,
        x.sensor_c,
        x.enclosure_c,
        x.fan_speed,
        x.austenite_fraction,
        plant.unmodelled_heat_w(),
        x.wall_c,
        plant.room_offset_c(),
    ]
}

/// Put the estimate `v` into `plant` (commands in flight are kept).
fn set_vec(plant: &mut Plant, v: &[f64; N]) {
    plant.set_state(PlantState {
        spring_c: v[SPRING],
        sensor_c: v[SENSOR],
        enclosure_c: v[ENCLOSURE],
        wall_c: v[WALL],
        fan_speed: v[FAN].clamp(0.0, 1.0),
        austenite_fraction: v[PHASE].clamp(0.0, 1.0),
    });
    plant.set_unmodelled_heat_w(v[HEAT]);
    plant.set_room_offset_c(v[ROOM]);
}

impl PlantObserver {
    pub fn new(params: PlantParams, cfg: ObserverConfig) -> PlantObserver {
        let e = &params.effects;
        let lag = e.sensor_lag.is_some_and(|s| s.tau_s > 0.0);
        let active = [
            true,
            lag,
            e.enclosure_heating.is_some(),
            e.fan_dynamics.is_some_and(|f| f.tau_s > 0.0),
            e.latent_heat.is_some(),
            true,
            e.enclosure_heating.is_some_and(|c| c.wall().is_some()),
            cfg.room_noise_c > 0.0 || cfg.initial_room_c > 0.0,
        ];
        let sensor_std = params.sensor.noise_std_c;
        // One ADC count is ≈ 0.03–0.1 °C over the range; uniform quantisation error.
        let lsb_c = 0.08;
        let r = cfg
            .measurement_noise_c
            .unwrap_or_else(|| (sensor_std * sensor_std + lsb_c * lsb_c / 12.0).sqrt())
            .max(1e-3);
        PlantObserver {
            cfg,
            plant: Plant::new(params.clone(), 0),
            params,
            p: [[0.0; N]; N],
            active,
            measured: if lag { SENSOR } else { SPRING },
            r_c2: r * r,
            primed: false,
        }
    }

    /// Forget everything; the next measurement initialises the estimate.
    pub fn reset(&mut self) {
        self.plant = Plant::new(self.params.clone(), 0);
        self.p = [[0.0; N]; N];
        self.primed = false;
    }

    pub fn is_primed(&self) -> bool {
        self.primed
    }

    /// One control period: `applied` acted on the real plant for the `dt_s`
    /// that just ended (`None` on the first tick), and the thermistor now
    /// reads `measured_c`.
    pub fn update(&mut self, applied: Option<Action>, dt_s: f64, measured_c: f64) {
        self.update_actuated(applied.map(Action::actuation), dt_s, measured_c);
    }

    /// [`PlantObserver::update`] with what was applied as a duty and a fan
    /// state (a recording's columns, which need not be one of the 12 actions).
    pub fn update_actuated(&mut self, applied: Option<Actuation>, dt_s: f64, measured_c: f64) {
        if !measured_c.is_finite() {
            // Nothing to correct with; the prediction still advances.
            if self.primed
                && let Some(a) = applied
            {
                self.predict(a, dt_s);
            }
            return;
        }
        match (self.primed, applied) {
            (true, Some(a)) if dt_s > 0.0 => self.predict(a, dt_s),
            (true, _) => {}
            (false, _) => {
                self.initialise(measured_c);
                return;
            }
        }
        self.correct(measured_c);
    }

    #[allow(clippy::needless_range_loop)]
    fn initialise(&mut self, measured_c: f64) {
        self.plant = Plant::new(self.params.clone(), 0);
        // A fresh plant: no unmodelled heat, no room offset.
        self.plant.set_temperature(measured_c);
        let init_std = [
            1.0,
            0.5,
            3.0,
            0.5,
            0.3,
            self.cfg.initial_disturbance_w,
            3.0,
            self.cfg.initial_room_c,
        ];
        self.p = [[0.0; N]; N];
        for i in 0..N {
            if self.active[i] {
                self.p[i][i] = init_std[i] * init_std[i];
            }
        }
        self.primed = true;
    }

    /// The model's step from an estimate vector.
    fn step_from(&self, v: &[f64; N], actuation: Actuation, dt_s: f64) -> [f64; N] {
        let mut plant = self.plant.clone();
        set_vec(&mut plant, v);
        plant.step(actuation, dt_s);
        to_vec(&plant)
    }

    #[allow(clippy::needless_range_loop)]
    fn predict(&mut self, actuation: Actuation, dt_s: f64) {
        let x = to_vec(&self.plant);
        // Jacobian by forward differences of the model's own step.
        let base = self.step_from(&x, actuation, dt_s);
        let eps = [1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4, 1e-3, 1e-3];
        let mut f = [[0.0; N]; N];
        for j in 0..N {
            if !self.active[j] {
                continue;
            }
            let mut xp = x;
            xp[j] += eps[j];
            let fp = self.step_from(&xp, actuation, dt_s);
            for i in 0..N {
                f[i][j] = (fp[i] - base[i]) / eps[j];
            }
        }
        // P ← F P Fᵀ + Q.
        let mut fp = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                fp[i][j] = (0..N).map(|k| f[i][k] * self.p[k][j]).sum();
            }
        }
        let mut p = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                p[i][j] = (0..N).map(|k| fp[i][k] * f[j][k]).sum();
            }
        }
        let k = self.cfg.state_noise_scale.max(0.0);
        let q = [
            k * self.cfg.spring_noise_c,
            k * self.cfg.spring_noise_c * 0.1,
            k * self.cfg.enclosure_noise_c,
            k * 0.01,
            k * 0.01,
            self.cfg.disturbance_noise_w,
            k * self.cfg.enclosure_noise_c,
            self.cfg.room_noise_c,
        ];
        for i in 0..N {
            if self.active[i] {
                p[i][i] += q[i] * q[i] * dt_s;
            } else {
                p[i] = [0.0; N];
                for row in p.iter_mut() {
                    row[i] = 0.0;
                }
            }
        }
        self.p = p;
        // Advance the model itself (it keeps the command in its delay line).
        self.plant.step(actuation, dt_s);
    }

    #[allow(clippy::needless_range_loop)]
    fn correct(&mut self, measured_c: f64) {
        let m = self.measured;
        let mut x = to_vec(&self.plant);
        let innovation = measured_c - x[m];
        let s = self.p[m][m] + self.r_c2;
        if s <= 0.0 || !s.is_finite() {
            return;
        }
        let k: [f64; N] = std::array::from_fn(|i| self.p[i][m] / s);
        for i in 0..N {
            x[i] += k[i] * innovation;
        }
        let row_m = self.p[m];
        for i in 0..N {
            for j in 0..N {
                self.p[i][j] -= k[i] * row_m[j];
            }
        }
        // Keep P symmetric against rounding.
        for i in 0..N {
            for j in (i + 1)..N {
                let v = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = v;
                self.p[j][i] = v;
            }
        }
        set_vec(&mut self.plant, &x);
    }

    /// The current estimate.
    pub fn estimate(&self) -> Estimate {
        Estimate {
            spring_c: self.plant.true_temp_c(),
            sensed_c: self.plant.sensed_temp_c(),
            unmodelled_heat_w: self.plant.unmodelled_heat_w(),
        }
    }

    /// The model at the estimate — commands in flight and the disturbance
    /// included — to predict the future from (clone it per candidate).
    pub fn predictor(&self) -> &Plant {
        &self.plant
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::effects::{ActuationDelay, SensorLag};

    fn lagged() -> PlantParams {
        let mut p = PlantParams::nominal();
        p.effects.sensor_lag = Some(SensorLag::plain(2.5));
        p.effects.actuation_delay = Some(ActuationDelay { delay_s: 1.0 });
        p
    }

    /// Run the observer on a plant driven by `duty`, return (true spring, estimate) pairs.
    fn track(
        truth: PlantParams,
        model: PlantParams,
        duty: impl Fn(usize) -> Action,
    ) -> Vec<(f64, Estimate)> {
        let mut plant = Plant::new(truth, 5);
        let mut obs = PlantObserver::new(model, ObserverConfig::default());
        let mut applied = None;
        let mut out = Vec::new();
        for k in 0..600 {
            let y = plant.measure().temp_c;
            obs.update(applied, 0.5, y);
            out.push((plant.true_temp_c(), obs.estimate()));
            let a = duty(k);
            plant.step(a.actuation(), 0.5);
            applied = Some(a);
        }
        out
    }

    #[test]
    fn sees_through_the_lag_to_the_spring() {
        // Heating at full power: the reading trails the spring by ≈ rate · τ.
        let trace = track(lagged(), lagged(), |k| {
            if k < 60 {
                Action::FULL_HEAT
            } else {
                Action::heat_level(3)
            }
        });
        let (truth, est) = trace[50];
        assert!(
            truth - est.sensed_c > 2.0,
            "reading trails: {truth} vs {}",
            est.sensed_c
        );
        assert!(
            (truth - est.spring_c).abs() < 0.5,
            "estimate {} vs truth {truth}",
            est.spring_c
        );
        // At steady state the estimate follows the spring within the noise.
        let (truth, est) = trace[599];
        assert!(
            (truth - est.spring_c).abs() < 0.2,
            "{} vs {truth}",
            est.spring_c
        );
    }

    #[test]
    fn a_wrong_model_is_absorbed_by_the_unmodelled_heat() {
        // The real heater is 15 % weaker than the plant file says.
        let mut truth = lagged();
        truth.heater.power_at_full_duty_w *= 0.85;
        let trace = track(truth.clone(), lagged(), |_| Action::heat_level(3));
        let (t, est) = trace[599];
        // 30 % of the missing 15 % of the full power.
        let expected_w = -0.3 * 0.15 * lagged().heater.power_at_full_duty_w;
        assert!(
            (est.unmodelled_heat_w - expected_w).abs() < 0.35 * expected_w.abs(),
            "disturbance {} W, expected ≈ {expected_w} W",
            est.unmodelled_heat_w
        );
        assert!((t - est.spring_c).abs() < 0.3, "{} vs {t}", est.spring_c);
    }
}
