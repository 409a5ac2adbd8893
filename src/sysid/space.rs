//! The free parameters of a fit, and their mapping onto a plant file.
//!
//! The optimiser works on an unconstrained vector θ; each entry maps to one
//! physical parameter through a transform that keeps it physical (log for
//! positive quantities, logistic for an emissivity, offsets plus log-widths
//! for the transformation windows so their order cannot flip). The nominal
//! parameters — heat capacity, h·A fan off and on, ambient — are free in
//! every fit, because an added effect shifts what they should be; heater
//! power is held (see [`NOMINAL`]).

use crate::plant::PlantParams;
use crate::plant::effects::{
    ActuationDelay, AmbientDrift, EffectKind, EnclosureHeating, FanDynamics, LatentHeat,
    PowerDependence, Radiation, SensorLag,
};

/// How θ maps to a physical value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    /// value = exp(θ)
    Log,
    /// value = min + exp(θ): a time constant or capacity below `min` is
    /// invisible at the sampling period and would only make the integrator
    /// take tiny steps.
    LogAbove { min: f64 },
    /// value = θ · scale
    Linear { scale: f64 },
    /// value = 1 / (1 + exp(−θ))
    Logistic,
    /// value = min · (max/min)^σ(θ): positive and inside a physical range
    /// (an enclosure of a tonne of water could mimic a drifting room).
    LogBounded { min: f64, max: f64 },
}

impl Transform {
    pub fn to_value(self, theta: f64) -> f64 {
        match self {
            Transform::Log => theta.exp(),
            Transform::LogAbove { min } => min + theta.exp(),
            Transform::Linear { scale } => theta * scale,
            Transform::Logistic => 1.0 / (1.0 + (-theta).exp()),
            Transform::LogBounded { min, max } => {
                min * (max / min).powf(1.0 / (1.0 + (-theta).exp()))
            }
        }
    }

    pub fn to_theta(self, value: f64) -> f64 {
        match self {
            Transform::Log => value.max(1e-12).ln(),
            Transform::LogAbove { min } => (value - min).max(1e-12).ln(),
            Transform::Linear { scale } => value / scale,
            Transform::Logistic => {
                let v = value.clamp(1e-6, 1.0 - 1e-6);
                (v / (1.0 - v)).ln()
            }
            Transform::LogBounded { min, max } => {
                let u = ((value / min).ln() / (max / min).ln()).clamp(1e-6, 1.0 - 1e-6);
                (u / (1.0 - u)).ln()
            }
        }
    }

    /// d value / d θ, for propagating uncertainty.
    pub fn slope(self, theta: f64) -> f64 {
        match self {
            Transform::Log | Transform::LogAbove { .. } => theta.exp(),
            Transform::Linear { scale } => scale,
            Transform::Logistic => {
                let v = self.to_value(theta);
                v * (1.0 - v)
            }
            Transform::LogBounded { min, max } => {
                let u = 1.0 / (1.0 + (-theta).exp());
                self.to_value(theta) * (max / min).ln() * u * (1.0 - u)
            }
        }
    }
}

/// One free parameter: which effect it belongs to (`None`: the nominal model),
/// its name in plant files and reports, and its transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeParam {
    pub effect: Option<EffectKind>,
    pub name: &'static str,
    pub transform: Transform,
}

const fn p(effect: Option<EffectKind>, name: &'static str, transform: Transform) -> FreeParam {
    FreeParam {
        effect,
        name,
        transform,
    }
}

/// The nominal model's free four. Heater power is not among them: a
/// temperature trajectory only determines the ratios P/C and h·A/C (scale C,
/// P and h·A together and Eq. 2 is unchanged), so power is held at the plant
/// file's value — the one quantity a lab measures directly (V·I at the MOSFET)
/// — and heat capacity and h are identified relative to it.
pub const NOMINAL: [FreeParam; 4] = [
    p(None, "heat_capacity_j_per_k", Transform::Log),
    p(None, "conductance_fan_off_w_per_k", Transform::Log),
    p(None, "conductance_fan_on_w_per_k", Transform::Log),
    p(None, "ambient_c", Transform::Linear { scale: 1.0 }),
];

/// Lags shorter than this are invisible at a 0.5 s sampling period.
const FAST_TAU: Transform = Transform::LogAbove { min: 0.1 };

