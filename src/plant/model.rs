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
    /// Temperature of the chamber's walls (`enclosure_heating` with a wall).
    pub wall_c: f64,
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
            wall_c: ambient_c,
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
            wall_c: self.wall_c + k * r.wall_c_per_s,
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
    pub wall_c_per_s: f64,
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
            wall_c_per_s: mix(|r| r.wall_c_per_s),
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
    ((temp_c - l.heating_start_c) / (l.heating_end_c - l.heating_start_c)).clamp(0.0, 1.0)
}

/// Equilibrium austenite fraction on the cooling branch: a ramp from M_f to M_s.
pub fn cooling_ramp(l: &LatentHeat, temp_c: f64) -> f64 {
    ((temp_c - l.cooling_end_c) / (l.cooling_start_c - l.cooling_end_c)).clamp(0.0, 1.0)
}

/// Parameters and effects: the equations of one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalModel {
    params: PlantParams,
    substep_s: f64,
}

impl ThermalModel {
    /// The model a plant file describes.
    pub fn new(params: PlantParams) -> ThermalModel {
        let substep_s = stable_substep_s(&params);
        ThermalModel { params, substep_s }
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
        if self.has_sensor_lag() {
            x.sensor_c
        } else {
            x.spring_c
        }
    }

    #[inline(always)]
    fn has_sensor_lag(&self) -> bool {
        self.params
            .effects
            .sensor_lag
            .is_some_and(|s| s.tau_s > 0.0)
    }

    /// Effective fan speed 0–1: the command, or the spun-up fraction.
    #[inline(always)]
    fn fan_level(&self, x: &PlantState, u: &PlantInput) -> f64 {
        match self.params.effects.fan_dynamics {
            Some(f) if f.fastest_tau_s() > 0.0 => x.fan_speed.clamp(0.0, 1.0),
            _ => f64::from(u8::from(u.actuation.fan)),
        }
    }

    /// The air around the spring and its bead: the chamber's when it has one,
    /// else the room's.
    #[inline(always)]
    fn air_c(e: &Effects, x: &PlantState, u: &PlantInput) -> f64 {
        if e.enclosure_heating.is_some() {
            x.enclosure_c
        } else {
            u.ambient_c
        }
    }

    /// Target of the austenite fraction at a temperature, given where it is.
    #[inline(always)]
    fn phase_target(l: &LatentHeat, temp_c: f64, xi: f64) -> f64 {
        let up = heating_ramp(l, temp_c);
        let down = cooling_ramp(l, temp_c);
        if up > xi {
            up
        } else if down < xi {
            down
        } else {
            xi
        }
    }

    /// The spring's heat flows at a state and input.
    #[inline(always)]
    pub fn heat_flows(&self, x: &PlantState, u: &PlantInput) -> HeatFlows {
        let p = &self.params;
        let e = &p.effects;
        let mut joule_w = u.actuation.duty_ratio() * p.heater.power_at_full_duty_w;
        if let Some(pd) = e.power_dependence {
            let r = 1.0 + pd.resistance_temp_coeff_per_k * (x.spring_c - RESISTANCE_REFERENCE_C);
            joule_w /= r.max(0.1);
        }
        let convection_w =
            -self.spring_conductance_w_per_k(x, u) * (x.spring_c - Self::air_c(e, x, u));
        let radiation_w = e.radiation.map_or(0.0, |r| {
            let t = x.spring_c + KELVIN_OFFSET;
            let a = u.ambient_c + KELVIN_OFFSET;
            -r.emissivity
                * STEFAN_BOLTZMANN_W_PER_M2_K4
                * p.spring.surface_area_m2
                * (t.powi(4) - a.powi(4))
        });
        let latent_w = e
            .latent_heat
            .map_or(0.0, |l| -l.enthalpy_j * Self::phase_rate(&l, x));
        HeatFlows {
            joule_w,
            convection_w,
            radiation_w,
            latent_w,
            unmodelled_w: u.unmodelled_w,
        }
    }

    #[inline(always)]
    fn phase_rate(l: &LatentHeat, x: &PlantState) -> f64 {
        let xi = x.austenite_fraction;
        (Self::phase_target(l, x.spring_c, xi) - xi) / l.kinetics_tau_s
    }

    /// h·A between spring and air at the current fan speed.
    #[inline(always)]
    fn spring_conductance_w_per_k(&self, x: &PlantState, u: &PlantInput) -> f64 {
        let p = &self.params;
        let level = self.fan_level(x, u);
        let h = p.convection.h_natural_w_per_m2_k
            + level * (p.convection.h_forced_w_per_m2_k - p.convection.h_natural_w_per_m2_k);
        h * p.spring.surface_area_m2
    }

