//! Physics the paper's first-order model leaves out, as optional plant-file terms.
//!
//! Each effect is a documented physical mechanism with named parameters. It is
//! off unless its table is present in the plant file (`[effects.sensor_lag]`
//! …), so the nominal plant stays the paper's Eq. 2. The mismatch tool
//! (`smagrip sysid`) fits these same terms to recordings and writes the ones it
//! finds into an improved plant file, which the simulator, the trainer, the
//! evaluation, the MCU emulator and the daemon then load like any other plant:
//! one set of equations for every consumer.
//!
//! | effect | mechanism | parameters |
//! |---|---|---|
//! | `sensor_lag` | the thermistor bead and its glue are a thermal mass of their own: the sensed temperature follows the spring's with a first-order lag, and, optionally, the fan blowing over the bead pulls it towards the air, so with the fan on it reads a hot spring a little low | `tau_s`, `air_coupling_fan_on_ratio` (optional) |
//! | `actuation_delay` | commands take effect late (USB latency, firmware queue, MOSFET gate driver) | `delay_s` |
//! | `latent_heat` | the martensite ↔ austenite transformation absorbs enthalpy while heating through one window and releases it while cooling through a lower one (hysteresis) | `enthalpy_j`, `heating_start_c`, `heating_end_c`, `cooling_start_c`, `cooling_end_c` |
//! | `enclosure_heating` | the spring convects to the air of its chamber, which is a second thermal mass coupled to the room — more strongly while the fan runs — and, optionally, to the chamber's walls, a heat store of their own | `heat_capacity_j_per_k`, `conductance_w_per_k`, `conductance_fan_on_w_per_k` (optional), `wall_heat_capacity_j_per_k` and `wall_conductance_w_per_k` (optional, together) |
//! | `fan_dynamics` | the fan spins up and down over seconds (a motor drives the spin-up, only drag the coast), so forced convection ramps | `tau_s`, `coast_down_tau_s` (optional) |
//! | `ambient_drift` | the room warms or cools during a session | `rate_c_per_h` |
//! | `room_cycle` | the room's air conditioning cycles: its thermostat switches heating and cooling at the edges of a band, so the room ramps up and down (a triangle wave) every tens of minutes | `amplitude_c`, `period_s`, `phase_s` |
//! | `radiation` | grey-body exchange with the surroundings, ∝ T⁴ | `emissivity` |
//! | `power_dependence` | the MOSFET switches a constant voltage across a resistance that grows with temperature (and phase), so the delivered power falls as the spring heats | `resistance_temp_coeff_per_k` |
//!
//! `docs/plant.md` and `docs/sysid.md` give the equations.

use super::params::{PlantFileError, finite_in as range};
use serde::{Deserialize, Serialize};

/// The optional terms of one plant; `None` is off.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_lag: Option<SensorLag>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuation_delay: Option<ActuationDelay>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_heat: Option<LatentHeat>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enclosure_heating: Option<EnclosureHeating>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fan_dynamics: Option<FanDynamics>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ambient_drift: Option<AmbientDrift>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radiation: Option<Radiation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub power_dependence: Option<PowerDependence>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room_cycle: Option<RoomCycle>,
}

/// `dT_sensor/dt = [(T_spring − T_sensor) + s·a·(T_air − T_sensor)] / tau_s`,
/// `s` the fan's level.
///
/// The bead is glued to the spring but sits in the air: the fan blowing over
/// it pulls it towards the air, `a` times as strongly as its contact pulls it
/// to the spring, so with the fan on it reads `(T + a·T_air) / (1 + a)`, a
/// little below a hot spring. (Its exchange with still air is there too, but a
/// recording cannot tell it from the spring's own h and heat capacity — it
/// scales the reading's rise and fall alike — so they carry it.) `a` is 0
/// unless the plant file gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorLag {
    pub tau_s: f64,
    /// `a` above: the bead's exchange with the air while the fan runs, over
    /// its exchange with the spring. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub air_coupling_fan_on_ratio: Option<f64>,
}

impl SensorLag {
    /// A bead that exchanges heat with the spring only.
    pub fn plain(tau_s: f64) -> SensorLag {
        SensorLag {
            tau_s,
            air_coupling_fan_on_ratio: None,
        }
    }

    /// `a` if the fan pulls the bead towards the air at all.
    #[inline(always)]
    pub fn air_coupling(&self) -> Option<f64> {
        self.air_coupling_fan_on_ratio.filter(|a| *a > 0.0)
    }
}

