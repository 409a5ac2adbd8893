//! Plant parameters: physical names, SI units, loaded from a TOML plant file.
//!
//! The compiled-in default is `models/plant-nominal.toml` (derivation in
//! `docs/plant.md`); `--plant FILE` swaps in a calibrated or improved plant.
//! Unknown keys are rejected so that a typo in a plant file is an error rather
//! than a silently ignored parameter.

use super::effects::Effects;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The compiled-in default plant file.
pub const NOMINAL_PLANT_TOML: &str = include_str!("../../models/plant-nominal.toml");

/// Everything the simulator needs to know about one spring, its heater, its
/// cooling and its temperature sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Free-form label carried into recordings and reports.
    #[serde(default = "default_name")]
    pub name: String,
    pub spring: SpringParams,
    pub heater: HeaterParams,
    pub convection: ConvectionParams,
    pub environment: EnvironmentParams,
    pub sensor: SensorParams,
    #[serde(default)]
    pub integrator: IntegratorParams,
    /// Physics beyond the paper's first-order model; all off by default.
    #[serde(default, skip_serializing_if = "Effects::is_none")]
    pub effects: Effects,
    /// Heat from the neighbouring springs' chambers, when several springs are
    /// simulated side by side (the daemon's `[[springs]]`, the emulator's
    /// channels); ignored for a spring alone. Off by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupling: Option<CouplingParams>,
}

/// One chamber's hot air reaching its neighbour's: a conductance between each
/// pair of neighbouring springs (index ± 1), `Q_i = G · Σ_j (T_j − T_i)`,
/// with `G` from spring *i*'s file (the heat it takes in from each neighbour).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingParams {
    /// W/K from each neighbouring spring into this one.
    pub neighbour_conductance_w_per_k: f64,
}

fn default_name() -> String {
    "unnamed".to_owned()
}

/// The NiTi spring as a lumped thermal mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpringParams {
    pub mass_kg: f64,
    pub specific_heat_j_per_kg_k: f64,
    /// Wetted surface area that convects to the air.
    pub surface_area_m2: f64,
}

/// Joule heating through the MOSFET.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeaterParams {
    /// Mean electrical power into the spring at 100 % duty.
    pub power_at_full_duty_w: f64,
}

/// Newton cooling, fan off (natural) and fan on (forced).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConvectionParams {
    pub h_natural_w_per_m2_k: f64,
    pub h_forced_w_per_m2_k: f64,
}

/// The room around the gripper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentParams {
    pub ambient_c: f64,
}

/// Thermistor, divider and ADC (see [`crate::plant::sensor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// Standard deviation of white noise on the sensed temperature.
    pub noise_std_c: f64,
    /// NTC resistance at 25 °C.
    pub r25_ohm: f64,
    /// NTC Beta constant.
    pub beta_k: f64,
    /// Pull-up resistor between the reference and the ADC node.
    pub series_resistor_ohm: f64,
    /// ADC resolution; 12 on the STM32F103.
    pub adc_bits: u8,
}

/// Numerical integration settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorParams {
    /// Longest RK4 sub-step; a control period is split into equal sub-steps no longer than this.
    pub max_substep_s: f64,
}

impl Default for IntegratorParams {
    fn default() -> Self {
        IntegratorParams {
            max_substep_s: 0.05,
        }
    }
}

