//! The thermal model as a sum of physics terms, and its integrator.
//!
//! The paper's Eq. 2, `m·c·dT/dt = P_in − h·A·(T − T_amb)`, is written here as
//! a heat balance on the spring: each [`HeatTerm`] contributes a heat flow in
//! watts and the spring's temperature moves by their sum over its heat
//! capacity. The nominal model has two terms (Joule heating and Newton
//! convection with the fan-dependent `h`); extra physics (sensor lag, latent
//! heat of the phase transformation, a second thermal mass …) enters as further
//! terms switched on in the plant file, so the simulator, the trainer, the
//! evaluation, the MCU emulator and the mismatch tool all integrate the same
//! equations.
//!
//! ## Integration
//! Classical RK4 with equal sub-steps no longer than
//! `integrator.max_substep_s`, inputs held constant over a control period (the
//! MCU's PWM is a zero-order hold). For the nominal, linear model an exact
//! exponential update would do, but the terms that follow are nonlinear
//! (radiation ∝ T⁴, transformation enthalpy released over a temperature
//! window), so one general integrator serves them all. With 50 ms sub-steps
//! and the fastest nominal time constant (≈ 8 s, fan on) the step ratio is
//! ≈ 0.006 and RK4's global relative error is ≈ 1e-12, far below sensor
//! resolution; `docs/plant.md` has the budget and a unit test checks it
//! against the analytic solution.

use super::params::PlantParams;
use crate::actions::Actuation;

/// The continuous state of the simulated plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Bulk temperature of the NiTi spring.
    pub spring_c: f64,
}

impl PlantState {
    /// `self + k · rate`, the building block of the RK4 stages.
    fn add_scaled(self, k: f64, rate: &PlantRate) -> PlantState {
        PlantState {
            spring_c: self.spring_c + k * rate.spring_c_per_s,
        }
    }
}

/// Time derivative of [`PlantState`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantRate {
    pub spring_c_per_s: f64,
}

impl PlantRate {
    fn combine(stages: [&PlantRate; 4]) -> PlantRate {
        let [k1, k2, k3, k4] = stages;
        PlantRate {
            spring_c_per_s: (k1.spring_c_per_s
                + 2.0 * k2.spring_c_per_s
                + 2.0 * k3.spring_c_per_s
                + k4.spring_c_per_s)
                / 6.0,
        }
    }
}

/// Inputs held constant over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantInput {
    pub actuation: Actuation,
    pub ambient_c: f64,
}

/// One mechanism in the spring's heat balance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeatTerm {
    /// `P_in = duty · P_full`: PWM Joule heating.
    JouleHeating,
    /// `−h(fan) · A · (T − T_amb)`: Newton cooling, natural or forced.
    Convection,
}

impl HeatTerm {
    /// Heat flow into the spring, in watts.
    pub fn heat_flow_w(self, p: &PlantParams, x: &PlantState, u: &PlantInput) -> f64 {
        match self {
            HeatTerm::JouleHeating => u.actuation.duty_ratio() * p.heater.power_at_full_duty_w,
            HeatTerm::Convection => {
                -p.conductance_w_per_k(u.actuation.fan) * (x.spring_c - u.ambient_c)
            }
        }
    }

    /// Name used in plant files and reports.
    pub fn name(self) -> &'static str {
        match self {
            HeatTerm::JouleHeating => "joule_heating",
            HeatTerm::Convection => "convection",
        }
    }
}

/// Parameters plus the list of active terms: the equations of one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct ThermalModel {
    params: PlantParams,
    terms: Vec<HeatTerm>,
}

impl ThermalModel {
    /// The model a plant file describes.
    pub fn new(params: PlantParams) -> ThermalModel {
        ThermalModel {
            params,
            terms: vec![HeatTerm::JouleHeating, HeatTerm::Convection],
        }
    }

    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    pub fn terms(&self) -> &[HeatTerm] {
        &self.terms
    }

    /// dx/dt at a state and input.
    pub fn rate(&self, x: &PlantState, u: &PlantInput) -> PlantRate {
        let heat_w: f64 = self
            .terms
            .iter()
            .map(|t| t.heat_flow_w(&self.params, x, u))
            .sum();
        PlantRate {
            spring_c_per_s: heat_w / self.params.heat_capacity_j_per_k(),
        }
    }

    /// Advance `x` by `dt_s` with the input held constant (RK4, equal sub-steps).
    pub fn step(&self, x: PlantState, u: &PlantInput, dt_s: f64) -> PlantState {
        if dt_s <= 0.0 {
            return x;
        }
        let n = (dt_s / self.params.integrator.max_substep_s)
            .ceil()
            .max(1.0) as usize;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn input(duty_pct: f64, fan: bool, ambient_c: f64) -> PlantInput {
        PlantInput {
            actuation: Actuation { duty_pct, fan },
            ambient_c,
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
            let mut x = PlantState { spring_c: t0 };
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
        let x = PlantState { spring_c: 50.0 };
        let u = input(40.0, false, 25.0);
        let expected = (0.4 * p.heater.power_at_full_duty_w
            - p.convection.h_natural_w_per_m2_k * p.spring.surface_area_m2 * 25.0)
            / (p.spring.mass_kg * p.spring.specific_heat_j_per_kg_k);
        assert!((model.rate(&x, &u).spring_c_per_s - expected).abs() < 1e-12);
    }

    #[test]
    fn fan_cools_faster_than_natural_convection() {
        let model = ThermalModel::new(PlantParams::nominal());
        let x = PlantState { spring_c: 60.0 };
        let still = model.step(x, &input(0.0, false, 25.0), 10.0);
        let fan = model.step(x, &input(0.0, true, 25.0), 10.0);
        assert!(fan.spring_c < still.spring_c - 10.0);
    }
}
