//! The concealed-effect plant: a spring with physics the mismatch tool must discover.
//!
//! This is deliberately *not* the plant model of [`crate::plant`]. A tool
//! that only recognises data made by its own equations proves little, so each
//! hidden effect here follows a law of its own, different from the candidate
//! term `smagrip sysid` fits:
//!
//! | effect | generator law (here) | candidate the tool fits |
//! |---|---|---|
//! | `sensor_lag` | a bead coupled to the spring *and* (weakly, fan-dependent) to the air, then a housing lag: two states, a small static error | one first-order lag |
//! | `actuation_delay` | FIFO transport delay with per-command jitter | one fixed delay |
//! | `latent_heat` | rate-independent Liang–Rogers cosine kinetics (apparent heat capacity) | linear ramps with relaxation kinetics |
//! | `enclosure_heating` | chamber air plus a wall discretised into three conducting nodes (a distributed mass); with `--ventilated-chamber`, while the fan runs room air is drawn through the chamber (exchange ∝ speed^0.8) and the air–wall film is forced (×(1 + 2·speed)) | one lumped air mass whose exchange with the room is linear in the fan level |
//! | `fan_dynamics` | asymmetric spin-up/coast-down, `h ∝ speed^0.8` (Nu ∝ Re^0.8) | a lag with its own spin-up and coast-down time constants, `h` linear in speed |
//! | `ambient_drift` | sinusoidal HVAC cycle of a few hours | a linear drift |
//! | `radiation` | to walls 0.5–1.5 °C colder than the air, emissivity rising with oxidation/temperature, `ε(T) = ε₂₅ + k·(T − 25)` | constant ε, to the air temperature |
//! | `room_cycle` | a sinusoidal air-conditioning cycle of 15–40 minutes, 0.6–1.5 °C amplitude | a triangle wave (a thermostat's relay cycle) |
//! | `power_dependence` | resistance jumping through the phase change (logistic in T) on top of a small linear metal coefficient | a linear resistance coefficient |
//!
//! The base parameters are the nominal plant's, perturbed per seed (±10 % on
//! heat capacity and both `h`, ±2 °C ambient; heater power is what a lab
//! measures electrically, so it is the plant file's), and every hidden
//! parameter is drawn per seed from a physical range away from the candidates'
//! starting points. It integrates with its own fixed 10 ms Heun step, and
//! measures through the same thermistor/ADC chain as the hardware, with white
//! noise plus a slow AR(1) wander of the electronics.
//!
//! For diagnosis only, [`TruthSpec::in_candidate_form`] can draw an effect in
//! its candidate's form instead (`synth --candidate-forms`), and the wander
//! can be left out (`synth --without-wander`): what separates a term's form,
//! the sensor's slow noise and the search (docs/sysid.md, "Form or search").

use crate::actions::Actuation;
use crate::plant::{EffectKind, PlantParams, Sensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use std::collections::VecDeque;
use std::f64::consts::PI;

const STEP_S: f64 = 0.01;
const KELVIN_OFFSET: f64 = 273.15;
const SIGMA: f64 = 5.670_374_419e-8;

/// A glued bead: it exchanges heat with the spring through its contact and,
/// more weakly, with the air around it (more with the fan on); its reading
/// then passes the smaller lag of its epoxy housing.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct TwoStageSensor {
    /// Contact time constant bead ↔ spring.
    pub bead_tau_s: f64,
    pub housing_tau_s: f64,
    /// Bead ↔ air time constants, fan off and fan on (≫ the contact's).
    pub air_tau_fan_off_s: f64,
    pub air_tau_fan_on_s: f64,
}

/// FIFO transport delay with a uniform per-command jitter.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct JitteredDelay {
    pub base_s: f64,
    pub jitter_s: f64,
}

/// Liang–Rogers cosine kinetics, rate independent.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CosineTransformation {
    pub enthalpy_j: f64,
    pub austenite_start_c: f64,
    pub austenite_finish_c: f64,
    pub martensite_start_c: f64,
    pub martensite_finish_c: f64,
}

/// Chamber air plus a three-node wall between it and the room.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DistributedEnclosure {
    pub air_heat_capacity_j_per_k: f64,
    pub wall_heat_capacity_j_per_k: f64,
    pub air_to_wall_w_per_k: f64,
    /// Conductance through the whole wall thickness.
    pub wall_w_per_k: f64,
    pub wall_to_room_w_per_k: f64,
    /// A chamber the fan ventilates (`synth --ventilated-chamber`): room air is
    /// drawn through it and the air–wall film is forced while the fan runs.
    pub ventilated: bool,
    /// Room air drawn through the chamber at full fan speed (ρ·c_p·flow), when ventilated.
    pub vent_fan_on_w_per_k: f64,
}

/// Asymmetric fan with a power-law convection coefficient.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct AsymmetricFan {
    pub spin_up_tau_s: f64,
    pub coast_down_tau_s: f64,
    pub exponent: f64,
}

/// Room temperature on an HVAC cycle.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SinusoidalRoom {
    pub amplitude_c: f64,
    pub period_s: f64,
    pub phase_rad: f64,
}

/// Radiation to walls colder than the air (a window, an air-conditioned
/// ceiling), with an emissivity that rises slightly with temperature (oxide film).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct OxideEmissivity {
    pub emissivity_at_25c: f64,
    pub per_k: f64,
    /// How much colder than the air the surfaces the spring sees are.
    pub walls_below_air_c: f64,
}