/// A plant file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PlantFileError {
    #[error("cannot read plant file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("plant file {path} is not valid TOML for a plant: {source}")]
    Parse {
        path: String,
        source: Box<toml::de::Error>,
    },
    #[error("plant parameter `{field}` is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl PlantParams {
    /// The compiled-in nominal plant.
    pub fn nominal() -> PlantParams {
        // The embedded file is checked by a unit test; failing here is a build defect.
        PlantParams::from_toml_str(NOMINAL_PLANT_TOML, "<embedded models/plant-nominal.toml>")
            .expect("embedded nominal plant file is valid")
    }

    /// Load and validate a plant file.
    pub fn load(path: &Path) -> Result<PlantParams, PlantFileError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlantFileError::Io {
            path: path.display().to_string(),
            source,
        })?;
        PlantParams::from_toml_str(&text, &path.display().to_string())
    }

    /// Load `path` if given, else the nominal plant.
    pub fn load_or_nominal(path: Option<&Path>) -> Result<PlantParams, PlantFileError> {
        match path {
            Some(p) => PlantParams::load(p),
            None => Ok(PlantParams::nominal()),
        }
    }

    /// Parse and validate plant TOML; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<PlantParams, PlantFileError> {
        let params: PlantParams = toml::from_str(text).map_err(|e| PlantFileError::Parse {
            path: origin.to_owned(),
            source: Box::new(e),
        })?;
        params.validate()?;
        Ok(params)
    }

    /// Serialise as a plant file.
    pub fn to_toml_string(&self) -> String {
        // Serialising plain structs of numbers and strings cannot fail.
        toml::to_string_pretty(self).expect("plant parameters serialise to TOML")
    }

    /// Reject parameters that are non-physical or would break the integrator.
    pub fn validate(&self) -> Result<(), PlantFileError> {
        positive("spring.mass_kg", self.spring.mass_kg)?;
        positive(
            "spring.specific_heat_j_per_kg_k",
            self.spring.specific_heat_j_per_kg_k,
        )?;
        positive("spring.surface_area_m2", self.spring.surface_area_m2)?;
        non_negative(
            "heater.power_at_full_duty_w",
            self.heater.power_at_full_duty_w,
        )?;
        positive(
            "convection.h_natural_w_per_m2_k",
            self.convection.h_natural_w_per_m2_k,
        )?;
        positive(
            "convection.h_forced_w_per_m2_k",
            self.convection.h_forced_w_per_m2_k,
        )?;
        finite_in(
            "environment.ambient_c",
            self.environment.ambient_c,
            -40.0,
            60.0,
        )?;
        non_negative("sensor.noise_std_c", self.sensor.noise_std_c)?;
        positive("sensor.r25_ohm", self.sensor.r25_ohm)?;
        positive("sensor.beta_k", self.sensor.beta_k)?;
        positive(
            "sensor.series_resistor_ohm",
            self.sensor.series_resistor_ohm,
        )?;
        if !(8..=16).contains(&self.sensor.adc_bits) {
            return Err(PlantFileError::Invalid {
                field: "sensor.adc_bits",
                reason: format!("{} is outside 8–16", self.sensor.adc_bits),
            });
        }
        finite_in(
            "integrator.max_substep_s",
            self.integrator.max_substep_s,
            1e-6,
            1.0,
        )?;
        if let Some(c) = self.coupling {
            finite_in(
                "coupling.neighbour_conductance_w_per_k",
                c.neighbour_conductance_w_per_k,
                0.0,
                1.0,
            )?;
        }
        self.effects.validate()
    }

    /// Lumped heat capacity m·c.
    pub fn heat_capacity_j_per_k(&self) -> f64 {
        self.spring.mass_kg * self.spring.specific_heat_j_per_kg_k
    }

    /// Convective conductance h·A for the given fan state.
    pub fn conductance_w_per_k(&self, fan: bool) -> f64 {
        let h = if fan {
            self.convection.h_forced_w_per_m2_k
        } else {
            self.convection.h_natural_w_per_m2_k
        };
        h * self.spring.surface_area_m2
    }

    /// First-order time constant m·c / (h·A).
    pub fn time_constant_s(&self, fan: bool) -> f64 {
        self.heat_capacity_j_per_k() / self.conductance_w_per_k(fan)
    }

    /// Steady-state temperature the nominal model reaches at a constant actuation.
    pub fn steady_state_c(&self, duty_pct: f64, fan: bool) -> f64 {
        self.environment.ambient_c
            + duty_pct / 100.0 * self.heater.power_at_full_duty_w / self.conductance_w_per_k(fan)
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), PlantFileError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(PlantFileError::Invalid {
            field,
            reason: format!("{v} must be a positive finite number"),
        })
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), PlantFileError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(PlantFileError::Invalid {
            field,
            reason: format!("{v} must be a non-negative finite number"),
        })
    }
}

/// `v` finite and inside `lo..=hi`, else an error naming `field` (shared with [`super::effects`]).
pub(super) fn finite_in(
    field: &'static str,
    v: f64,
    lo: f64,
    hi: f64,
) -> Result<(), PlantFileError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(PlantFileError::Invalid {
            field,
            reason: format!("{v} is outside {lo}–{hi}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_nominal_plant_parses_and_is_physical() {
        let p = PlantParams::nominal();
        assert_eq!(p.name, "nominal");
        // The derivation in docs/plant.md: C ≈ 0.86 J/K, τ ≈ 50 s fan off, ≈ 8 s fan on.
        assert!((p.heat_capacity_j_per_k() - 0.862).abs() < 0.01);
        assert!((p.time_constant_s(false) - 50.6).abs() < 1.0);
        assert!((p.time_constant_s(true) - 8.4).abs() < 0.2);
        // Full power must be able to reach the top of the paper's 35–70 °C range.
        assert!(p.steady_state_c(100.0, false) > 80.0);
    }

    #[test]
    fn round_trips_through_toml() {
        let p = PlantParams::nominal();
        let back = PlantParams::from_toml_str(&p.to_toml_string(), "test").unwrap();
        assert_eq!(p, back);
    }

    #[test]
    fn rejects_unknown_keys_and_bad_values_by_name() {
        let typo = NOMINAL_PLANT_TOML.replace("mass_kg", "mas_kg");
        let err = PlantParams::from_toml_str(&typo, "typo.toml").unwrap_err();
        assert!(err.to_string().contains("typo.toml"), "{err}");

        let negative =
            NOMINAL_PLANT_TOML.replace("h_forced_w_per_m2_k = 120.0", "h_forced_w_per_m2_k = -1.0");
        let err = PlantParams::from_toml_str(&negative, "neg.toml").unwrap_err();
        assert!(
            err.to_string().contains("convection.h_forced_w_per_m2_k"),
            "{err}"
        );

        let bits = NOMINAL_PLANT_TOML.replace("adc_bits = 12", "adc_bits = 40");
        assert!(PlantParams::from_toml_str(&bits, "bits.toml").is_err());
    }
}