/// The actuation commanded at `t` acts from `t + delay_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuationDelay {
    pub delay_s: f64,
}

/// Transformation enthalpy with separate heating and cooling windows.
///
/// The austenite fraction ξ relaxes (time constant `kinetics_tau_s`) towards
/// a linear ramp in temperature: on heating towards
/// `(T − heating_start_c)/(heating_end_c − heating_start_c)` when that is above
/// ξ, on cooling towards `(T − cooling_end_c)/(cooling_start_c − cooling_end_c)`
/// when that is below ξ, and it stays put in between (the hysteresis loop).
/// The spring's heat balance carries `−enthalpy_j · dξ/dt`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentHeat {
    pub enthalpy_j: f64,
    /// Austenite start, A_s.
    pub heating_start_c: f64,
    /// Austenite finish, A_f.
    pub heating_end_c: f64,
    /// Martensite start, M_s (the upper end of the cooling window).
    pub cooling_start_c: f64,
    /// Martensite finish, M_f.
    pub cooling_end_c: f64,
    /// How fast ξ follows its equilibrium ramp; small against the thermal time constants.
    #[serde(default = "default_kinetics_tau_s")]
    pub kinetics_tau_s: f64,
}

fn default_kinetics_tau_s() -> f64 {
    0.5
}

/// Chamber air between the spring and the room.
///
/// `C_e · dT_e/dt = h·A·(T − T_e) − G·(T_e − T_amb) − G_w·(T_e − T_w)`, and
/// with walls `C_w · dT_w/dt = G_w·(T_e − T_w)`; the spring then convects to
/// `T_e` instead of to the room. The walls make the chamber warm on two time
/// scales: its air in tens of seconds, its walls over minutes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnclosureHeating {
    pub heat_capacity_j_per_k: f64,
    /// Exchange with the room with the fan off.
    pub conductance_w_per_k: f64,
    /// Exchange with the room with the fan running (the chamber is ventilated);
    /// in between it follows the fan's level. Default: the same as fan off.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conductance_fan_on_w_per_k: Option<f64>,
    /// The chamber's walls and fittings: a heat store the air exchanges with
    /// (`wall_conductance_w_per_k`), so the chamber warms on two time scales.
    /// Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_heat_capacity_j_per_k: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_conductance_w_per_k: Option<f64>,
}

impl EnclosureHeating {
    /// The wall node, if it has one: (heat capacity, conductance to the air).
    #[inline(always)]
    pub fn wall(&self) -> Option<(f64, f64)> {
        match (
            self.wall_heat_capacity_j_per_k,
            self.wall_conductance_w_per_k,
        ) {
            (Some(c), Some(g)) if c > 0.0 && g > 0.0 => Some((c, g)),
            _ => None,
        }
    }

    /// The exchange with the room at fan level `level` (0 off, 1 full speed).
    pub fn conductance_at_w_per_k(&self, level: f64) -> f64 {
        let on = self
            .conductance_fan_on_w_per_k
            .unwrap_or(self.conductance_w_per_k);
        self.conductance_w_per_k + level.clamp(0.0, 1.0) * (on - self.conductance_w_per_k)
    }
}

/// Fan speed `s ∈ [0, 1]` with `ds/dt = (fan − s)/τ`; `h = h_nat + s·(h_forced − h_nat)`.
///
/// `τ = tau_s` while the fan spins up, `coast_down_tau_s` while it runs down: a
/// motor drives the spin-up, only drag slows the coast (default: the same).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FanDynamics {
    pub tau_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coast_down_tau_s: Option<f64>,
}

impl FanDynamics {
    /// The time constant towards `target` from speed `speed`.
    pub fn tau_towards_s(&self, target: f64, speed: f64) -> f64 {
        if target < speed {
            self.coast_down_tau_s.unwrap_or(self.tau_s)
        } else {
            self.tau_s
        }
    }

    /// The faster of the two time constants.
    pub fn fastest_tau_s(&self) -> f64 {
        self.tau_s.min(self.coast_down_tau_s.unwrap_or(self.tau_s))
    }
}

/// `T_amb(t) = ambient_c + rate_c_per_h · t / 3600`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmbientDrift {
    pub rate_c_per_h: f64,
}