/// Resistance: a small metallic coefficient plus a logistic step through the transformation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PhaseResistance {
    pub linear_per_k: f64,
    /// R_austenite / R_martensite.
    pub austenite_ratio: f64,
    pub center_c: f64,
    pub width_c: f64,
}

/// The generator's hidden physics; `None` is absent.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct HiddenEffects {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_lag: Option<TwoStageSensor>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuation_delay: Option<JitteredDelay>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latent_heat: Option<CosineTransformation>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub enclosure_heating: Option<DistributedEnclosure>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fan_dynamics: Option<AsymmetricFan>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ambient_drift: Option<SinusoidalRoom>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radiation: Option<OxideEmissivity>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub power_dependence: Option<PhaseResistance>,
    /// The room's short HVAC cycle, on top of any slow `ambient_drift`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub room_cycle: Option<SinusoidalRoom>,
}

/// The parameters a plant with hidden effects was drawn with (the answer key).
#[derive(Debug, Clone, Serialize)]
pub struct TruthSpec {
    pub seed: u64,
    pub effects: Vec<EffectKind>,
    pub base: PlantParams,
    pub hidden: HiddenEffects,
    /// Hidden effects drawn in the form `sysid` fits instead of the
    /// generator's own law ([`TruthSpec::in_candidate_form`]): a diagnostic.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub candidate_forms: Vec<EffectKind>,
    /// The thermistor electronics' slow wander, added to every reading: an
    /// AR(1) offset with this standard deviation per [`TruthPlant::step`] (one
    /// control period in `synth`; [`WANDER_STEP_C`], or 0 with `synth
    /// --without-wander`, a diagnostic) and [`WANDER_POLE`] from one step to the next.
    pub electronics_wander_step_c: f64,
}

/// The electronics' wander per step (`synth`'s 0.5 s control period), °C: with
/// [`WANDER_POLE`] a stationary ±0.04 °C that changes over minutes
/// (correlation time ≈ 100 s). The noise estimate from second differences
/// does not see it.
pub const WANDER_STEP_C: f64 = 0.004;
/// The wander's AR(1) pole per step.
pub const WANDER_POLE: f64 = 0.995;

fn draw(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    rng.random_range(lo..=hi)
}

