//! The thermal model as a sum of physics terms, and its integrator.
//!
//! The paper's Eq. 2, `m·c·dT/dt = P_in − h·A·(T − T_amb)`, is written here as
//! a heat balance on the spring: Joule heating and Newton convection with the
//! fan-dependent `h` are always on; the optional [`Effects`] of the plant file
//! (sensor lag, latent heat of the phase transformation, a second thermal mass,
//! radiation …) add heat flows or states. The simulator, the trainer, the
//! evaluation, the MCU emulator and the mismatch tool all integrate these same
//! equations. Delays and the room's drift are inputs rather than states and
//! live in [`crate::plant::Plant`].
//!
//! ## Integration
//! Classical RK4 with equal sub-steps no longer than
//! `integrator.max_substep_s` (and no longer than 0.4 × the fastest time
//! constant an effect adds), inputs held constant over a control period (the
//! MCU's PWM is a zero-order hold). For the nominal, linear model an exact
//! exponential update would do, but the effects are nonlinear (radiation ∝ T⁴,
//! transformation enthalpy released over a temperature window), so one general
//! integrator serves them all. With 50 ms sub-steps and the fastest nominal
//! time constant (≈ 8 s, fan on) the step ratio is ≈ 0.006 and RK4's global
//! relative error is ≈ 1e-12, far below sensor resolution; `docs/plant.md` has
//! the budget and a unit test checks it against the analytic solution.

use super::effects::{Effects, LatentHeat};
use super::params::PlantParams;
use crate::actions::Actuation;

/// Stefan–Boltzmann constant, W/(m²·K⁴).
pub const STEFAN_BOLTZMANN_W_PER_M2_K4: f64 = 5.670_374_419e-8;
const KELVIN_OFFSET: f64 = 273.15;
/// Reference temperature of the heater's resistance law.
pub const RESISTANCE_REFERENCE_C: f64 = 25.0;

/// The continuous state of the simulated plant.
///
/// States belonging to an effect that is off stay at their initial values and
/// are not read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Bulk temperature of the NiTi spring.
    pub spring_c: f64,
    /// Temperature of the thermistor element (`sensor_lag`).
    pub sensor_c: f64,
    /// Chamber air temperature (`enclosure_heating`).
    pub enclosure_c: f64,
    /// Fan speed as a fraction of full speed (`fan_dynamics`).
    pub fan_speed: f64,
    /// Austenite volume fraction ξ (`latent_heat`).
    pub austenite_fraction: f64,
}

impl PlantState {
    /// Spring and sensor at `temp_c`, chamber air at the room's `ambient_c`,
    /// fan stopped, and the phase the spring has when heated from cold to
    /// `temp_c` (a spring is brought to a start temperature quickly; the
    /// chamber's air has not followed yet).
    pub fn at_rest(temp_c: f64, ambient_c: f64, effects: &Effects) -> PlantState {
        PlantState {
            spring_c: temp_c,
            sensor_c: temp_c,
            enclosure_c: ambient_c,
            fan_speed: 0.0,
            austenite_fraction: effects
                .latent_heat
                .as_ref()
                .map_or(0.0, |l| heating_ramp(l, temp_c)),
        }
    }

    /// `self + k · rate`, the building block of the RK4 stages.
    fn add_scaled(self, k: f64, r: &PlantRate) -> PlantState {
        PlantState {
            spring_c: self.spring_c + k * r.spring_c_per_s,
            sensor_c: self.sensor_c + k * r.sensor_c_per_s,
            enclosure_c: self.enclosure_c + k * r.enclosure_c_per_s,
            fan_speed: self.fan_speed + k * r.fan_speed_per_s,
            austenite_fraction: self.austenite_fraction + k * r.austenite_fraction_per_s,
        }
    }
}

/// Time derivative of [`PlantState`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantRate {
    pub spring_c_per_s: f64,
    pub sensor_c_per_s: f64,
    pub enclosure_c_per_s: f64,
    pub fan_speed_per_s: f64,
    pub austenite_fraction_per_s: f64,
}

impl PlantRate {
    fn combine(stages: [&PlantRate; 4]) -> PlantRate {
        let [k1, k2, k3, k4] = stages;
        let mix = |f: fn(&PlantRate) -> f64| (f(k1) + 2.0 * f(k2) + 2.0 * f(k3) + f(k4)) / 6.0;
        PlantRate {
            spring_c_per_s: mix(|r| r.spring_c_per_s),
            sensor_c_per_s: mix(|r| r.sensor_c_per_s),
            enclosure_c_per_s: mix(|r| r.enclosure_c_per_s),
            fan_speed_per_s: mix(|r| r.fan_speed_per_s),
            austenite_fraction_per_s: mix(|r| r.austenite_fraction_per_s),
        }
    }
}