    /// dx/dt at a state and input.
    ///
    /// It and the helpers it calls are inlined into [`Self::step`]'s RK4
    /// stages: a sysid replay is ~90 % calls of this, and as a call per stage
    /// it took 1.3–1.6× as long (`cargo bench --bench plant -- sysid`,
    /// docs/benchmarks.md).
    #[inline(always)]
    pub fn rate(&self, x: &PlantState, u: &PlantInput) -> PlantRate {
        let e = &self.params.effects;
        let flows = self.heat_flows(x, u);
        let mut rate = PlantRate {
            spring_c_per_s: flows.total_w() / self.params.heat_capacity_j_per_k(),
            ..PlantRate::default()
        };
        if let Some(s) = e.sensor_lag.filter(|s| s.tau_s > 0.0) {
            let mut drive_c = x.spring_c - x.sensor_c;
            if let Some(a) = s.air_coupling() {
                drive_c += self.fan_level(x, u) * a * (Self::air_c(e, x, u) - x.sensor_c);
            }
            rate.sensor_c_per_s = drive_c / s.tau_s;
        }
        if let Some(enc) = e.enclosure_heating {
            let from_spring_w = -flows.convection_w;
            let g = enc.conductance_at_w_per_k(self.fan_level(x, u));
            let to_room_w = g * (x.enclosure_c - u.ambient_c);
            let mut to_wall_w = 0.0;
            if let Some((c_wall, g_wall)) = enc.wall() {
                to_wall_w = g_wall * (x.enclosure_c - x.wall_c);
                rate.wall_c_per_s = to_wall_w / c_wall;
            }
            rate.enclosure_c_per_s =
                (from_spring_w - to_room_w - to_wall_w) / enc.heat_capacity_j_per_k;
        }
        if let Some(f) = e.fan_dynamics.filter(|f| f.fastest_tau_s() > 0.0) {
            let target = f64::from(u8::from(u.actuation.fan));
            rate.fan_speed_per_s = (target - x.fan_speed) / f.tau_towards_s(target, x.fan_speed);
        }
        if let Some(l) = e.latent_heat {
            rate.austenite_fraction_per_s = Self::phase_rate(&l, x);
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
        fastest_s = fastest_s.min(s.tau_s / (1.0 + s.air_coupling().unwrap_or(0.0)));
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
        let (c_wall, g_wall) = enc.wall().unwrap_or((f64::INFINITY, 0.0));
        fastest_s = fastest_s
            .min(enc.heat_capacity_j_per_k / (g + g_wall))
            .min(c_wall / g_wall.max(1e-12));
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

    /// Walls store heat and give it back: at steady state they are at the air's
    /// temperature (the same equilibrium as without them); on the way there
    /// the chamber air warms more slowly, so the spring is cooler.
    #[test]
    fn walls_slow_the_chamber_but_leave_its_steady_state() {
        use crate::plant::effects::EnclosureHeating;
        let plain = EnclosureHeating {
            heat_capacity_j_per_k: 8.0,
            conductance_w_per_k: 0.1,
            conductance_fan_on_w_per_k: None,
            wall_heat_capacity_j_per_k: None,
            wall_conductance_w_per_k: None,
        };
        let walled = EnclosureHeating {
            wall_heat_capacity_j_per_k: Some(20.0),
            wall_conductance_w_per_k: Some(0.3),
            ..plain
        };
        let run = |e: EnclosureHeating, seconds: usize| {
            let mut p = PlantParams::nominal();
            p.effects.enclosure_heating = Some(e);
            let model = ThermalModel::new(p.clone());
            let mut x = PlantState::at_rest(25.0, 25.0, &p.effects);
            let u = input(40.0, false, 25.0);
            for _ in 0..seconds * 2 {
                x = model.step(x, &u, 0.5);
            }
            x
        };
        let (a, b) = (run(plain, 120), run(walled, 120));
        assert!(
            b.enclosure_c < a.enclosure_c - 0.3,
            "after 2 min: air {:.2} with walls, {:.2} without",
            b.enclosure_c,
            a.enclosure_c
        );
        assert!(b.wall_c > 25.0 && b.wall_c < b.enclosure_c);
        let (a, b) = (run(plain, 4 * 3600), run(walled, 4 * 3600));
        assert!((a.spring_c - b.spring_c).abs() < 1e-3, "{a:?} vs {b:?}");
        assert!((b.wall_c - b.enclosure_c).abs() < 1e-3, "{b:?}");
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
        // Computed by the equations of `bb37c36` and of this code: the same.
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