/// The room on a thermostat's cycle: `T_amb(t) += amplitude_c · tri((t + phase_s) / period_s)`,
/// where `tri` runs linearly from −1 at whole periods to +1 at half periods and back.
///
/// A thermostat with a dead band heats (or cools) the room at a roughly constant
/// rate until it reaches one edge of the band, then lets it fall back to the
/// other: the room's temperature is a triangle wave. Time is the plant's own
/// (engine time; 0 at the start of a replayed recording).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomCycle {
    /// Half the peak-to-peak swing.
    pub amplitude_c: f64,
    pub period_s: f64,
    /// Where in its cycle the room is at t = 0 (0: at its coldest).
    pub phase_s: f64,
}

impl RoomCycle {
    /// The room's offset from the plant file's `ambient_c` at plant time `t_s`.
    pub fn offset_c(&self, t_s: f64) -> f64 {
        let u = ((t_s + self.phase_s) / self.period_s).rem_euclid(1.0);
        self.amplitude_c * (1.0 - 4.0 * (u - 0.5).abs())
    }
}

/// `−ε·σ·A·(T⁴ − T_amb⁴)`, temperatures in kelvin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Radiation {
    pub emissivity: f64,
}

/// `P = duty · P_full / (1 + α·(T − 25 °C))`: constant voltage across `R(T) = R₂₅·(1 + α·(T − 25))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowerDependence {
    pub resistance_temp_coeff_per_k: f64,
}

/// The effects by name, in the order reports list them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EffectKind {
    SensorLag,
    ActuationDelay,
    LatentHeat,
    EnclosureHeating,
    FanDynamics,
    AmbientDrift,
    Radiation,
    PowerDependence,
    RoomCycle,
}

impl EffectKind {
    pub const ALL: [EffectKind; 9] = [
        EffectKind::SensorLag,
        EffectKind::ActuationDelay,
        EffectKind::LatentHeat,
        EffectKind::EnclosureHeating,
        EffectKind::FanDynamics,
        EffectKind::AmbientDrift,
        EffectKind::Radiation,
        EffectKind::PowerDependence,
        EffectKind::RoomCycle,
    ];

    pub fn name(self) -> &'static str {
        match self {
            EffectKind::SensorLag => "sensor_lag",
            EffectKind::ActuationDelay => "actuation_delay",
            EffectKind::LatentHeat => "latent_heat",
            EffectKind::EnclosureHeating => "enclosure_heating",
            EffectKind::FanDynamics => "fan_dynamics",
            EffectKind::AmbientDrift => "ambient_drift",
            EffectKind::Radiation => "radiation",
            EffectKind::PowerDependence => "power_dependence",
            EffectKind::RoomCycle => "room_cycle",
        }
    }

    /// Parse a name as written in plant files, reports and `--effects`.
    pub fn parse(name: &str) -> Option<EffectKind> {
        EffectKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Parse a comma-separated list; an empty string or `none` is the empty list.
    pub fn parse_list(list: &str) -> Result<Vec<EffectKind>, String> {
        let mut out = Vec::new();
        for part in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            if part == "none" {
                continue;
            }
            let kind = EffectKind::parse(part).ok_or_else(|| {
                let known: Vec<&str> = EffectKind::ALL.iter().map(|k| k.name()).collect();
                format!("unknown effect `{part}` (known: {})", known.join(", "))
            })?;
            if !out.contains(&kind) {
                out.push(kind);
            }
        }
        Ok(out)
    }
}

impl std::fmt::Display for EffectKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Effects {
    /// True when every effect is off: the paper's model.
    pub fn is_none(&self) -> bool {
        self.active().is_empty()
    }

    /// Which effects are switched on.
    pub fn active(&self) -> Vec<EffectKind> {
        EffectKind::ALL
            .into_iter()
            .filter(|k| self.is_on(*k))
            .collect()
    }

    pub fn is_on(&self, kind: EffectKind) -> bool {
        match kind {
            EffectKind::SensorLag => self.sensor_lag.is_some(),
            EffectKind::ActuationDelay => self.actuation_delay.is_some(),
            EffectKind::LatentHeat => self.latent_heat.is_some(),
            EffectKind::EnclosureHeating => self.enclosure_heating.is_some(),
            EffectKind::FanDynamics => self.fan_dynamics.is_some(),
            EffectKind::AmbientDrift => self.ambient_drift.is_some(),
            EffectKind::Radiation => self.radiation.is_some(),
            EffectKind::PowerDependence => self.power_dependence.is_some(),
            EffectKind::RoomCycle => self.room_cycle.is_some(),
        }
    }