impl TruthSpec {
    /// Draw a plant with `effects` hidden in it.
    pub fn draw(effects: &[EffectKind], seed: u64) -> TruthSpec {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x005E_ED0F_7A07);
        let mut base = PlantParams::nominal();
        base.name = "synthetic (concealed effects)".to_owned();
        base.spring.specific_heat_j_per_kg_k *= draw(&mut rng, 0.9, 1.1);
        base.convection.h_natural_w_per_m2_k *= draw(&mut rng, 0.9, 1.1);
        base.convection.h_forced_w_per_m2_k *= draw(&mut rng, 0.9, 1.1);
        base.environment.ambient_c += draw(&mut rng, -2.0, 2.0);
        let mut hidden = HiddenEffects::default();
        // Draw every effect's parameters whatever is asked, so that a seed gives the
        // same hidden parameters for an effect alone and in any combination.
        let sensor = TwoStageSensor {
            bead_tau_s: draw(&mut rng, 1.5, 3.0),
            housing_tau_s: draw(&mut rng, 0.2, 0.4),
            air_tau_fan_off_s: draw(&mut rng, 150.0, 250.0),
            air_tau_fan_on_s: draw(&mut rng, 40.0, 60.0),
        };
        let delay = JitteredDelay {
            base_s: draw(&mut rng, 0.8, 1.6),
            jitter_s: 0.2,
        };
        let a_s = draw(&mut rng, 42.0, 48.0);
        let m_s = a_s + draw(&mut rng, -2.0, 2.0);
        let latent = CosineTransformation {
            enthalpy_j: draw(&mut rng, 6.0, 12.0),
            austenite_start_c: a_s,
            austenite_finish_c: a_s + draw(&mut rng, 10.0, 14.0),
            martensite_start_c: m_s,
            martensite_finish_c: m_s - draw(&mut rng, 10.0, 14.0),
        };
        // A small printed chamber: ~7 L of air, 2–3 mm walls of ~20 g of plastic.
        let enclosure = DistributedEnclosure {
            air_heat_capacity_j_per_k: draw(&mut rng, 6.0, 10.0),
            wall_heat_capacity_j_per_k: draw(&mut rng, 20.0, 35.0),
            air_to_wall_w_per_k: draw(&mut rng, 0.3, 0.45),
            wall_w_per_k: draw(&mut rng, 1.0, 1.5),
            wall_to_room_w_per_k: draw(&mut rng, 0.12, 0.18),
            ventilated: false,
            // Drawn last (below), so that adding it changed no other effect's draw.
            vent_fan_on_w_per_k: 0.0,
        };
        let spin_up_tau_s = draw(&mut rng, 1.5, 3.0);
        let fan = AsymmetricFan {
            spin_up_tau_s,
            // A small brushless fan coasts down somewhat slower than it spins up.
            coast_down_tau_s: spin_up_tau_s * draw(&mut rng, 1.2, 1.5),
            exponent: 0.8,
        };
        let room = SinusoidalRoom {
            amplitude_c: draw(&mut rng, 2.0, 3.0),
            period_s: draw(&mut rng, 6.0, 10.0) * 3600.0,
            phase_rad: draw(&mut rng, -0.5, 0.5),
        };
        let radiation = OxideEmissivity {
            // Heat-treated NiTi wears a dark oxide: a high emissivity.
            emissivity_at_25c: draw(&mut rng, 0.75, 0.9),
            per_k: draw(&mut rng, 0.0001, 0.0003),
            walls_below_air_c: draw(&mut rng, 0.5, 1.5),
        };
        let resistance = PhaseResistance {
            linear_per_k: draw(&mut rng, 0.0005, 0.0015),
            austenite_ratio: draw(&mut rng, 1.08, 1.15),
            center_c: draw(&mut rng, 48.0, 56.0),
            width_c: draw(&mut rng, 8.0, 12.0),
        };
        // A chamber fan moving 0.25–0.5 L/s of room air: ρ·c_p·flow ≈ 0.3–0.6 W/K.
        let mut enclosure = enclosure;
        enclosure.vent_fan_on_w_per_k = draw(&mut rng, 0.3, 0.6);
        // Drawn after everything else for the same reason.
        let cycle = SinusoidalRoom {
            amplitude_c: draw(&mut rng, 0.6, 1.5),
            period_s: draw(&mut rng, 15.0, 40.0) * 60.0,
            phase_rad: draw(&mut rng, -PI, PI),
        };
        for kind in effects {
            match kind {
                EffectKind::SensorLag => hidden.sensor_lag = Some(sensor),
                EffectKind::ActuationDelay => hidden.actuation_delay = Some(delay),
                EffectKind::LatentHeat => hidden.latent_heat = Some(latent),
                EffectKind::EnclosureHeating => hidden.enclosure_heating = Some(enclosure),
                EffectKind::FanDynamics => hidden.fan_dynamics = Some(fan),
                EffectKind::AmbientDrift => hidden.ambient_drift = Some(room),
                EffectKind::Radiation => hidden.radiation = Some(radiation),
                EffectKind::PowerDependence => hidden.power_dependence = Some(resistance),
                EffectKind::RoomCycle => hidden.room_cycle = Some(cycle),
            }
        }
        let mut effects = effects.to_vec();
        effects.sort();
        TruthSpec {
            seed,
            effects,
            base,
            hidden,
            candidate_forms: Vec::new(),
            electronics_wander_step_c: WANDER_STEP_C,
        }
    }

    /// Draw `kinds` in (nearly) the form `sysid`'s candidate fits instead of
    /// the generator's law, each from the parameters the seed drew: a one-stage
    /// lag (the bead's contact; no housing, no air coupling), a delay without
    /// jitter (its mean), one lumped chamber (air and walls as one mass, with
    /// the distributed wall's steady-state conductance to the room and, if
    /// ventilated, an exchange linear in the fan's speed), `h` linear in the
    /// fan's speed, a room rising linearly at the sine's initial rate, a
    /// constant emissivity to the room, and the resistance's linear
    /// coefficient alone. Kinds that are not hidden are left out.
    ///
    /// This is not the proof of the tool — the proof is that it finds laws it
    /// does not have — but the diagnostic that tells a term's form from the
    /// search: what the generator's laws cost against what the search misses
    /// (docs/sysid.md, "Form or search"). `latent_heat` and `room_cycle` have
    /// no such version (a cosine against linear ramps, a sine against a
    /// triangle): they are left in the generator's law, and
    /// [`check_candidate_forms`] is what refuses them on a command line.
    pub fn in_candidate_form(&mut self, kinds: &[EffectKind]) {
        for &kind in kinds {
            // Only a hidden effect has a form to change.
            if !self.effects.contains(&kind) || !has_candidate_form(kind) {
                continue;
            }
            let h = &mut self.hidden;
            match kind {
                // Branches of the plant, not parameters (or no form at all).
                EffectKind::SensorLag
                | EffectKind::EnclosureHeating
                | EffectKind::AmbientDrift
                | EffectKind::LatentHeat
                | EffectKind::RoomCycle => {}
                EffectKind::ActuationDelay => {
                    if let Some(d) = h.actuation_delay.as_mut() {
                        d.base_s += d.jitter_s / 2.0;
                        d.jitter_s = 0.0;
                    }
                }
                EffectKind::FanDynamics => {
                    if let Some(f) = h.fan_dynamics.as_mut() {
                        f.exponent = 1.0;
                    }
                }
                EffectKind::Radiation => {
                    if let Some(r) = h.radiation.as_mut() {
                        r.per_k = 0.0;
                        r.walls_below_air_c = 0.0;
                    }
                }
                EffectKind::PowerDependence => {
                    if let Some(r) = h.power_dependence.as_mut() {
                        r.austenite_ratio = 1.0;
                    }
                }
            }
            if !self.candidate_forms.contains(&kind) {
                self.candidate_forms.push(kind);
            }
        }
        self.candidate_forms.sort();
    }

    fn in_candidate_form_of(&self, kind: EffectKind) -> bool {
        self.candidate_forms.contains(&kind)
    }
}