/// Inputs held constant over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantInput {
    /// The actuation acting on the plant now (after any actuation delay).
    pub actuation: Actuation,
    /// Room temperature now (after any drift).
    pub ambient_c: f64,
    /// Heat into the spring that no term models (W). Zero in simulation; a
    /// state observer estimates it as the disturbance that closes the gap
    /// between its model and the measurements (offset-free control).
    pub unmodelled_w: f64,
}

/// Heat flows into the spring at one state, in watts: the terms of its balance.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HeatFlows {
    pub joule_w: f64,
    pub convection_w: f64,
    pub radiation_w: f64,
    pub latent_w: f64,
    pub unmodelled_w: f64,
}

impl HeatFlows {
    pub fn total_w(&self) -> f64 {
        self.joule_w + self.convection_w + self.radiation_w + self.latent_w + self.unmodelled_w
    }
}

/// Equilibrium austenite fraction on the heating branch: a ramp from A_s to A_f.
pub fn heating_ramp(l: &LatentHeat, temp_c: f64) -> f64 {
    ramp(
        temp_c,
        l.heating_start_c,
        l.heating_end_c - l.heating_start_c,
    )
}

/// Equilibrium austenite fraction on the cooling branch: a ramp from M_f to M_s.
pub fn cooling_ramp(l: &LatentHeat, temp_c: f64) -> f64 {
    ramp(temp_c, l.cooling_end_c, l.cooling_start_c - l.cooling_end_c)
}

/// 0 below `from_c`, 1 above `from_c + width_k`, linear in between.
#[inline(always)]
fn ramp(temp_c: f64, from_c: f64, width_k: f64) -> f64 {
    ((temp_c - from_c) / width_k).clamp(0.0, 1.0)
}

/// Parameters and effects: the equations of one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalModel {
    params: PlantParams,
    substep_s: f64,
    k: Coefficients,
}