/// An effect's fitted parameters, in θ order. The latent-heat windows are
/// parameterised as start + width internally; see [`Space::params_of`].
pub fn effect_params(kind: EffectKind) -> Vec<FreeParam> {
    let k = Some(kind);
    match kind {
        EffectKind::SensorLag => vec![p(k, "tau_s", FAST_TAU)],
        EffectKind::ActuationDelay => vec![p(k, "delay_s", Transform::Log)],
        EffectKind::LatentHeat => vec![
            p(k, "enthalpy_j", Transform::Log),
            p(k, "heating_start_c", Transform::Linear { scale: 10.0 }),
            p(k, "heating_width_c", Transform::Log),
            p(k, "cooling_end_c", Transform::Linear { scale: 10.0 }),
            p(k, "cooling_width_c", Transform::Log),
        ],
        EffectKind::EnclosureHeating => vec![
            // 0.5 J/K (half a litre of air) to 5 kJ/K (a few kilograms of housing).
            p(
                k,
                "heat_capacity_j_per_k",
                Transform::LogBounded {
                    min: 0.5,
                    max: 5000.0,
                },
            ),
            // Fitted as the enclosure's own time constant C/G (≥ 2 s) rather than G,
            // so that no θ makes the air node stiffer than the integrator's step;
            // reported as the plant file's conductance_w_per_k.
            p(
                k,
                "time_constant_s",
                Transform::LogBounded {
                    min: 2.0,
                    max: 20_000.0,
                },
            ),
        ],
        EffectKind::FanDynamics => vec![p(k, "tau_s", FAST_TAU)],
        EffectKind::AmbientDrift => vec![p(k, "rate_c_per_h", Transform::Linear { scale: 1.0 })],
        EffectKind::Radiation => vec![p(k, "emissivity", Transform::Logistic)],
        EffectKind::PowerDependence => vec![p(
            k,
            "resistance_temp_coeff_per_k",
            Transform::Linear { scale: 0.001 },
        )],
    }
}

/// The parameter vector of one model structure (nominal + some effects).
#[derive(Debug, Clone)]
pub struct Space {
    pub effects: Vec<EffectKind>,
    pub params: Vec<FreeParam>,
}

impl Space {
    pub fn new(effects: &[EffectKind]) -> Space {
        let mut effects = effects.to_vec();
        effects.sort();
        effects.dedup();
        let mut params = NOMINAL.to_vec();
        for e in &effects {
            params.extend(effect_params(*e));
        }
        Space { effects, params }
    }

    pub fn len(&self) -> usize {
        self.params.len()
    }

    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// θ for a plant (effects not switched on in it start from their defaults).
    pub fn theta_of(&self, plant: &PlantParams) -> Vec<f64> {
        let mut plant = plant.clone();
        for e in &self.effects {
            plant.effects.enable_default(*e);
        }
        let values = self.values_of(&plant);
        self.params
            .iter()
            .zip(values)
            .map(|(fp, v)| fp.transform.to_theta(v))
            .collect()
    }

    /// Physical values in θ order (windows as start + width).
    fn values_of(&self, plant: &PlantParams) -> Vec<f64> {
        let mut v = vec![
            plant.heat_capacity_j_per_k(),
            plant.conductance_w_per_k(false),
            plant.conductance_w_per_k(true),
            plant.environment.ambient_c,
        ];
        let e = &plant.effects;
        for kind in &self.effects {
            match kind {
                EffectKind::SensorLag => v.push(e.sensor_lag.map_or(1.0, |s| s.tau_s)),
                EffectKind::ActuationDelay => v.push(e.actuation_delay.map_or(0.5, |d| d.delay_s)),
                EffectKind::LatentHeat => {
                    if let Some(l) = e.latent_heat {
                        v.extend([
                            l.enthalpy_j,
                            l.heating_start_c,
                            l.heating_end_c - l.heating_start_c,
                            l.cooling_end_c,
                            l.cooling_start_c - l.cooling_end_c,
                        ]);
                    }
                }
                EffectKind::EnclosureHeating => {
                    if let Some(c) = e.enclosure_heating {
                        v.extend([
                            c.heat_capacity_j_per_k,
                            c.heat_capacity_j_per_k / c.conductance_w_per_k,
                        ]);
                    }
                }
                EffectKind::FanDynamics => v.push(e.fan_dynamics.map_or(1.0, |f| f.tau_s)),
                EffectKind::AmbientDrift => v.push(e.ambient_drift.map_or(0.0, |d| d.rate_c_per_h)),
                EffectKind::Radiation => v.push(e.radiation.map_or(0.3, |r| r.emissivity)),
                EffectKind::PowerDependence => v.push(
                    e.power_dependence
                        .map_or(0.0, |d| d.resistance_temp_coeff_per_k),
                ),
            }
        }
        v
    }