impl CosineTransformation {
    /// Equilibrium austenite fraction on heating and its slope dξ/dT.
    fn heating(&self, t: f64) -> (f64, f64) {
        cosine(t, self.austenite_start_c, self.austenite_finish_c)
    }
    /// Equilibrium austenite fraction on cooling and its slope dξ/dT.
    fn cooling(&self, t: f64) -> (f64, f64) {
        cosine(t, self.martensite_finish_c, self.martensite_start_c)
    }
}

/// `(1 − cos(π·(t − lo)/(hi − lo)))/2` on [lo, hi], and its derivative.
fn cosine(t: f64, lo: f64, hi: f64) -> (f64, f64) {
    if t <= lo {
        (0.0, 0.0)
    } else if t >= hi {
        (1.0, 0.0)
    } else {
        let w = hi - lo;
        let a = PI * (t - lo) / w;
        ((1.0 - a.cos()) / 2.0, PI * a.sin() / (2.0 * w))
    }
}

/// `Err` naming the first of `kinds` that [`TruthSpec::in_candidate_form`]
/// cannot draw in its candidate's form.
pub fn check_candidate_forms(kinds: &[EffectKind]) -> Result<(), String> {
    match kinds.iter().find(|k| !has_candidate_form(**k)) {
        Some(kind) => Err(format!(
            "{kind} has no candidate-form version in the generator: its law and the candidate's differ in shape, not in a parameter"
        )),
        None => Ok(()),
    }
}

/// Whether [`TruthSpec::in_candidate_form`] can draw `kind` in its candidate's
/// form: all but the latent heat and the room cycle.
fn has_candidate_form(kind: EffectKind) -> bool {
    !matches!(kind, EffectKind::LatentHeat | EffectKind::RoomCycle)
}

/// A running concealed-effect plant.
#[derive(Debug, Clone)]
pub struct TruthPlant {
    spec: TruthSpec,
    sensor: Sensor,
    rng: ChaCha8Rng,
    electronics_wander: Normal<f64>,
    t_s: f64,
    spring_c: f64,
    bead_c: f64,
    housing_c: f64,
    air_c: f64,
    wall_c: [f64; 3],
    fan_speed: f64,
    austenite: f64,
    wander_c: f64,
    pending: VecDeque<(f64, Actuation)>,
    acting: Actuation,
    /// [`TruthSpec::candidate_forms`] of the laws that are branches, not parameters.
    one_stage_lag: bool,
    lumped_chamber: bool,
    linear_room: bool,
}

impl TruthPlant {
    pub fn new(spec: TruthSpec, seed: u64) -> TruthPlant {
        let ambient = spec.base.environment.ambient_c;
        let sensor = Sensor::new(&spec.base.sensor);
        let mut plant = TruthPlant {
            sensor,
            rng: ChaCha8Rng::seed_from_u64(seed),
            // Set by the code only: WANDER_STEP_C, or 0 without the wander.
            electronics_wander: Normal::new(0.0, spec.electronics_wander_step_c)
                .expect("the wander's step is WANDER_STEP_C or 0"),
            t_s: 0.0,
            spring_c: ambient,
            bead_c: ambient,
            housing_c: ambient,
            air_c: ambient,
            wall_c: [ambient; 3],
            fan_speed: 0.0,
            austenite: 0.0,
            wander_c: 0.0,
            pending: VecDeque::new(),
            acting: Actuation {
                duty_pct: 0.0,
                fan: false,
            },
            one_stage_lag: spec.in_candidate_form_of(EffectKind::SensorLag),
            lumped_chamber: spec.in_candidate_form_of(EffectKind::EnclosureHeating),
            linear_room: spec.in_candidate_form_of(EffectKind::AmbientDrift),
            spec,
        };
        plant.austenite = plant
            .spec
            .hidden
            .latent_heat
            .map_or(0.0, |l| l.heating(ambient).0);
        plant
    }

    pub fn spec(&self) -> &TruthSpec {
        &self.spec
    }

    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    pub fn true_temp_c(&self) -> f64 {
        self.spring_c
    }

    pub fn ambient_c(&self) -> f64 {
        let base = self.spec.base.environment.ambient_c;
        let linear = self.linear_room;
        let drift = self.spec.hidden.ambient_drift.map_or(0.0, |r| {
            if linear {
                r.amplitude_c * 2.0 * PI / r.period_s * r.phase_rad.cos() * self.t_s
            } else {
                r.amplitude_c
                    * ((2.0 * PI * self.t_s / r.period_s + r.phase_rad).sin() - r.phase_rad.sin())
            }
        });
        let cycle = self.spec.hidden.room_cycle.map_or(0.0, |r| {
            r.amplitude_c * (2.0 * PI * self.t_s / r.period_s + r.phase_rad).sin()
        });
        base + drift + cycle
    }

    /// Temperature of the sensing element.
    fn element_c(&self) -> f64 {
        if self.spec.hidden.sensor_lag.is_some() {
            self.housing_c
        } else {
            self.spring_c
        }
    }