    /// Switch an effect on with its starting-point parameters (the mismatch
    /// tool's initial guess), keeping it as it is when it is already on.
    pub fn enable_default(&mut self, kind: EffectKind) {
        match kind {
            EffectKind::SensorLag => {
                self.sensor_lag.get_or_insert(SensorLag::plain(1.0));
            }
            EffectKind::ActuationDelay => {
                self.actuation_delay
                    .get_or_insert(ActuationDelay { delay_s: 0.5 });
            }
            EffectKind::LatentHeat => {
                self.latent_heat.get_or_insert(LatentHeat {
                    enthalpy_j: 5.0,
                    heating_start_c: 45.0,
                    heating_end_c: 60.0,
                    cooling_start_c: 50.0,
                    cooling_end_c: 35.0,
                    kinetics_tau_s: default_kinetics_tau_s(),
                });
            }
            EffectKind::EnclosureHeating => {
                self.enclosure_heating.get_or_insert(EnclosureHeating {
                    heat_capacity_j_per_k: 20.0,
                    conductance_w_per_k: 0.1,
                    conductance_fan_on_w_per_k: None,
                    wall_heat_capacity_j_per_k: None,
                    wall_conductance_w_per_k: None,
                });
            }
            EffectKind::FanDynamics => {
                self.fan_dynamics.get_or_insert(FanDynamics {
                    tau_s: 1.0,
                    coast_down_tau_s: None,
                });
            }
            EffectKind::AmbientDrift => {
                self.ambient_drift
                    .get_or_insert(AmbientDrift { rate_c_per_h: 0.0 });
            }
            EffectKind::Radiation => {
                self.radiation.get_or_insert(Radiation { emissivity: 0.3 });
            }
            EffectKind::PowerDependence => {
                self.power_dependence.get_or_insert(PowerDependence {
                    resistance_temp_coeff_per_k: 0.001,
                });
            }
            EffectKind::RoomCycle => {
                self.room_cycle.get_or_insert(RoomCycle {
                    amplitude_c: 0.5,
                    period_s: 1800.0,
                    phase_s: 0.0,
                });
            }
        }
    }