/// The plant file's numbers gathered into the constants the equations use.
///
/// Why: `smagrip sysid` replays a recording through the model hundreds of
/// times per fit, and ~90 % of its time is [`ThermalModel::rate`]; looking up
/// each effect's parameters on every call cost more than the arithmetic of
/// the heat balance (`cargo bench --bench plant`, docs/benchmarks.md). Built
/// once in [`ThermalModel::new`]; the parameters cannot change afterwards.
/// Every value is computed exactly as the equations computed it before, and
/// each division stays a division: the model's output is the same to the
/// last bit, so a training seed still reproduces the shipped models.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Coefficients {
    heat_capacity_j_per_k: f64,
    full_power_w: f64,
    /// `power_dependence`: α of `R(T) = R₂₅·(1 + α·(T − 25))`.
    resistance_temp_coeff_per_k: Option<f64>,
    h_natural_w_per_m2_k: f64,
    /// h from fan off to full speed.
    h_forced_rise_w_per_m2_k: f64,
    surface_area_m2: f64,
    /// `sensor_lag` with τ > 0.
    sensor_tau_s: Option<f64>,
    enclosure: Option<EnclosureCoefficients>,
    /// `fan_dynamics` with τ > 0: τ spinning up, τ coasting down.
    fan_tau_s: Option<(f64, f64)>,
    /// `radiation`: ε.
    emissivity: Option<f64>,
    latent: Option<LatentCoefficients>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct EnclosureCoefficients {
    heat_capacity_j_per_k: f64,
    conductance_off_w_per_k: f64,
    /// From fan off to full speed.
    conductance_rise_w_per_k: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct LatentCoefficients {
    enthalpy_j: f64,
    heating_start_c: f64,
    heating_width_k: f64,
    cooling_end_c: f64,
    cooling_width_k: f64,
    kinetics_tau_s: f64,
}

impl Coefficients {
    fn of(p: &PlantParams) -> Coefficients {
        let e = &p.effects;
        Coefficients {
            heat_capacity_j_per_k: p.heat_capacity_j_per_k(),
            full_power_w: p.heater.power_at_full_duty_w,
            resistance_temp_coeff_per_k: e.power_dependence.map(|d| d.resistance_temp_coeff_per_k),
            h_natural_w_per_m2_k: p.convection.h_natural_w_per_m2_k,
            h_forced_rise_w_per_m2_k: p.convection.h_forced_w_per_m2_k
                - p.convection.h_natural_w_per_m2_k,
            surface_area_m2: p.spring.surface_area_m2,
            sensor_tau_s: e.sensor_lag.map(|s| s.tau_s).filter(|tau| *tau > 0.0),
            enclosure: e.enclosure_heating.map(|enc| {
                let off = enc.conductance_w_per_k;
                EnclosureCoefficients {
                    heat_capacity_j_per_k: enc.heat_capacity_j_per_k,
                    conductance_off_w_per_k: off,
                    conductance_rise_w_per_k: enc.conductance_fan_on_w_per_k.unwrap_or(off) - off,
                }
            }),
            fan_tau_s: e
                .fan_dynamics
                .filter(|f| f.fastest_tau_s() > 0.0)
                .map(|f| (f.tau_towards_s(1.0, 0.0), f.tau_towards_s(0.0, 1.0))),
            emissivity: e.radiation.map(|r| r.emissivity),
            latent: e.latent_heat.map(|l| LatentCoefficients {
                enthalpy_j: l.enthalpy_j,
                heating_start_c: l.heating_start_c,
                heating_width_k: l.heating_end_c - l.heating_start_c,
                cooling_end_c: l.cooling_end_c,
                cooling_width_k: l.cooling_start_c - l.cooling_end_c,
                kinetics_tau_s: l.kinetics_tau_s,
            }),
        }
    }
}

impl LatentCoefficients {
    /// dξ/dt: ξ relaxes towards the heating ramp when below it, towards the
    /// cooling ramp when above it, and stays put in between (the hysteresis).
    #[inline(always)]
    fn phase_rate_per_s(&self, temp_c: f64, xi: f64) -> f64 {
        let up = ramp(temp_c, self.heating_start_c, self.heating_width_k);
        let down = ramp(temp_c, self.cooling_end_c, self.cooling_width_k);
        let target = if up > xi {
            up
        } else if down < xi {
            down
        } else {
            xi
        };
        (target - xi) / self.kinetics_tau_s
    }
}

impl ThermalModel {
    /// The model a plant file describes.
    pub fn new(params: PlantParams) -> ThermalModel {
        let substep_s = stable_substep_s(&params);
        let k = Coefficients::of(&params);
        ThermalModel {
            params,
            substep_s,
            k,
        }
    }

    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// The RK4 sub-step actually used.
    pub fn substep_s(&self) -> f64 {
        self.substep_s
    }

    /// The temperature the thermistor element is at.
    pub fn sensed_c(&self, x: &PlantState) -> f64 {
        if self.k.sensor_tau_s.is_some() {
            x.sensor_c
        } else {
            x.spring_c
        }
    }

    /// Effective fan speed 0–1: the command, or the spun-up fraction.
    #[inline]
    fn fan_level(&self, x: &PlantState, u: &PlantInput) -> f64 {
        if self.k.fan_tau_s.is_some() {
            x.fan_speed.clamp(0.0, 1.0)
        } else {
            f64::from(u8::from(u.actuation.fan))
        }
    }

    /// The spring's heat flows at a state and input.
    pub fn heat_flows(&self, x: &PlantState, u: &PlantInput) -> HeatFlows {
        let level = self.fan_level(x, u);
        let phase_rate = self.k.latent.map_or(0.0, |l| {
            l.phase_rate_per_s(x.spring_c, x.austenite_fraction)
        });
        self.flows(x, u, level, phase_rate)
    }

    /// [`Self::heat_flows`] at a fan level and transformation rate already known.
    #[inline(always)]
    fn flows(&self, x: &PlantState, u: &PlantInput, level: f64, phase_rate: f64) -> HeatFlows {
        let k = &self.k;
        let mut joule_w = u.actuation.duty_ratio() * k.full_power_w;
        if let Some(alpha) = k.resistance_temp_coeff_per_k {
            let r = 1.0 + alpha * (x.spring_c - RESISTANCE_REFERENCE_C);
            joule_w /= r.max(0.1);
        }
        let sink_c = if k.enclosure.is_some() {
            x.enclosure_c
        } else {
            u.ambient_c
        };
        let h = k.h_natural_w_per_m2_k + level * k.h_forced_rise_w_per_m2_k;
        let convection_w = -(h * k.surface_area_m2) * (x.spring_c - sink_c);
        let radiation_w = k.emissivity.map_or(0.0, |emissivity| {
            let t = x.spring_c + KELVIN_OFFSET;
            let a = u.ambient_c + KELVIN_OFFSET;
            -emissivity * STEFAN_BOLTZMANN_W_PER_M2_K4 * k.surface_area_m2 * (t.powi(4) - a.powi(4))
        });
        let latent_w = k.latent.map_or(0.0, |l| -l.enthalpy_j * phase_rate);
        HeatFlows {
            joule_w,
            convection_w,
            radiation_w,
            latent_w,
            unmodelled_w: u.unmodelled_w,
        }
    }

    /// dx/dt at a state and input.
    #[inline(always)]
    pub fn rate(&self, x: &PlantState, u: &PlantInput) -> PlantRate {
        let k = &self.k;
        let level = self.fan_level(x, u);
        let phase_rate = k.latent.map_or(0.0, |l| {
            l.phase_rate_per_s(x.spring_c, x.austenite_fraction)
        });
        let flows = self.flows(x, u, level, phase_rate);
        let mut rate = PlantRate {
            spring_c_per_s: flows.total_w() / k.heat_capacity_j_per_k,
            austenite_fraction_per_s: phase_rate,
            ..PlantRate::default()
        };
        if let Some(tau_s) = k.sensor_tau_s {
            rate.sensor_c_per_s = (x.spring_c - x.sensor_c) / tau_s;
        }
        if let Some(enc) = k.enclosure {
            let from_spring_w = -flows.convection_w;
            let g = enc.conductance_off_w_per_k + level * enc.conductance_rise_w_per_k;
            let to_room_w = g * (x.enclosure_c - u.ambient_c);
            rate.enclosure_c_per_s = (from_spring_w - to_room_w) / enc.heat_capacity_j_per_k;
        }
        if let Some((up_s, down_s)) = k.fan_tau_s {
            let target = f64::from(u8::from(u.actuation.fan));
            let tau_s = if target < x.fan_speed { down_s } else { up_s };
            rate.fan_speed_per_s = (target - x.fan_speed) / tau_s;
        }
        rate
    }

    /// Advance `x` by `dt_s` with the input held constant (RK4, equal sub-steps).
    pub fn step(&self, x: PlantState, u: &PlantInput, dt_s: f64) -> PlantState {
        if dt_s <= 0.0 {
            return x;
        }
        let n = (dt_s / self.substep_s).ceil().max(1.0) as usize;
        let h = dt_s / n as f64;
        let mut x = x;
        for _ in 0..n {
            let k1 = self.rate(&x, u);
            let k2 = self.rate(&x.add_scaled(h / 2.0, &k1), u);
            let k3 = self.rate(&x.add_scaled(h / 2.0, &k2), u);
            let k4 = self.rate(&x.add_scaled(h, &k3), u);
            x = x.add_scaled(h, &PlantRate::combine([&k1, &k2, &k3, &k4]));
        }
        x
    }
}

/// The configured sub-step, shortened to 0.4 × the fastest time constant an
/// effect introduces so that RK4 stays accurate (its stability limit is ≈ 2.8 τ).
fn stable_substep_s(p: &PlantParams) -> f64 {
    let e = &p.effects;
    let mut fastest_s = f64::INFINITY;
    let c = p.heat_capacity_j_per_k();
    fastest_s = fastest_s.min(c / p.conductance_w_per_k(true).max(1e-12));
    if let Some(s) = e.sensor_lag.filter(|s| s.tau_s > 0.0) {
        fastest_s = fastest_s.min(s.tau_s);
    }
    if let Some(f) = e.fan_dynamics.filter(|f| f.fastest_tau_s() > 0.0) {
        fastest_s = fastest_s.min(f.fastest_tau_s());
    }
    if let Some(l) = e.latent_heat {
        fastest_s = fastest_s.min(l.kinetics_tau_s);
    }
    if let Some(enc) = e.enclosure_heating {
        let g = p.conductance_w_per_k(true)
            + enc
                .conductance_at_w_per_k(0.0)
                .max(enc.conductance_at_w_per_k(1.0));
        fastest_s = fastest_s.min(enc.heat_capacity_j_per_k / g);
    }
    p.integrator.max_substep_s.min(0.4 * fastest_s).max(1e-4)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(duty_pct: f64, fan: bool, ambient_c: f64) -> PlantInput {
        PlantInput {
            actuation: Actuation { duty_pct, fan },
            ambient_c,
            unmodelled_w: 0.0,
        }
    }

    /// T(t) = T∞ + (T0 − T∞)·exp(−t/τ), the first-order ODE's exact solution.
    fn analytic(p: &PlantParams, t0_c: f64, duty_pct: f64, fan: bool, t_s: f64) -> f64 {
        let t_inf = p.steady_state_c(duty_pct, fan);
        t_inf + (t0_c - t_inf) * (-t_s / p.time_constant_s(fan)).exp()
    }

    #[test]
    fn integrator_matches_the_analytic_solution_to_1e_6() {
        let p = PlantParams::nominal();
        let model = ThermalModel::new(p.clone());
        for (duty, fan, t0) in [
            (100.0, false, 25.0),
            (30.0, false, 70.0),
            (0.0, true, 75.0),
            (60.0, true, 30.0),
        ] {
            let u = input(duty, fan, p.environment.ambient_c);
            let mut x = PlantState::at_rest(t0, 25.0, &p.effects);
            let dt = 0.5;
            for k in 1..=1200 {
                x = model.step(x, &u, dt);
                let exact = analytic(&p, t0, duty, fan, k as f64 * dt);
                let rel = ((x.spring_c - exact) / exact).abs();
                assert!(
                    rel <= 1e-6,
                    "duty {duty} fan {fan} step {k}: {} vs {exact} ({rel:e})",
                    x.spring_c
                );
            }
        }
    }

    #[test]
    fn heat_balance_is_the_papers_equation_2() {
        let p = PlantParams::nominal();
        let model = ThermalModel::new(p.clone());
        let x = PlantState::at_rest(50.0, 25.0, &p.effects);
        let u = input(40.0, false, 25.0);
        let expected = (0.4 * p.heater.power_at_full_duty_w
            - p.convection.h_natural_w_per_m2_k * p.spring.surface_area_m2 * 25.0)
            / (p.spring.mass_kg * p.spring.specific_heat_j_per_kg_k);
        assert!((model.rate(&x, &u).spring_c_per_s - expected).abs() < 1e-12);
    }

    #[test]
    fn fan_cools_faster_than_natural_convection() {
        let model = ThermalModel::new(PlantParams::nominal());
        let x = PlantState::at_rest(60.0, 25.0, &Effects::default());
        let still = model.step(x, &input(0.0, false, 25.0), 10.0);
        let fan = model.step(x, &input(0.0, true, 25.0), 10.0);
        assert!(fan.spring_c < still.spring_c - 10.0);
    }

    /// 400 steps of 0.5 s with every effect on, through heating, holding,
    /// fan cooling and both transformation windows.
    fn every_effect_trajectory() -> PlantState {
        let mut p = PlantParams::nominal();
        for kind in crate::plant::EffectKind::ALL {
            p.effects.enable_default(kind);
        }
        p.integrator.max_substep_s = 0.25;
        let model = ThermalModel::new(p.clone());
        let mut x = PlantState::at_rest(25.0, 25.0, &p.effects);
        for k in 0..400 {
            let (duty, fan) = match k / 50 {
                0 | 1 => (100.0, false),
                2 => (40.0, false),
                3 | 4 => (0.0, true),
                5 => (70.0, false),
                6 => (0.0, false),
                _ => (20.0, true),
            };
            x = model.step(x, &input(duty, fan, 24.0 + 0.01 * k as f64), 0.5);
        }
        x
    }

    /// The equations' output is pinned to the bit: a training seed reproduces
    /// the shipped models only while it is (docs/training.md, "Determinism").
    /// A change that moves these numbers on purpose changes every trained
    /// model and every figure measured on one; update them together.
    #[test]
    fn the_equations_output_is_the_same_to_the_bit() {
        let x = every_effect_trajectory();
        let bits = [
            x.spring_c.to_bits(),
            x.sensor_c.to_bits(),
            x.enclosure_c.to_bits(),
            x.fan_speed.to_bits(),
            x.austenite_fraction.to_bits(),
        ];
        // Computed by the equations before their constants were gathered
        // (`bb37c36`) and after: the same.
        let expected: [u64; 5] = [
            0x4041_8e7f_e72d_4e31,
            0x4041_9dac_4660_1e81,
            0x403e_145a_c929_4070,
            0x3fef_ffff_fffe_1746,
            0x3f87_2523_95e7_d473,
        ];
        assert_eq!(bits, expected, "{x:?}");
    }
}