    /// The plant θ describes: `base` with the nominal parameters replaced and
    /// exactly this space's effects switched on.
    pub fn plant(&self, base: &PlantParams, theta: &[f64]) -> PlantParams {
        let v: Vec<f64> = self
            .params
            .iter()
            .zip(theta)
            .map(|(fp, t)| fp.transform.to_value(*t))
            .collect();
        let mut plant = base.clone();
        plant.effects = Default::default();
        plant.spring.specific_heat_j_per_kg_k = v[0] / plant.spring.mass_kg;
        plant.convection.h_natural_w_per_m2_k = v[1] / plant.spring.surface_area_m2;
        plant.convection.h_forced_w_per_m2_k = v[2] / plant.spring.surface_area_m2;
        plant.environment.ambient_c = v[3];
        let mut i = NOMINAL.len();
        let e = &mut plant.effects;
        for kind in &self.effects {
            match kind {
                EffectKind::SensorLag => e.sensor_lag = Some(SensorLag { tau_s: v[i] }),
                EffectKind::ActuationDelay => {
                    e.actuation_delay = Some(ActuationDelay { delay_s: v[i] })
                }
                EffectKind::LatentHeat => {
                    let kinetics = base.effects.latent_heat.map_or(0.5, |l| l.kinetics_tau_s);
                    e.latent_heat = Some(LatentHeat {
                        enthalpy_j: v[i],
                        heating_start_c: v[i + 1],
                        heating_end_c: v[i + 1] + v[i + 2],
                        cooling_end_c: v[i + 3],
                        cooling_start_c: v[i + 3] + v[i + 4],
                        kinetics_tau_s: kinetics,
                    })
                }
                EffectKind::EnclosureHeating => {
                    e.enclosure_heating = Some(EnclosureHeating {
                        heat_capacity_j_per_k: v[i],
                        conductance_w_per_k: v[i] / v[i + 1],
                    })
                }
                EffectKind::FanDynamics => e.fan_dynamics = Some(FanDynamics { tau_s: v[i] }),
                EffectKind::AmbientDrift => {
                    e.ambient_drift = Some(AmbientDrift { rate_c_per_h: v[i] })
                }
                EffectKind::Radiation => e.radiation = Some(Radiation { emissivity: v[i] }),
                EffectKind::PowerDependence => {
                    e.power_dependence = Some(PowerDependence {
                        resistance_temp_coeff_per_k: v[i],
                    })
                }
            }
            i += effect_params(*kind).len();
        }
        plant
    }

    /// Named physical values with standard errors (`std_theta` in θ units),
    /// for one effect (`Some`) or the nominal model (`None`). Windows are
    /// reported as the plant file names them (start and end).
    pub fn params_of(
        &self,
        effect: Option<EffectKind>,
        theta: &[f64],
        std_theta: &[f64],
    ) -> Vec<(String, f64, f64)> {
        let mut out = Vec::new();
        let mut rows: Vec<(&'static str, f64, f64)> = Vec::new();
        for (i, fp) in self.params.iter().enumerate() {
            if fp.effect != effect {
                continue;
            }
            let value = fp.transform.to_value(theta[i]);
            let std = (fp.transform.slope(theta[i])
                * std_theta.get(i).copied().unwrap_or(f64::NAN))
            .abs();
            rows.push((fp.name, value, std));
        }
        if effect == Some(EffectKind::EnclosureHeating) && rows.len() == 2 {
            let ((_, c, sc), (_, tau, st)) = (rows[0], rows[1]);
            let g = c / tau;
            let sg = g * ((sc / c).powi(2) + (st / tau).powi(2)).sqrt();
            out.push(("heat_capacity_j_per_k".to_owned(), c, sc));
            out.push(("conductance_w_per_k".to_owned(), g, sg));
            return out;
        }
        if effect == Some(EffectKind::LatentHeat) && rows.len() == 5 {
            let (l, hs, hw, ce, cw) = (rows[0], rows[1], rows[2], rows[3], rows[4]);
            let combine = |a: f64, b: f64| (a * a + b * b).sqrt();
            out.push(("enthalpy_j".to_owned(), l.1, l.2));
            out.push(("heating_start_c".to_owned(), hs.1, hs.2));
            out.push(("heating_end_c".to_owned(), hs.1 + hw.1, combine(hs.2, hw.2)));
            out.push((
                "cooling_start_c".to_owned(),
                ce.1 + cw.1,
                combine(ce.2, cw.2),
            ));
            out.push(("cooling_end_c".to_owned(), ce.1, ce.2));
            return out;
        }
        rows.into_iter()
            .map(|(n, v, s)| (n.to_owned(), v, s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn theta_round_trips_through_a_plant() {
        let base = PlantParams::nominal();
        let space = Space::new(&EffectKind::ALL);
        let theta = space.theta_of(&base);
        let plant = space.plant(&base, &theta);
        assert_eq!(plant.effects.active(), EffectKind::ALL.to_vec());
        let back = space.theta_of(&plant);
        for (a, b) in theta.iter().zip(&back) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        plant.validate().unwrap();
        assert!((plant.heat_capacity_j_per_k() - base.heat_capacity_j_per_k()).abs() < 1e-12);
    }

    #[test]
    fn latent_heat_is_reported_with_the_plant_file_names() {
        let space = Space::new(&[EffectKind::LatentHeat]);
        let theta = space.theta_of(&PlantParams::nominal());
        let std = vec![0.0; theta.len()];
        let names: Vec<String> = space
            .params_of(Some(EffectKind::LatentHeat), &theta, &std)
            .into_iter()
            .map(|(n, _, _)| n)
            .collect();
        assert_eq!(
            names,
            [
                "enthalpy_j",
                "heating_start_c",
                "heating_end_c",
                "cooling_start_c",
                "cooling_end_c"
            ]
        );
    }
}