    /// Reject parameters that are non-physical or would break the integrator.
    pub fn validate(&self) -> Result<(), PlantFileError> {
        if let Some(e) = &self.sensor_lag {
            range("effects.sensor_lag.tau_s", e.tau_s, 0.0, 600.0)?;
            if let Some(a) = e.air_coupling_fan_on_ratio {
                // At 0.5 a third of what the bead reads is the air: beyond it
                // it is no sensor on the spring (and sysid's range ends there).
                range("effects.sensor_lag.air_coupling_fan_on_ratio", a, 0.0, 0.5)?;
            }
        }
        if let Some(e) = &self.actuation_delay {
            range("effects.actuation_delay.delay_s", e.delay_s, 0.0, 60.0)?;
        }
        if let Some(e) = &self.latent_heat {
            range("effects.latent_heat.enthalpy_j", e.enthalpy_j, 0.0, 1e4)?;
            for (field, v) in [
                ("effects.latent_heat.heating_start_c", e.heating_start_c),
                ("effects.latent_heat.heating_end_c", e.heating_end_c),
                ("effects.latent_heat.cooling_start_c", e.cooling_start_c),
                ("effects.latent_heat.cooling_end_c", e.cooling_end_c),
            ] {
                range(field, v, -50.0, 200.0)?;
            }
            if e.heating_end_c <= e.heating_start_c {
                return Err(invalid(
                    "effects.latent_heat.heating_end_c",
                    "must be above heating_start_c",
                ));
            }
            if e.cooling_start_c <= e.cooling_end_c {
                return Err(invalid(
                    "effects.latent_heat.cooling_start_c",
                    "must be above cooling_end_c (cooling runs from start down to end)",
                ));
            }
            range(
                "effects.latent_heat.kinetics_tau_s",
                e.kinetics_tau_s,
                0.05,
                600.0,
            )?;
        }
        if let Some(e) = &self.enclosure_heating {
            range(
                "effects.enclosure_heating.heat_capacity_j_per_k",
                e.heat_capacity_j_per_k,
                1e-3,
                1e6,
            )?;
            range(
                "effects.enclosure_heating.conductance_w_per_k",
                e.conductance_w_per_k,
                1e-6,
                1e3,
            )?;
            if let Some(g) = e.conductance_fan_on_w_per_k {
                range(
                    "effects.enclosure_heating.conductance_fan_on_w_per_k",
                    g,
                    1e-6,
                    1e3,
                )?;
            }
            if let Some(c) = e.wall_heat_capacity_j_per_k {
                range(
                    "effects.enclosure_heating.wall_heat_capacity_j_per_k",
                    c,
                    0.0,
                    1e6,
                )?;
            }
            if let Some(g) = e.wall_conductance_w_per_k {
                range(
                    "effects.enclosure_heating.wall_conductance_w_per_k",
                    g,
                    0.0,
                    1e3,
                )?;
            }
            if e.wall_heat_capacity_j_per_k.is_some() != e.wall_conductance_w_per_k.is_some() {
                return Err(PlantFileError::Invalid {
                    field: if e.wall_heat_capacity_j_per_k.is_some() {
                        "effects.enclosure_heating.wall_conductance_w_per_k"
                    } else {
                        "effects.enclosure_heating.wall_heat_capacity_j_per_k"
                    },
                    reason: "walls need both a heat capacity and a conductance to the air".into(),
                });
            }
        }
        if let Some(e) = &self.fan_dynamics {
            range("effects.fan_dynamics.tau_s", e.tau_s, 0.0, 600.0)?;
            if let Some(t) = e.coast_down_tau_s {
                range("effects.fan_dynamics.coast_down_tau_s", t, 0.0, 600.0)?;
            }
        }
        if let Some(e) = &self.ambient_drift {
            range(
                "effects.ambient_drift.rate_c_per_h",
                e.rate_c_per_h,
                -50.0,
                50.0,
            )?;
        }
        if let Some(e) = &self.radiation {
            range("effects.radiation.emissivity", e.emissivity, 0.0, 1.0)?;
        }
        if let Some(e) = &self.power_dependence {
            range(
                "effects.power_dependence.resistance_temp_coeff_per_k",
                e.resistance_temp_coeff_per_k,
                -0.005,
                0.05,
            )?;
        }
        if let Some(e) = &self.room_cycle {
            range("effects.room_cycle.amplitude_c", e.amplitude_c, 0.0, 20.0)?;
            range("effects.room_cycle.period_s", e.period_s, 60.0, 86_400.0)?;
            range("effects.room_cycle.phase_s", e.phase_s, -86_400.0, 86_400.0)?;
        }
        Ok(())
    }
}

fn invalid(field: &'static str, reason: &str) -> PlantFileError {
    PlantFileError::Invalid {
        field,
        reason: reason.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_lists_parse() {
        for k in EffectKind::ALL {
            assert_eq!(EffectKind::parse(k.name()), Some(k));
        }
        assert_eq!(
            EffectKind::parse_list("sensor_lag, latent_heat,sensor_lag").unwrap(),
            vec![EffectKind::SensorLag, EffectKind::LatentHeat]
        );
        assert!(EffectKind::parse_list("none").unwrap().is_empty());
        let err = EffectKind::parse_list("sensor_lagg").unwrap_err();
        assert!(
            err.contains("sensor_lagg") && err.contains("radiation"),
            "{err}"
        );
    }

    #[test]
    fn the_room_cycle_is_a_triangle() {
        let c = RoomCycle {
            amplitude_c: 2.0,
            period_s: 1000.0,
            phase_s: 250.0,
        };
        // t + phase = 250: a quarter period, on the way up through zero.
        assert!(c.offset_c(0.0).abs() < 1e-12);
        assert!((c.offset_c(250.0) - 2.0).abs() < 1e-12);
        assert!((c.offset_c(750.0) + 2.0).abs() < 1e-12);
        assert!((c.offset_c(125.0) - 1.0).abs() < 1e-12);
        assert!((c.offset_c(-750.0) - c.offset_c(250.0)).abs() < 1e-12);
    }

    #[test]
    fn defaults_are_valid_and_inverted_windows_are_refused() {
        let mut e = Effects::default();
        for k in EffectKind::ALL {
            e.enable_default(k);
        }
        e.validate().unwrap();
        assert_eq!(e.active(), EffectKind::ALL.to_vec());
        let mut bad = e;
        if let Some(l) = bad.latent_heat.as_mut() {
            l.cooling_start_c = 30.0;
        }
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("cooling_start_c"), "{err}");
    }
}