    /// Command an actuation now and advance by `dt_s`.
    pub fn step(&mut self, actuation: Actuation, dt_s: f64) {
        match self.spec.hidden.actuation_delay {
            Some(d) => {
                let jitter = self.rng.random_range(0.0..=d.jitter_s);
                let last = self.pending.back().map_or(f64::NEG_INFINITY, |p| p.0);
                self.pending
                    .push_back(((self.t_s + d.base_s + jitter).max(last), actuation));
            }
            None => self.acting = actuation,
        }
        let end = self.t_s + dt_s;
        while self.t_s < end - 1e-12 {
            while let Some(&(from, a)) = self.pending.front() {
                if from > self.t_s {
                    break;
                }
                self.acting = a;
                self.pending.pop_front();
            }
            let h = STEP_S.min(end - self.t_s);
            self.substep(h);
        }
        let step = self.electronics_wander.sample(&mut self.rng);
        self.wander_c = WANDER_POLE * self.wander_c + step;
    }

    fn heater_w(&self, t: f64) -> f64 {
        let p = self.acting.duty_ratio() * self.spec.base.heater.power_at_full_duty_w;
        match self.spec.hidden.power_dependence {
            Some(r) => {
                let resistance = |t: f64| {
                    let step = 1.0 / (1.0 + (-(t - r.center_c) / r.width_c).exp());
                    (1.0 + r.linear_per_k * (t - 25.0)) * (1.0 + (r.austenite_ratio - 1.0) * step)
                };
                p * resistance(25.0) / resistance(t)
            }
            None => p,
        }
    }

    /// The fan's speed, 0–1: its own dynamics when they are hidden, else the command.
    fn fan_speed_fraction(&self) -> f64 {
        match self.spec.hidden.fan_dynamics {
            Some(_) => self.fan_speed.clamp(0.0, 1.0),
            None => f64::from(u8::from(self.acting.fan)),
        }
    }

    fn h_w_per_m2_k(&self) -> f64 {
        let c = &self.spec.base.convection;
        match self.spec.hidden.fan_dynamics {
            Some(f) => {
                c.h_natural_w_per_m2_k
                    + (c.h_forced_w_per_m2_k - c.h_natural_w_per_m2_k)
                        * self.fan_speed.clamp(0.0, 1.0).powf(f.exponent)
            }
            None if self.acting.fan => c.h_forced_w_per_m2_k,
            None => c.h_natural_w_per_m2_k,
        }
    }

    /// Heat into the spring except latent heat, and the air temperature it sees.
    fn spring_heat_w(&self, t: f64, air: f64, ambient: f64) -> f64 {
        let area = self.spec.base.spring.surface_area_m2;
        let mut q = self.heater_w(t) - self.h_w_per_m2_k() * area * (t - air);
        if let Some(r) = self.spec.hidden.radiation {
            let eps = (r.emissivity_at_25c + r.per_k * (t - 25.0)).clamp(0.0, 1.0);
            let (tk, ak) = (
                t + KELVIN_OFFSET,
                ambient - r.walls_below_air_c + KELVIN_OFFSET,
            );
            q -= eps * SIGMA * area * (tk.powi(4) - ak.powi(4));
        }
        q
    }

    /// One Heun (explicit trapezoid) step of the sensible heat balance, then the phase update.
    fn substep(&mut self, h: f64) {
        let ambient = self.ambient_c();
        let c_spring = self.spec.base.heat_capacity_j_per_k();
        let area = self.spec.base.spring.surface_area_m2;
        let enclosure = self.spec.hidden.enclosure_heating;
        let air = if enclosure.is_some() {
            self.air_c
        } else {
            ambient
        };
        let q0 = self.spring_heat_w(self.spring_c, air, ambient);
        let c0 = c_spring + self.apparent_extra(q0, self.spring_c);
        let t_pred = self.spring_c + h * q0 / c0;
        let q1 = self.spring_heat_w(t_pred, air, ambient);
        let c1 = c_spring + self.apparent_extra(q1, t_pred);
        let t_new = self.spring_c + h * 0.5 * (q0 / c0 + q1 / c1);

        if let (Some(e), true) = (enclosure, self.lumped_chamber) {
            let from_spring = self.h_w_per_m2_k() * area * (self.spring_c - self.air_c);
            // The distributed wall's steady state: air → wall, two links of
            // 3·wall_w_per_k between its three nodes, wall → room.
            let through_wall = 1.0
                / (1.0 / e.air_to_wall_w_per_k
                    + 2.0 / (3.0 * e.wall_w_per_k)
                    + 1.0 / e.wall_to_room_w_per_k);
            // Ventilated: room air drawn through it, linear in the fan's speed (the candidate's law).
            let vent = if e.ventilated {
                e.vent_fan_on_w_per_k * self.fan_speed_fraction()
            } else {
                0.0
            };
            self.air_c += h * (from_spring - (through_wall + vent) * (self.air_c - ambient))
                / (e.air_heat_capacity_j_per_k + e.wall_heat_capacity_j_per_k);
        } else if let Some(e) = enclosure {
            let from_spring = self.h_w_per_m2_k() * area * (self.spring_c - self.air_c);
            let node_c = e.wall_heat_capacity_j_per_k / 3.0;
            let g_inner = 3.0 * e.wall_w_per_k;
            let speed = if e.ventilated {
                self.fan_speed_fraction()
            } else {
                0.0
            };
            let to_wall =
                e.air_to_wall_w_per_k * (1.0 + 2.0 * speed) * (self.air_c - self.wall_c[0]);
            let vent = e.vent_fan_on_w_per_k * speed.powf(0.8) * (self.air_c - ambient);
            let w = self.wall_c;
            let q01 = g_inner * (w[0] - w[1]);
            let q12 = g_inner * (w[1] - w[2]);
            let out = e.wall_to_room_w_per_k * (w[2] - ambient);
            self.air_c += h * (from_spring - to_wall - vent) / e.air_heat_capacity_j_per_k;
            self.wall_c[0] += h * (to_wall - q01) / node_c;
            self.wall_c[1] += h * (q01 - q12) / node_c;
            self.wall_c[2] += h * (q12 - out) / node_c;
        }
        if let Some(f) = self.spec.hidden.fan_dynamics {
            let target = f64::from(u8::from(self.acting.fan));
            let tau = if target > self.fan_speed {
                f.spin_up_tau_s
            } else {
                f.coast_down_tau_s
            };
            self.fan_speed += (target - self.fan_speed) * (1.0 - (-h / tau).exp());
        }
        if let (Some(s), true) = (self.spec.hidden.sensor_lag, self.one_stage_lag) {
            self.bead_c += (self.spring_c - self.bead_c) * (1.0 - (-h / s.bead_tau_s).exp());
            self.housing_c = self.bead_c;
        } else if let Some(s) = self.spec.hidden.sensor_lag {
            let air_tau = if self.acting.fan {
                s.air_tau_fan_on_s
            } else {
                s.air_tau_fan_off_s
            };
            self.bead_c +=
                h * ((self.spring_c - self.bead_c) / s.bead_tau_s + (air - self.bead_c) / air_tau);
            self.housing_c += (self.bead_c - self.housing_c) * (1.0 - (-h / s.housing_tau_s).exp());
        }
        self.spring_c = t_new;
        if let Some(l) = self.spec.hidden.latent_heat {
            if q0 > 0.0 {
                self.austenite = self.austenite.max(l.heating(t_new).0);
            } else {
                self.austenite = self.austenite.min(l.cooling(t_new).0);
            }
        }
        self.t_s += h;
    }

    /// `L·dξ/dT` while the spring is transforming in the direction the heat flows.
    fn apparent_extra(&self, q_w: f64, t: f64) -> f64 {
        let Some(l) = self.spec.hidden.latent_heat else {
            return 0.0;
        };
        let (eq, slope) = if q_w > 0.0 {
            l.heating(t)
        } else {
            l.cooling(t)
        };
        let transforming = if q_w > 0.0 {
            eq >= self.austenite - 1e-9
        } else {
            eq <= self.austenite + 1e-9
        };
        if transforming {
            l.enthalpy_j * slope
        } else {
            0.0
        }
    }

    /// Read the thermistor: element temperature, electronics wander, white noise, ADC.
    pub fn measure(&mut self) -> (u32, f64) {
        let element = self.element_c() + self.wander_c;
        self.sensor.read(element, &mut self.rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn heat_then_cool(effects: &[EffectKind]) -> (Vec<f64>, Vec<f64>) {
        let mut p = TruthPlant::new(TruthSpec::draw(effects, 3), 1);
        let (mut up, mut down) = (Vec::new(), Vec::new());
        for _ in 0..1000 {
            p.step(
                Actuation {
                    duty_pct: 60.0,
                    fan: false,
                },
                0.5,
            );
            up.push(p.true_temp_c());
        }
        for _ in 0..1000 {
            p.step(
                Actuation {
                    duty_pct: 0.0,
                    fan: false,
                },
                0.5,
            );
            down.push(p.true_temp_c());
        }
        (up, down)
    }

    #[test]
    fn without_hidden_effects_it_is_the_first_order_plant() {
        let spec = TruthSpec::draw(&[], 3);
        let model = crate::plant::Plant::new(spec.base.clone(), 0);
        let mut reference = model;
        let mut p = TruthPlant::new(spec, 1);
        let a = Actuation {
            duty_pct: 70.0,
            fan: false,
        };
        for _ in 0..400 {
            p.step(a, 0.5);
            reference.step(a, 0.5);
        }
        assert!((p.true_temp_c() - reference.true_temp_c()).abs() < 0.01);
    }

    #[test]
    fn transformation_slows_heating_through_its_window_and_conserves_energy_shape() {
        let (plain_up, _) = heat_then_cool(&[]);
        let (latent_up, latent_down) = heat_then_cool(&[EffectKind::LatentHeat]);
        // Slower to climb through the window, but the same final steady state.
        let idx = 60; // 30 s in: inside the window for a 60 % duty
        assert!(
            latent_up[idx] < plain_up[idx] - 1.0,
            "{} vs {}",
            latent_up[idx],
            plain_up[idx]
        );
        assert!((latent_up[999] - plain_up[999]).abs() < 0.05);
        assert!(latent_down.last().copied().unwrap_or(f64::NAN) < 40.0);
    }

    #[test]
    fn sensor_lags_and_seeds_fix_the_hidden_parameters() {
        let a = TruthSpec::draw(&[EffectKind::SensorLag], 9);
        let b = TruthSpec::draw(&[EffectKind::SensorLag, EffectKind::Radiation], 9);
        let (sa, sb) = (
            a.hidden.sensor_lag.map(|s| s.bead_tau_s),
            b.hidden.sensor_lag.map(|s| s.bead_tau_s),
        );
        assert_eq!(sa, sb);
        let mut p = TruthPlant::new(a, 2);
        p.step(
            Actuation {
                duty_pct: 100.0,
                fan: false,
            },
            2.0,
        );
        assert!(p.element_c() < p.true_temp_c() - 1.0);
    }

    /// The all-eight sessions of seeds 1–3 (40 minutes, `synth`'s excitation)
    /// and what a perfect deterministic model of them would leave held out
    /// (the last 30 %): the recorded actuations replayed through the
    /// generator's own laws and parameters, with the delay at its mean and no
    /// electronics wander or noise. It leaves the white noise, the wander
    /// and the jitter, so it sits above the noise, and `sysid`'s ≤ 2× the noise
    /// (issue #12) is within reach of a model with every law right. (Replayed
    /// with the session's own jitter and wander, it leaves the white noise.)
    #[test]
    fn a_perfect_model_holds_all_eight_out_above_the_noise_and_within_twice_it() {
        use crate::synth::{SynthConfig, generate};
        let rms = |a: &[f64], b: &[f64]| {
            (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len() as f64).sqrt()
        };
        for seed in 1..=3 {
            let all_eight = EffectKind::ALL
                .into_iter()
                .filter(|e| *e != EffectKind::RoomCycle)
                .collect();
            let cfg = SynthConfig::new(all_eight, seed, 40.0);
            let (recording, spec) = generate(&cfg);
            let noise_c = spec.base.sensor.noise_std_c;
            // The same random numbers as the session: its very jitter.
            let mut same = TruthPlant::new(spec.clone(), cfg.session_seed());
            let mut mean_delay = spec.clone();
            mean_delay.in_candidate_form(&[EffectKind::ActuationDelay]);
            let mut perfect = TruthPlant::new(mean_delay, 7);
            let (mut read, mut element, mut with_jitter, mut floor) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for row in &recording.rows {
                read.push(row.temp_c);
                element.push(same.element_c());
                with_jitter.push(same.element_c() + same.wander_c);
                floor.push(perfect.element_c());
                let _ = same.measure();
                let act = Actuation {
                    duty_pct: row.duty_pct,
                    fan: row.fan,
                };
                same.step(act, cfg.period_s);
                perfect.step(act, cfg.period_s);
            }
            let h = (read.len() as f64 * 0.7) as usize;
            let white = rms(&read[h..], &with_jitter[h..]);
            let perfect_c = rms(&read[h..], &floor[h..]);
            let jitter_c = rms(&element[h..], &floor[h..]);
            let noise_and_wander_c = rms(&read[..h], &element[..h]);
            println!(
                "all eight, seed {seed}: held out, perfect model {perfect_c:.3} °C; the noise alone {white:.3} °C; the jitter alone {jitter_c:.3} °C; noise and wander on the fitted part {noise_and_wander_c:.3} °C"
            );
            assert!(white < 1.1 * noise_c, "seed {seed}: {white}");
            assert!(
                perfect_c > 1.3 * noise_c && perfect_c < 2.0 * noise_c,
                "seed {seed}: {perfect_c} against {noise_c}"
            );
        }
    }

    /// `in_candidate_form` draws each law as the candidate sysid fits, from the
    /// seed's own parameters, and leaves the two it has no such form for.
    #[test]
    fn candidate_forms_are_the_candidates_laws_on_the_seeds_parameters() {
        let kinds = [
            EffectKind::SensorLag,
            EffectKind::ActuationDelay,
            EffectKind::AmbientDrift,
            EffectKind::LatentHeat,
        ];
        let drawn = TruthSpec::draw(&kinds, 4);
        let mut spec = drawn.clone();
        spec.in_candidate_form(&kinds);
        assert_eq!(
            spec.candidate_forms,
            vec![
                EffectKind::SensorLag,
                EffectKind::ActuationDelay,
                EffectKind::AmbientDrift
            ]
        );
        let (d0, d) = (
            drawn.hidden.actuation_delay.expect("drawn"),
            spec.hidden.actuation_delay.expect("drawn"),
        );
        assert_eq!(d.jitter_s, 0.0);
        assert!((d.base_s - (d0.base_s + d0.jitter_s / 2.0)).abs() < 1e-12);
        let err = check_candidate_forms(&[EffectKind::Radiation, EffectKind::LatentHeat])
            .expect_err("latent heat has no candidate form");
        assert!(err.starts_with("latent_heat"), "{err}");
        assert!(check_candidate_forms(&[EffectKind::Radiation]).is_ok());

        // One-stage lag (the bead's contact alone) and a linear room: after a
        // heating step the reading is the spring filtered once, and the room
        // rises at the sine's initial rate.
        let lag = spec.hidden.sensor_lag.expect("drawn");
        let room = spec.hidden.ambient_drift.expect("drawn");
        let spec = TruthSpec {
            hidden: HiddenEffects {
                latent_heat: None,
                actuation_delay: None,
                ..spec.hidden
            },
            ..spec
        };
        let base_c = spec.base.environment.ambient_c;
        let (mut one, mut two) = (
            TruthPlant::new(spec.clone(), 1),
            TruthPlant::new(
                TruthSpec {
                    candidate_forms: Vec::new(),
                    ..spec
                },
                1,
            ),
        );
        let mut filtered = one.true_temp_c();
        let (mut worst_one, mut worst_two) = (0.0f64, 0.0f64);
        for _ in 0..400 {
            let heat = Actuation {
                duty_pct: 80.0,
                fan: false,
            };
            let spring_before = one.true_temp_c();
            one.step(heat, 0.05);
            two.step(heat, 0.05);
            let spring = 0.5 * (spring_before + one.true_temp_c());
            filtered += (spring - filtered) * (1.0 - (-0.05 / lag.bead_tau_s).exp());
            worst_one = worst_one.max((one.element_c() - filtered).abs());
            worst_two = worst_two.max((two.element_c() - filtered).abs());
        }
        assert!(
            worst_one < 0.02,
            "one stage: {worst_one} °C off a first-order lag"
        );
        assert!(worst_two > 0.1, "two stages: {worst_two} °C off it");
        let rate_c_per_s = room.amplitude_c * 2.0 * PI / room.period_s * room.phase_rad.cos();
        assert!((one.ambient_c() - base_c - rate_c_per_s * one.t_s()).abs() < 1e-9);
    }

    /// The electronics' wander is a slow offset on the reading (its lag-1
    /// autocorrelation, with the white noise, ≈ 0.4), and `without_wander`
    /// leaves white noise alone.
    #[test]
    fn the_electronics_wander_is_slow_and_can_be_left_out() {
        let lag1 = |spec: TruthSpec| {
            let mut p = TruthPlant::new(spec, 3);
            let off = Actuation {
                duty_pct: 0.0,
                fan: false,
            };
            let d: Vec<f64> = (0..4000)
                .map(|_| {
                    let (_, read) = p.measure();
                    let e = read - p.element_c();
                    p.step(off, 0.5);
                    e
                })
                .collect();
            let m = d.iter().sum::<f64>() / d.len() as f64;
            let var: f64 = d.iter().map(|x| (x - m).powi(2)).sum();
            d.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum::<f64>() / var
        };
        let spec = TruthSpec::draw(&[], 5);
        assert_eq!(spec.electronics_wander_step_c, WANDER_STEP_C);
        let with = lag1(spec.clone());
        let without = lag1(TruthSpec {
            electronics_wander_step_c: 0.0,
            ..spec
        });
        assert!(with > 0.25, "{with}");
        assert!(without.abs() < 0.1, "{without}");
    }

    /// The other forms: the fan, radiation and the resistance take the
    /// candidate's parameter values, the latent heat keeps its law, a kind not
    /// hidden is left out, and the lumped chamber has the distributed wall's
    /// steady state on one time scale.
    #[test]
    fn the_lumped_chamber_keeps_the_walls_steady_state_on_one_time_scale() {
        let kinds = [
            EffectKind::EnclosureHeating,
            EffectKind::FanDynamics,
            EffectKind::Radiation,
            EffectKind::PowerDependence,
            EffectKind::LatentHeat,
        ];
        let drawn = TruthSpec::draw(&kinds, 6);
        let mut spec = drawn.clone();
        spec.in_candidate_form(&kinds);
        spec.in_candidate_form(&[EffectKind::SensorLag]);
        assert_eq!(spec.candidate_forms, kinds[..4].to_vec());
        let h = &spec.hidden;
        assert_eq!(h.fan_dynamics.map(|f| f.exponent), Some(1.0));
        assert_eq!(
            h.radiation.map(|r| (r.per_k, r.walls_below_air_c)),
            Some((0.0, 0.0))
        );
        assert_eq!(h.power_dependence.map(|r| r.austenite_ratio), Some(1.0));
        assert_eq!(
            h.latent_heat.map(|l| l.enthalpy_j),
            drawn.hidden.latent_heat.map(|l| l.enthalpy_j)
        );
        // The chamber alone, heated steadily: the same final air temperature,
        // reached on one time scale (the distributed air, a small mass before
        // its walls, warms faster at first).
        let chamber = |forms: Vec<EffectKind>| {
            let mut spec = TruthSpec::draw(&[EffectKind::EnclosureHeating], 6);
            spec.in_candidate_form(&forms);
            let ambient = spec.base.environment.ambient_c;
            let mut p = TruthPlant::new(spec, 1);
            let heat = Actuation {
                duty_pct: 30.0,
                fan: false,
            };
            let mut early = f64::NAN;
            for k in 0..8000 {
                p.step(heat, 0.5);
                if k == 59 {
                    early = p.air_c - ambient;
                }
            }
            (early, p.air_c - ambient)
        };
        let (lumped_early, lumped) = chamber(vec![EffectKind::EnclosureHeating]);
        let (walls_early, walls) = chamber(Vec::new());
        assert!(
            (lumped - walls).abs() < 0.005 * walls,
            "steady air rise: lumped {lumped} °C, walls {walls} °C"
        );
        assert!(
            walls_early > 1.5 * lumped_early,
            "after 30 s: walls {walls_early} °C, lumped {lumped_early} °C"
        );
    }

    #[test]
    fn a_session_without_the_wander_says_so_in_its_answer_key() {
        let cfg = crate::synth::SynthConfig {
            without_wander: true,
            ..crate::synth::SynthConfig::new(Vec::new(), 2, 1.0)
        };
        let (_, spec) = crate::synth::generate(&cfg);
        assert_eq!(spec.electronics_wander_step_c, 0.0);
        let (_, spec) = crate::synth::generate(&crate::synth::SynthConfig::new(Vec::new(), 2, 1.0));
        assert_eq!(spec.electronics_wander_step_c, WANDER_STEP_C);
    }
}
